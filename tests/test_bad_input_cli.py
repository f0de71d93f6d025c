"""Bad input at the command line (issue 12 s. 1): one line on stderr, exit 2, nothing created on disk.

The issue's cases as they were reported (each ran, or died with a traceback, before), and every command
that writes (--out / --log) refusing bad input before it creates its folder.
"""

from __future__ import annotations

import socket

import pytest

from sphere_mpc.cli import main


def _run(argv: list[str], capsys) -> tuple[int, str]:
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse refuses a malformed value itself (also exit 2, one usage line)
        rc = int(exc.code or 0)
    cap = capsys.readouterr()
    return rc, cap.err.strip()


def _one_line_exit_2(rc: int, err: str, *words: str) -> None:
    assert rc == 2, err
    assert "Traceback" not in err and "Warning" not in err
    lines = [ln for ln in err.splitlines() if not ln.startswith("usage:")]
    assert len(lines) == 1, err
    for w in words:
        assert w in err, err


PARAM_CASES = [
    ("[mpc]\nrate_limit_rad_s = -1.0", "mpc.rate_limit_rad_s = -1.0 rad/s"),
    ("[mpc]\nangle_limit_rad = nan", "mpc.angle_limit_rad = nan rad"),
    ("[battery]\nocv_cell_v = [3.27, 3.61, 3.69, 3.73, nan, 3.79, 3.82, 3.87, 3.92, 4.00, 4.08, 4.20]",
     "battery.ocv_cell_v[4] = nan V"),
    ("[vehicle]\ninertia_kg_m2 = [1e-300, 1e-300, 1e-300]", "vehicle.inertia_kg_m2[0] = 1e-300 kg m^2"),
    ("[mpc]\nhorizon = 100000", "mpc.horizon = 100000 steps"),
    ("[mpc]\nstep_s = 1e308", "mpc.step_s = 1e+308 s"),
    ("[mpc]\nwq = [1e300, 2.0, 2.0, 2.0]", "mpc.wq[0] = 1e+300"),
    ("[vehicle]\nmass_kg = inf", "vehicle.mass_kg = inf kg"),
    ("[timing]\nouter_rate_hz = 0", "timing.outer_rate_hz = 0 Hz"),
    ("[pid]\nrate_output_limit_nm = [0.5, -0.5, 0.05]", "pid.rate_output_limit_nm[1] = -0.5 N m"),
]


@pytest.mark.parametrize("body, words", PARAM_CASES, ids=[w.split(" =")[0] for _, w in PARAM_CASES])
def test_simulate_refuses_bad_parameter_files(tmp_path, capsys, body, words):
    f = tmp_path / "p.toml"
    f.write_text(body + "\n")
    new = tmp_path / "NEW"
    rc, err = _run(["simulate", "--params", str(f), "--out", str(new)], capsys)
    _one_line_exit_2(rc, err, words, "out of range" if "nan" not in words and "inf" not in words else "finite")
    assert not new.exists()


SCENARIO_CASES = [
    ("z_ref_m = inf", "scenario.z_ref_m = inf m"),
    ("step_time_s = nan", "scenario.step_time_s = nan s"),
    ("duration_s = 1e308", "scenario.duration_s = 1e+308 s"),
    ("mass_scale = 0.0", "scenario.mass_scale = 0.0"),
    ("[scenario.wind]\ngust_std_m_s = nan", "wind.gust_std_m_s = nan m/s"),
    ("[[scenario.disturbances]]\nkind = \"torque\"\nt_s = 1.0\nvalue = [1e300, 0, 0]", "disturbance.value[0]"),
]


@pytest.mark.parametrize("body, words", SCENARIO_CASES, ids=[w.split(" =")[0] for _, w in SCENARIO_CASES])
def test_simulate_refuses_bad_scenario_files(tmp_path, capsys, body, words):
    f = tmp_path / "s.toml"
    f.write_text(f"[scenario]\nkind = \"step\"\n{body}\n")
    new = tmp_path / "NEW"
    rc, err = _run(["simulate", "--scenario-file", str(f), "--out", str(new)], capsys)
    _one_line_exit_2(rc, err, words)
    assert not new.exists()


