"""Helpers for the link tests (imported by conftest.py and the test modules)."""

from __future__ import annotations

import os
import select
import socket
import threading
import tty


class PtyCable:
    """Two ptys whose masters are relayed to each other: open ``a`` on one side and ``b`` on the other."""

    def __init__(self) -> None:
        self._m1, s1 = os.openpty()
        self._m2, s2 = os.openpty()
        for fd in (s1, s2, self._m1, self._m2):
            tty.setraw(fd)
        self.a, self.b = os.ttyname(s1), os.ttyname(s2)
        self._slaves = (s1, s2)  # keep the slaves open so the masters never see EIO between opens
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._relay, daemon=True)
        self._thread.start()

    def _relay(self) -> None:
        peer = {self._m1: self._m2, self._m2: self._m1}
        while not self._stop.is_set():
            r, _, _ = select.select(list(peer), [], [], 0.05)
            for fd in r:
                try:
                    data = os.read(fd, 4096)
                except OSError:
                    continue
                try:
                    os.write(peer[fd], data)
                except OSError:
                    pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1)
        for fd in (self._m1, self._m2, *self._slaves):
            try:
                os.close(fd)
            except OSError:
                pass


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class FakeTransport:
    """In-memory transport: ``inject`` chunks as if they arrived from ``peer``; ``sent`` collects output."""

    def __init__(self) -> None:
        self.inbox: list[tuple[bytes, object, bool]] = []
        self.sent: list[tuple[bytes, object]] = []

    def inject(self, data: bytes, peer=("127.0.0.1", 9999), datagram: bool = True) -> None:
        self.inbox.append((data, peer, datagram))

    def fileno(self) -> int:  # pragma: no cover - the tests drive the handlers, not run()
        raise OSError("fake transport")

    def receive(self):
        out, self.inbox = self.inbox, []
        return out

    def send_to(self, data: bytes, peer=None) -> bool:
        self.sent.append((data, peer))
        return True

    def close(self) -> None:
        pass


def start_sitl(config, transport):
    """Run a SITL flight controller in a background thread; returns (sitl, thread). Stop with sitl.stop()."""
    from sphere_mpc.link.sitl import SitlFlightController

    sitl = SitlFlightController(config, transport)
    sitl.thread_error = None

    def target():
        try:
            sitl.run()
        except Exception as exc:  # noqa: BLE001 - recorded for the test to inspect (e.g. a closed port)
            sitl.thread_error = exc

    th = threading.Thread(target=target, daemon=True)
    th.start()
    return sitl, th


def stop_sitl(sitl, th) -> None:
    sitl.stop()
    th.join(timeout=5)
    sitl.transport.close()
