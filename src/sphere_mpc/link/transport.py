"""Transports (UDP, serial) and the SITL side's injectable latency and loss (the simulator's channel model).

A transport moves opaque chunks of bytes: ``receive()`` drains what has arrived without blocking and
returns ``(data, peer, datagram)`` tuples (``datagram`` True when ``data`` ends at a packet boundary, so the
parser may drop an incomplete candidate there); ``send_to(data, peer)`` writes one chunk. ``fileno()``
lets a loop wait on it with ``select``.

UDP binds to 127.0.0.1 unless told otherwise; binding or sending to an address that is not loopback needs
``allow_remote=True`` (the CLI's ``--allow-remote``), else :class:`ConfigError`. A port in use, a missing
serial device or a closed port is a :class:`LinkError` with one line.
"""

from __future__ import annotations

import errno
import heapq
import ipaddress
import itertools
import socket
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigError, LinkError
from ..sim.link import LinkChannel

Peer = Any  # (host, port) for UDP, "serial" for a serial port
MAX_DATAGRAM = 65535
SERIAL_PEER = "serial"


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def parse_host_port(text: str, what: str = "address") -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); ConfigError on anything else."""
    host, sep, port_s = text.rpartition(":")
    if not sep or not host:
        raise ConfigError(f"{what} '{text}' must be HOST:PORT, e.g. 127.0.0.1:14550")
    try:
        port = int(port_s)
    except ValueError:
        raise ConfigError(f"{what} '{text}': port '{port_s}' is not an integer") from None
    if not 0 <= port <= 65535:
        raise ConfigError(f"{what} '{text}': port must be in 0..65535")
    host = host.strip("[]")
    if host != "localhost":
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise ConfigError(f"{what} '{text}': '{host}' is not an IP address") from None
    return host, port


def check_address_allowed(host: str, allow_remote: bool, what: str = "address") -> None:
    if not allow_remote and not _is_loopback(host):
        raise ConfigError(f"{what} {host} is not loopback: pass --allow-remote to use a network address")


class UdpTransport:
    """One UDP socket. As a server (``remote=None``) it answers whoever sent; as a client it talks to one
    remote address."""

    def __init__(self, bind: tuple[str, int] = ("127.0.0.1", 0), remote: tuple[str, int] | None = None,
                 allow_remote: bool = False) -> None:
        check_address_allowed(bind[0], allow_remote, "bind address")
        if remote is not None:
            check_address_allowed(remote[0], allow_remote, "remote address")
        host = "127.0.0.1" if bind[0] == "localhost" else bind[0]
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, bind[1]))
        except OSError as exc:
            self.sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise LinkError(f"UDP port {bind[1]} on {host} is already in use") from None
            raise LinkError(f"cannot bind UDP {host}:{bind[1]}: {exc.strerror or exc}") from None
        self.sock.setblocking(False)
        self.remote = None if remote is None else ("127.0.0.1" if remote[0] == "localhost" else remote[0],
                                                   remote[1])
        self.send_errors = 0

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()[:2]

    def fileno(self) -> int:
        return self.sock.fileno()

    def receive(self) -> list[tuple[bytes, Peer, bool]]:
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on a later call: not fatal for UDP
                break
            out.append((data, addr[:2], True))
        return out

    def send_to(self, data: bytes, peer: Peer | None = None) -> bool:
        dest = peer if peer is not None else self.remote
        if dest is None:
            return False
        try:
            self.sock.sendto(data, dest)
            return True
        except OSError:  # full buffer, unreachable peer: a lost datagram, counted by the caller
            self.send_errors += 1
            return False

    def close(self) -> None:
        self.sock.close()


class SerialTransport:
    """A serial port through pyserial (raw, 8N1, non-blocking), opened exclusively (a port in use is a
    :class:`LinkError`)."""

    def __init__(self, device: str, baud: int) -> None:
        import serial  # pyserial

        if not isinstance(baud, int) or baud <= 0:
            raise ConfigError(f"baud rate must be a positive integer, got {baud!r}")
        self.baud = baud
        self._serial_mod = serial
        try:
            # exclusive: an advisory lock (flock) on the device, so a second sitl/fly on the same port (or
            # any program that locks too) fails here instead of silently sharing the bytes
            self.port = serial.Serial(device, baudrate=baud, timeout=0, write_timeout=0.01, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            text = str(exc)
            if "exclusively lock" in text or getattr(exc, "errno", None) in (errno.EBUSY, errno.EWOULDBLOCK):
                raise LinkError(f"serial device '{device}' is already in use by another program") from None
            msg = text.splitlines()[0] if text else type(exc).__name__
            raise LinkError(f"cannot open serial device '{device}': {msg}") from None
        self.device = device
        self.send_errors = 0

    def fileno(self) -> int:
        return self.port.fileno()

    def receive(self) -> list[tuple[bytes, Peer, bool]]:
        try:
            n = self.port.in_waiting
            data = self.port.read(n if n > 0 else 1)
        except (self._serial_mod.SerialException, OSError) as exc:
            raise LinkError(f"serial port '{self.device}' closed: {str(exc).splitlines()[0]}") from None
        return [(data, SERIAL_PEER, False)] if data else []

    def send_to(self, data: bytes, peer: Peer | None = None) -> bool:
        try:
            self.port.write(data)
            return True
        except self._serial_mod.SerialTimeoutException:
            self.send_errors += 1
            return False
        except (self._serial_mod.SerialException, OSError) as exc:
            raise LinkError(f"serial port '{self.device}' closed: {str(exc).splitlines()[0]}") from None

    def close(self) -> None:
        try:
            self.port.close()
        except Exception:  # noqa: BLE001 - closing a vanished port must not mask the real exit reason
            pass


def parse_connect(spec: str, allow_remote: bool = False) -> tuple[str, tuple]:
    """``udp:HOST:PORT`` or ``serial:DEVICE:BAUD`` -> ("udp", (host, port)) / ("serial", (device, baud))."""
    kind, sep, rest = spec.partition(":")
    if kind == "udp" and sep:
        host, port = parse_host_port(rest, "--connect")
        if port == 0:
            raise ConfigError("--connect udp: port must not be 0")
        check_address_allowed(host, allow_remote, "--connect address")
        return "udp", (host, port)
    if kind == "serial" and sep:
        device, sep2, baud_s = rest.rpartition(":")
        if not sep2 or not device:
            raise ConfigError(f"--connect '{spec}' must be serial:DEVICE:BAUD (serial:/dev/ttyUSB0:921600)")
        try:
            baud = int(baud_s)
        except ValueError:
            raise ConfigError(f"--connect '{spec}': baud '{baud_s}' is not an integer") from None
        if baud <= 0:
            raise ConfigError(f"--connect '{spec}': baud must be positive")
        return "serial", (device, baud)
    raise ConfigError(f"--connect '{spec}' must be udp:HOST:PORT or serial:DEVICE:BAUD")


@dataclass(order=True)
class _Due:
    release_s: float
    seq: int
    item: Any = field(compare=False)


class Impairment:
    """A FIFO of items crossing a :class:`~sphere_mpc.sim.link.LinkChannel` (the package's one latency and loss
    model, seeded by ``seed``): ``push`` sends, ``pop_due`` returns the items whose arrival time has come."""

    def __init__(self, latency_s: float = 0.0, loss_probability: float = 0.0, seed: int = 0) -> None:
        self.channel = LinkChannel(latency_s, loss_probability, np.random.default_rng(seed))
        self.latency_s = self.channel.latency_s
        self.loss_probability = self.channel.loss_probability
        self._queue: list[_Due] = []
        self._seq = itertools.count()

    @property
    def dropped(self) -> int:
        return self.channel.dropped

    def push(self, now_s: float, item: Any) -> None:
        arrival_s = self.channel.send(now_s)
        if arrival_s is not None:
            heapq.heappush(self._queue, _Due(arrival_s, next(self._seq), item))

    def pop_due(self, now_s: float) -> list[Any]:
        out = []
        while self._queue and self._queue[0].release_s <= now_s:
            out.append(heapq.heappop(self._queue).item)
        return out

    def next_release_s(self) -> float | None:
        return self._queue[0].release_s if self._queue else None

    def __len__(self) -> int:
        return len(self._queue)