def _closed_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.parametrize("value", ["1e308", "60.001", "0", "-1", "inf", "nan"])
def test_sitl_failsafe_timeout_is_bounded_by_px4s_60_s(tmp_path, capsys, value):
    new = tmp_path / "NEW"
    rc, err = _run(["sitl", "--udp", "127.0.0.1:0", f"--failsafe-timeout-s={value}", "--log", str(new)], capsys)
    _one_line_exit_2(rc, err, "--failsafe-timeout-s")
    assert not new.exists()


def test_sitl_failsafe_timeout_of_60_s_is_accepted():
    import argparse

    from sphere_mpc.link.cli import add_sitl_arguments, build_sitl

    p = argparse.ArgumentParser()
    add_sitl_arguments(p)
    sitl, _ = build_sitl(p.parse_args(["--udp", "127.0.0.1:0", "--failsafe-timeout-s", "60"]))
    try:
        assert sitl.cfg.failsafe_timeout_s == 60.0
    finally:
        sitl.close_logs()
        sitl.transport.close()


def _bad_params(tmp_path) -> str:
    f = tmp_path / "bad.toml"
    f.write_text("[mpc]\nrate_limit_rad_s = -1.0\n")
    return str(f)


# Every command that writes a folder, each with input it must refuse before creating it.
WRITERS = {
    "reproduce-scheduler": lambda tp, new: ["reproduce", "--out", new, "--quick",
                                            "--scheduler", f"tcp://127.0.0.1:{_closed_port()}"],
    "reproduce-params": lambda tp, new: ["reproduce", "--out", new, "--quick", "--params", _bad_params(tp)],
    "reproduce-trials": lambda tp, new: ["reproduce", "--out", new, "--trials", "0"],
    "reproduce-workers": lambda tp, new: ["reproduce", "--out", new, "--workers", "0"],
    "simulate-params": lambda tp, new: ["simulate", "--out", new, "--params", _bad_params(tp)],
    "simulate-log-rate": lambda tp, new: ["simulate", "--out", new, "--log-rate-hz", "7"],
    "simulate-angle": lambda tp, new: ["simulate", "--out", new, "--angle-deg", "1e308"],
    "demo-params": lambda tp, new: ["demo", "--out", new, "--params", _bad_params(tp)],
    "bench-out-under-a-file": lambda tp, new: ["bench", "--quick", "--out", str(tp / "file" / "NEW")],
    "sitl-params": lambda tp, new: ["sitl", "--udp", "127.0.0.1:0", "--log", new, "--params", _bad_params(tp)],
    "sitl-loss": lambda tp, new: ["sitl", "--udp", "127.0.0.1:0", "--log", new, "--loss", "1.5"],
    "sitl-remote": lambda tp, new: ["sitl", "--udp", "192.0.2.1:14550", "--log", new],
    "fly-params": lambda tp, new: ["fly", "--connect", "udp:127.0.0.1:14550", "--log", new,
                                   "--params", _bad_params(tp)],
    "fly-angle": lambda tp, new: ["fly", "--connect", "udp:127.0.0.1:14550", "--log", new, "--angle-deg", "100"],
    "fly-duration": lambda tp, new: ["fly", "--connect", "udp:127.0.0.1:14550", "--log", new,
                                     "--duration-s", "1e308"],
    "fly-connect": lambda tp, new: ["fly", "--connect", "udp:127.0.0.1:99999", "--log", new],
}


@pytest.mark.parametrize("case", list(WRITERS))
def test_a_refused_command_creates_nothing(tmp_path, capsys, case):
    (tmp_path / "file").write_text("a file, not a folder\n")
    new = tmp_path / "NEW"
    before = sorted(p.name for p in tmp_path.rglob("*"))
    rc, err = _run(WRITERS[case](tmp_path, str(new)), capsys)
    _one_line_exit_2(rc, err)
    assert sorted(p.name for p in tmp_path.rglob("*")) == [*before] or sorted(
        p.name for p in tmp_path.rglob("*")) == sorted([*before, "bad.toml"])
    assert not new.exists()
