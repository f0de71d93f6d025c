"""`sitl` and `fly` end on SIGTERM as on Ctrl-C (issue 12 section 2): exit 0, report printed, logs flushed and
closed, socket closed; a second signal during that clean-up does not cut it short."""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import threading
from pathlib import Path

import pytest
from linkhelpers import free_udp_port, start_sitl

from sphere_mpc import lifecycle
from sphere_mpc.link import transport
from sphere_mpc.link.cli import main
from sphere_mpc.link.sitl import SitlConfig
from sphere_mpc.link.transport import UdpTransport
from sphere_mpc.params import load_params


@pytest.fixture
def own_signal_handlers():
    """The commands install their handlers for the process: put pytest's back afterwards."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


@pytest.fixture
def closed_sockets(monkeypatch):
    closed: list[tuple[str, int]] = []
    real = UdpTransport.close

    def close(self):
        closed.append(self.local_address)
        real(self)

    monkeypatch.setattr(transport.UdpTransport, "close", close)
    return closed


def _signal_me_later(delay_s: float, *sigs: int) -> threading.Event:
    """Send ``sigs`` to this process ``delay_s`` after the command installed its handlers (set the event to
    cancel)."""
    cancel = threading.Event()

    def fire():
        while signal.getsignal(signal.SIGTERM) is not lifecycle._on_terminate:
            if cancel.wait(0.02):
                return
        if not cancel.wait(delay_s):
            for s in sigs:
                os.kill(os.getpid(), s)

    threading.Thread(target=fire, daemon=True).start()
    return cancel


def _rows(path: Path) -> list[list[str]]:
    text = path.read_text()
    assert text.endswith("\n"), "the last row is torn"
    rows = list(csv.reader(text.splitlines()))
    assert all(len(r) == len(rows[0]) for r in rows)
    return rows


@pytest.mark.parametrize("sigs", [(signal.SIGTERM,), (signal.SIGTERM, signal.SIGTERM), (signal.SIGHUP,)])
def test_sitl_ends_on_sigterm_with_logs_closed_and_socket_released(tmp_path, capsys, own_signal_handlers,
                                                                   closed_sockets, sigs):
    port = free_udp_port()
    timer = _signal_me_later(0.5, *sigs)
    try:
        rc = main(["sitl", "--udp", f"127.0.0.1:{port}", "--duration-s", "60", "--json", "--log", str(tmp_path)])
    finally:
        timer.set()
    assert rc == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["commands_accepted"] == 0
    events = tmp_path / "sitl-events.csv"
    assert "SITL interrupted" in events.read_text() and "SITL stopped" in events.read_text()
    assert len(_rows(tmp_path / "sitl-timeseries.csv")) > 10
    assert closed_sockets == [("127.0.0.1", port)]
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))  # free again
    s.close()


@pytest.mark.parametrize("sigs", [(signal.SIGTERM,), (signal.SIGTERM, signal.SIGTERM)])
def test_fly_ends_on_sigterm_with_its_report_and_complete_logs(tmp_path, capsys, own_signal_handlers,
                                                               closed_sockets, sigs):
    port = free_udp_port()
    sitl, th = start_sitl(SitlConfig(load_params()), UdpTransport(("127.0.0.1", port)))
    timer = _signal_me_later(2.0, *sigs)
    try:
        rc = main(["fly", "--connect", f"udp:127.0.0.1:{port}", "--controller", "pid", "--duration-s", "60",
                   "--json", "--log", str(tmp_path)])
    finally:
        timer.set()
        sitl.stop()
        th.join(10)
        sitl.transport.close()
    assert rc == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["stop_reason"] == "interrupted" and res["cycles"] > 10
    assert len(_rows(tmp_path / "fly-timeseries.csv")) == res["cycles"] + 1
    assert len(closed_sockets) >= 1
