"""Transports on 127.0.0.1 and on a pty pair; address policy; seeded impairment."""

from __future__ import annotations

import select
import time

import pytest

from sphere_mpc.errors import ConfigError, LinkError
from sphere_mpc.link.transport import (
    Impairment,
    SerialTransport,
    UdpTransport,
    parse_connect,
    parse_host_port,
)


def _wait_receive(t, timeout_s=2.0):
    deadline = time.monotonic() + timeout_s
    out = []
    while time.monotonic() < deadline and not out:
        select.select([t.fileno()], [], [], 0.05)
        out = t.receive()
    return out


def test_udp_server_answers_each_peer():
    server = UdpTransport(("127.0.0.1", 0))
    port = server.local_address[1]
    c1 = UdpTransport(remote=("127.0.0.1", port))
    c2 = UdpTransport(remote=("127.0.0.1", port))
    try:
        assert c1.send_to(b"one") and c2.send_to(b"two")
        got = []
        while len(got) < 2:
            got += _wait_receive(server)
        assert sorted(d for d, _, _ in got) == [b"one", b"two"]
        assert all(dg for _, _, dg in got)
        for _, peer, _ in got:
            server.send_to(b"reply", peer)
        assert _wait_receive(c1)[0][0] == b"reply"
        assert _wait_receive(c2)[0][0] == b"reply"
    finally:
        for t in (server, c1, c2):
            t.close()


def test_udp_port_in_use_is_one_line_link_error():
    a = UdpTransport(("127.0.0.1", 0))
    try:
        with pytest.raises(LinkError, match="already in use") as ei:
            UdpTransport(("127.0.0.1", a.local_address[1]))
        assert "\n" not in str(ei.value)
    finally:
        a.close()


def test_non_loopback_needs_allow_remote():
    with pytest.raises(ConfigError, match="--allow-remote"):
        UdpTransport(("0.0.0.0", 0))
    with pytest.raises(ConfigError, match="--allow-remote"):
        parse_connect("udp:10.1.2.3:14550")
    t = UdpTransport(("0.0.0.0", 0), allow_remote=True)
    t.close()


@pytest.mark.parametrize("bad", ["127.0.0.1", "127.0.0.1:x", "host.example:14550", ":5", "1.2.3.4:70000"])
def test_bad_host_port(bad):
    with pytest.raises(ConfigError):
        parse_host_port(bad)


def test_parse_connect():
    assert parse_connect("udp:127.0.0.1:14550") == ("udp", ("127.0.0.1", 14550))
    assert parse_connect("serial:/dev/ttyUSB0:921600") == ("serial", ("/dev/ttyUSB0", 921600))
    for bad in ("tcp:1.2.3.4:5", "serial:/dev/x", "serial:/dev/x:fast", "udp:127.0.0.1:0"):
        with pytest.raises(ConfigError):
            parse_connect(bad)


def test_missing_serial_device_is_link_error(tmp_path):
    with pytest.raises(LinkError, match="cannot open serial device") as ei:
        SerialTransport(str(tmp_path / "ttyNONE"), 921600)
    assert "\n" not in str(ei.value)


def test_serial_over_pty_cable(pty_cable):
    a = SerialTransport(pty_cable.a, 921600)
    b = SerialTransport(pty_cable.b, 921600)
    try:
        payload = bytes(range(256)) * 4  # raw: every byte value passes unchanged
        assert a.send_to(payload)
        got = b""
        deadline = time.monotonic() + 3.0
        while len(got) < len(payload) and time.monotonic() < deadline:
            for d, peer, dg in _wait_receive(b, 0.2):
                assert peer == "serial" and not dg
                got += d
        assert got == payload
    finally:
        a.close()
        b.close()


def test_impairment_delays_in_order_and_loses_reproducibly():
    imp = Impairment(latency_s=0.03, loss_probability=0.0)
    for k in range(5):
        imp.push(1.0 + k * 0.001, k)
    assert imp.pop_due(1.029) == []
    assert imp.pop_due(1.0305) == [0]
    assert imp.pop_due(2.0) == [1, 2, 3, 4]

    def survivors(seed):
        lossy = Impairment(0.0, 0.3, seed=seed)
        for k in range(2000):
            lossy.push(0.0, k)
        return lossy.pop_due(0.0), lossy.dropped

    s1, d1 = survivors(7)
    s2, d2 = survivors(7)
    assert s1 == s2 and d1 == d2
    assert 500 < d1 < 700  # 30 % of 2000, binomial sd ~ 20
    with pytest.raises(ConfigError):
        Impairment(-1.0)
    with pytest.raises(ConfigError):
        Impairment(0.0, 1.5)


def test_serial_port_in_use_is_a_link_error(pty_cable):
    first = SerialTransport(pty_cable.a, 460800)
    try:
        with pytest.raises(LinkError, match="already in use"):
            SerialTransport(pty_cable.a, 460800)
    finally:
        first.close()
    SerialTransport(pty_cable.a, 460800).close()  # free again once closed
