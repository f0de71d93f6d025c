"""`sitl` / `fly` command lines: bad input (exit 2, one stderr line), Ctrl-C and closed ports (clean, flushed)."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from linkhelpers import free_udp_port, start_sitl

from sphere_mpc.control import make_controller
from sphere_mpc.link.cli import main
from sphere_mpc.link.ground import FlyConfig, GroundStation
from sphere_mpc.link.sitl import SitlConfig
from sphere_mpc.link.transport import SerialTransport, UdpTransport
from sphere_mpc.params import load_params
from sphere_mpc.sim.scenarios import Scenario


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_missing_serial_device(capsys, tmp_path):
    assert main(["sitl", "--serial", str(tmp_path / "ttyX"), "--baud", "460800"]) == 2
    assert "cannot open serial device" in _one_error_line(capsys)
    assert main(["fly", "--connect", f"serial:{tmp_path / 'ttyX'}:460800"]) == 2
    assert "cannot open serial device" in _one_error_line(capsys)


def test_port_in_use(capsys):
    busy = UdpTransport(("127.0.0.1", 0))
    try:
        assert main(["sitl", "--udp", f"127.0.0.1:{busy.local_address[1]}"]) == 2
        assert "already in use" in _one_error_line(capsys)
    finally:
        busy.close()


@pytest.mark.parametrize("make", ["missing", "directory", "short"])
def test_unreadable_key_file(capsys, tmp_path, make):
    key = tmp_path / "key.bin"
    if make == "directory":
        key.mkdir()
    elif make == "short":
        key.write_bytes(b"\x01" * 31)
    port = free_udp_port()
    assert main(["sitl", "--udp", f"127.0.0.1:{port}", "--key", str(key)]) == 2
    assert "key file" in _one_error_line(capsys)
    assert main(["fly", "--connect", f"udp:127.0.0.1:{port}", "--key", str(key)]) == 2
    assert "key file" in _one_error_line(capsys)


def test_non_loopback_needs_allow_remote(capsys):
    assert main(["sitl", "--udp", "0.0.0.0:14550"]) == 2
    assert "--allow-remote" in _one_error_line(capsys)
    assert main(["fly", "--connect", "udp:192.0.2.7:14550"]) == 2
    assert "--allow-remote" in _one_error_line(capsys)


@pytest.mark.parametrize("argv", [
    ["sitl", "--udp", "127.0.0.1:1", "--loss", "1.5"],
    ["sitl", "--udp", "127.0.0.1:1", "--latency-ms", "-3"],
    ["sitl", "--udp", "127.0.0.1:1", "--baud", "9600"],
    ["sitl", "--udp", "nonsense"],
    ["fly", "--connect", "tcp:127.0.0.1:5"],
    ["fly", "--connect", "udp:127.0.0.1:5", "--duration-s", "-1"],
    ["fly", "--connect", "udp:127.0.0.1:5", "--controller", "pid", "--no-preview"],  # the PID has no preview
    ["fly", "--connect", "udp:127.0.0.1:5", "--thrust-fraction", "0.5"],  # ground-roll only
    ["fly", "--connect", "udp:127.0.0.1:5", "--scenario", "ground-roll", "--thrust-fraction", "3"],
])
def test_bad_values(capsys, argv):
    assert main(argv) == 2
    _one_error_line(capsys)


def _complete_rows(path: Path) -> list[list[str]]:
    rows = list(csv.reader(path.read_text().splitlines()))
    assert all(len(r) == len(rows[0]) for r in rows), "a torn CSV row"
    return rows


def test_ctrl_c_ends_both_processes_cleanly_with_logs_flushed(tmp_path):
    port = free_udp_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "sphere_mpc.link"]
    sitl = subprocess.Popen([*cmd, "sitl", "--udp", f"127.0.0.1:{port}", "--json", "--log", str(tmp_path / "s")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    fly = None
    try:
        assert "flight controller on" in sitl.stderr.readline()
        fly = subprocess.Popen([*cmd, "fly", "--connect", f"udp:127.0.0.1:{port}", "--controller", "pid",
                                "--duration-s", "60", "--json", "--log", str(tmp_path / "f")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        ts = tmp_path / "f" / "fly-timeseries.csv"
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (not ts.exists() or ts.stat().st_size < 20_000):
            time.sleep(0.1)
        # flushed as it goes: rows are on disk while the process still runs
        assert fly.poll() is None and len(_complete_rows(ts)) > 50
        fly.send_signal(signal.SIGINT)
        out, err = fly.communicate(timeout=20)
        assert fly.returncode == 0, err
        res = json.loads(out)
        assert res["stop_reason"] == "interrupted" and res["cycles"] > 50
        assert len(_complete_rows(ts)) == res["cycles"] + 1
        time.sleep(1.0)  # the SITL notices the silence: failsafe
        sitl.send_signal(signal.SIGTERM)
        out, err = sitl.communicate(timeout=20)
        assert sitl.returncode == 0, err
        rep = json.loads(out)
        assert rep["failsafe_entries"] == 1 and rep["commands_accepted"] >= res["cycles"] - 5
        events = (tmp_path / "s" / "sitl-events.csv").read_text()
        assert "FAILSAFE entry" in events and "SITL stopped" in events
        assert len(_complete_rows(tmp_path / "s" / "sitl-timeseries.csv")) > 100
    finally:
        for p in (fly, sitl):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()


def test_closed_serial_port_ends_the_flight_cleanly(pty_cable, tmp_path):
    params = load_params()
    sitl, th = start_sitl(SitlConfig(params), SerialTransport(pty_cable.a, 460800))
    client = SerialTransport(pty_cable.b, 460800)
    gs = GroundStation(FlyConfig(params, Scenario(kind="hover", duration_s=30.0), log_dir=tmp_path),
                       client, make_controller("pid", params))
    try:
        gs.connect()
        box = {}
        t = threading.Thread(target=lambda: box.setdefault("res", gs.fly()), daemon=True)
        t.start()
        time.sleep(1.0)
        pty_cable.close()  # the cable is pulled: both ends see the port close
        t.join(timeout=10)
        th.join(timeout=10)
        assert not t.is_alive() and not th.is_alive()
        assert box["res"]["stop_reason"] == "link closed"
        assert math.isfinite(box["res"]["rmse_deg"])
        assert "link closed" in (tmp_path / "fly-events.csv").read_text()
        assert "closed" in str(sitl.thread_error)  # the SITL side ended on the closed port too
    finally:
        sitl.stop()
        client.close()


def _unwritable_folders(tmp_path: Path) -> list[Path]:
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a file where the log folder should be")
    out = [blocker, blocker / "logs"]
    if os.geteuid() != 0:  # root writes through permission bits
        ro = tmp_path / "read-only"
        ro.mkdir(mode=0o555)
        out.append(ro)
    return out


def test_unwritable_log_folder_is_one_line_exit_2(capsys, tmp_path):
    for folder in _unwritable_folders(tmp_path):
        port = free_udp_port()
        assert main(["sitl", "--udp", f"127.0.0.1:{port}", "--duration-s", "0.1", "--log", str(folder)]) == 2
        line = _one_error_line(capsys)
        assert "cannot write" in line and str(folder) in line, line
        assert main(["fly", "--connect", f"udp:127.0.0.1:{port}", "--log", str(folder)]) == 2
        line = _one_error_line(capsys)
        assert "cannot write" in line and str(folder) in line, line
    # the UDP ports were released: a sitl can bind the same port at once
    assert main(["sitl", "--udp", f"127.0.0.1:{port}", "--duration-s", "0.05"]) == 0


def test_second_sitl_on_a_serial_port_in_use_exits_2(pty_cable, capsys):
    first = SerialTransport(pty_cable.a, 460800)  # e.g. a first sitl holding the port
    try:
        assert main(["sitl", "--serial", pty_cable.a, "--duration-s", "0.1"]) == 2
        assert "already in use" in _one_error_line(capsys)
        assert main(["fly", "--connect", f"serial:{pty_cable.a}:460800"]) == 2
        assert "already in use" in _one_error_line(capsys)
    finally:
        first.close()


def _run_cli(*argv: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sphere_mpc.link", *argv], capture_output=True, text=True,
                          timeout=timeout)


def test_physics_warning_is_the_cli_one_line_form():
    port = free_udp_port()
    r = _run_cli("sitl", "--udp", f"127.0.0.1:{port}", "--params", "paper-table2", "--duration-s", "0.05")
    assert r.returncode == 0, r.stderr
    err = r.stderr.strip().splitlines()
    warn = [ln for ln in err if "inertia" in ln]
    assert len(warn) == 1 and warn[0].startswith("warning: "), err
    assert not any("PhysicsWarning" in ln or "load_params" in ln for ln in err), err
    r = _run_cli("fly", "--connect", f"udp:127.0.0.1:{port}", "--params", "paper-table2", "--connect-timeout-s",
                 "0.2")
    err = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(err) == 2, err  # the warning line, then the connect error line
    assert err[0].startswith("warning: ") and "inertia" in err[0], err


@pytest.mark.parametrize("duration", ["-1", "0"])
def test_sitl_refuses_a_non_positive_duration(capsys, duration):
    assert main(["sitl", "--udp", f"127.0.0.1:{free_udp_port()}", "--duration-s", duration]) == 2
    assert "--duration-s" in _one_error_line(capsys)
