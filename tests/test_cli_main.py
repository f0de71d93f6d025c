"""The CLI: JSON contract, files, and one-line errors with exit status 2."""

import json

import pytest

from sphere_mpc.cli import main


def test_simulate_json_contract(capsys, tmp_path):
    rc = main(["simulate", "--controller", "pid", "--scenario", "step", "--duration-s", "2", "--json",
               "--out", str(tmp_path)])
    assert rc == 0
    m = json.loads(capsys.readouterr().out)
    for k in ("rmse_deg", "max_error_deg", "final_error_deg", "overshoot_deg", "rise_time_s", "settling_time_s",
              "iae_deg_s", "arpi", "sim_time_s", "wall_time_s", "realtime_factor", "seed"):
        assert k in m
    assert m["sim_time_s"] == 2.0
    assert (tmp_path / "pid_step_roll_seed0.csv").stat().st_size > 1000
    png = (tmp_path / "pid_step_roll_seed0.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("argv", [
    ["simulate", "--controller", "nope"],
    ["simulate", "--scenario", "nope"],
    ["simulate", "--axis", "sideways"],
    ["simulate", "--duration-s", "-1"],
    ["simulate", "--duration-s", "0"],
    ["simulate", "--latency-ms", "-5"],
    ["simulate", "--loss", "1.5"],
    ["simulate", "--params", "/nonexistent.toml"],
    ["simulate", "--duration-s", "abc"],
])
def test_bad_input_one_line_exit_2(argv, capsys):
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse exits itself
        rc = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "Traceback" not in err[0]


def test_bad_toml(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text('mass_kg = "heavy"\n[[[\n')
    assert main(["simulate", "--params", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "malformed TOML" in err[0]


def test_unwritable_out(capsys, tmp_path):
    ro = tmp_path / "ro"
    ro.write_text("a file, not a folder")
    assert main(["simulate", "--duration-s", "0.5", "--out", str(ro / "sub")]) == 2


def test_params_prints_loadable_toml(capsys, tmp_path):
    assert main(["params", "--params", "paper-table2"]) == 0
    cap = capsys.readouterr()
    assert "inertia" in cap.err  # the triangle-inequality warning, one line
    f = tmp_path / "p.toml"
    f.write_text(cap.out)
    from sphere_mpc.params import load_params

    with pytest.warns(UserWarning):
        assert load_params(f).vehicle.inertia_kg_m2[0] == 8.810e-2


def test_run_is_regenerated_from_its_saved_seed_and_config_files(capsys, tmp_path):
    sc = tmp_path / "sc.toml"
    sc.write_text('[scenario]\nkind = "tracking"\nduration_s = 2\nseed = 4\n[scenario.wind]\nmean_m_s = [2.0, 0, 0]\n'
                  'gust_std_m_s = 1.5\n[[scenario.disturbances]]\nkind = "torque"\nt_s = 1.0\nvalue = [0.1, 0, 0]\n'
                  'duration_s = 0.1\n')
    assert main(["simulate", "--scenario-file", str(sc), "--out", str(tmp_path / "a"), "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    stem = tmp_path / "a" / "pid_tracking_roll_seed4"
    assert main(["simulate", "--scenario-file", f"{stem}.scenario.toml", "--params", f"{stem}.params.toml",
                 "--json"]) == 0
    second = json.loads(capsys.readouterr().out)
    for k in ("rmse_deg", "max_error_deg", "final_error_deg", "iae_deg_s"):
        assert first[k] == second[k]
    # a flag overrides the file
    assert main(["simulate", "--scenario-file", str(sc), "--seed", "5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["seed"] == 5


def test_bad_scenario_file(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('[scenario]\nkind = "step"\nangle_deg = "big"\n')
    assert main(["simulate", "--scenario-file", str(f)]) == 2
    assert "angle_deg" in capsys.readouterr().err
    assert main(["simulate", "--scenario-file", str(tmp_path / "none.toml")]) == 2


def test_bench_refuses_an_out_path_under_a_file(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["bench", "--quick", "--out", str(f / "sub")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "output folder" in err[0] and str(f) in err[0]


@pytest.mark.slow
def test_bench_out_writes_json_and_plot(tmp_path):
    import json

    assert main(["bench", "--quick", "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "bench.json").read_text())
    assert res["mpc_fixed_us_median"] > 0 and res["machine"]["daqp_build"] in ("x86-64-v3", "generic")
    assert (tmp_path / "bench.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_plant_backend_and_log_rate(capsys, tmp_path):
    rc = main(["simulate", "--plant", "rigid-native", "--log-rate-hz", "1000", "--duration-s", "1", "--json",
               "--out", str(tmp_path)])
    assert rc == 0
    m = json.loads(capsys.readouterr().out)
    assert m["plant"] == "rigid-native" and m["log_rate_hz"] == 1000
    import numpy as np

    t = np.loadtxt(tmp_path / "pid_step_roll_seed0.csv", delimiter=",", skiprows=1, usecols=0)
    assert np.allclose(np.diff(t), 1e-3)


@pytest.mark.parametrize("argv", [["--log-rate-hz", "300"], ["--log-rate-hz", "nan"], ["--plant", "mujoko"]])
def test_bad_plant_or_log_rate_writes_nothing(argv, capsys, tmp_path):
    out = tmp_path / "new"
    try:
        rc = main(["simulate", "--duration-s", "1", "--out", str(out), *argv])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not out.exists()
