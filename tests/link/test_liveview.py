"""``fly``'s live view: redrawn at least 5 times a second from the loop's snapshot, gone at the end, only on a
terminal, and ``--json`` output unchanged (issue 12, section 4)."""

from __future__ import annotations

import io
import json
import os
import select
import subprocess
import sys
import time

import pytest
from linkhelpers import start_sitl, stop_sitl
from pymavlink.dialects.v20 import common as mavlink2
from rich.console import Console

from sphere_mpc.link.liveview import LiveView, Snapshot
from sphere_mpc.link.sitl import SitlConfig
from sphere_mpc.link.transport import UdpTransport
from sphere_mpc.params import load_params


def _snap(t_s: float, status=mavlink2.MAV_STATE_ACTIVE) -> Snapshot:
    return Snapshot(t_s, 5.0, (20.0, 0.0, 0.0), (19.5, 0.1, -0.2), 1.3, 0.3, 2, 100, "fresh", status)


def test_live_view_redraws_5_times_a_second_and_disappears():
    out = io.StringIO()
    box = {"s": None}
    switch = sys.getswitchinterval()
    view = LiveView(lambda: box["s"], console=Console(file=out, force_terminal=True, width=120)).start()
    t0 = time.monotonic()
    while time.monotonic() - t0 < 1.0:
        box["s"] = _snap(time.monotonic() - t0)
        time.sleep(0.01)
    box["s"] = _snap(1.0, mavlink2.MAV_STATE_CRITICAL)
    time.sleep(0.25)
    view.stop()
    assert view.redraws >= 5  # 1.25 s at >= 5 Hz
    text = out.getvalue()
    for word in ("roll", "pitch", "yaw", "19.50", "rtt 1.3 ms", "loss 30.0 %", "deadline misses 2/100",
                 "FAILSAFE"):
        assert word in text, word
    assert "\x1b[?25h" in text.split("FAILSAFE")[-1]  # the cursor is shown again at the end
    last = text.split("FAILSAFE")[-1]
    assert last.count("\x1b[1A\x1b[2K") >= 8  # transient: every line of the last table erased at the end
    assert text.endswith("\x1b[2K")
    assert sys.getswitchinterval() == switch


def _fly_on_a_pty(port: int, *extra: str) -> tuple[int, str]:
    master, slave = os.openpty()
    env = {**os.environ, "COLUMNS": "120"}
    p = subprocess.Popen([sys.executable, "-m", "sphere_mpc.link", "fly", "--connect", f"udp:127.0.0.1:{port}",
                          "--controller", "pid", "--duration-s", "2", *extra],
                         stdout=slave, stderr=subprocess.DEVNULL, env=env)
    os.close(slave)
    chunks = []
    while True:
        r, _, _ = select.select([master], [], [], 0.1)
        if r:
            try:
                data = os.read(master, 65536)
            except OSError:
                break
            if not data:
                break
            chunks.append(data)
        elif p.poll() is not None:
            break
    rc = p.wait(timeout=60)
    os.close(master)
    return rc, b"".join(chunks).decode("utf-8", "replace")


@pytest.mark.slow
def test_fly_shows_the_view_on_a_terminal_and_json_stays_one_line():
    params = load_params()
    server = UdpTransport(("127.0.0.1", 0))
    sitl, th = start_sitl(SitlConfig(params), server)
    port = server.local_address[1]
    try:
        rc, text = _fly_on_a_pty(port)
        assert rc == 0
        assert "sphere-mpc fly" in text and "attitude deg" in text  # the view was drawn
        tail = text.split("\x1b[2K")[-1]  # after the view was erased: the plain report
        assert "stop_reason: completed" in tail and "\x1b[" not in tail
        rc, text = _fly_on_a_pty(port, "--json")
        assert rc == 0
        assert "\x1b" not in text and json.loads(text)["stop_reason"] == "completed"
    finally:
        stop_sitl(sitl, th)
