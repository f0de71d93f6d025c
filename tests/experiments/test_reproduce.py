"""`reproduce` end to end on the real simulator: report contents traced back to the stored trials,
resume without recomputation, identical tables locally and through Dask, bad input."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sphere_mpc.experiments.cli import main as cli_main
from sphere_mpc.experiments.pipeline import run_pipeline
from sphere_mpc.experiments.runner import (
    InlineExecutor,
    ProcessExecutor,
    TrialStore,
    make_executor,
)
from sphere_mpc.experiments.studies import PAPER_TABLE4, TABLE4_ROWS, StudyConfig

TINY = StudyConfig(quick=True, table4_trials=2, arpi_trials=2, tracking_s=2.0, step_s=1.2, disturbance_s=1.5,
                   voltage_s=2.0, delay_steps=(0, 5), tune_budget=2, tune_batch=2, tune_seeds=(1,), claim_seeds=3,
                   collision_s=2.0, loss_rates=(0.0, 0.3), section_v=False)  # section V: test_section_v.py


def _tables(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((d / "tables").glob("*.csv"))}


def _stored(d: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in (d / "trials").glob("*/*.json")]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    with ProcessExecutor(2) as ex:
        outcome = run_pipeline(out, TINY, None, ex, progress=False)
    return out, outcome


def test_report_has_every_figure_table_and_claims(tiny_run):
    out, outcome = tiny_run
    html = (out / "report.html").read_text()
    imgs = re.findall(r'<img[^>]+src="data:image/png;base64,', html)
    pngs = sorted((out / "figures").glob("*.png"))
    assert len(imgs) == len(pngs) >= 6
    assert "claim" in html.lower() and "paper (real flight)" in html
    assert "gives no formula" in html  # ARPI: the paper defines none
    for name in ("report.md", "manifest.json"):
        assert (out / name).exists()
    with open(out / "tables" / "table4_model_uncertainty.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["condition"] for r in rows] == list(TABLE4_ROWS)
    for r in rows:  # every row also appears in the HTML
        assert f"<td>{r['condition']}</td>" in html
    assert (out / "tables" / "table4_model_uncertainty_paper-table2.csv").exists()
    claims = json.loads((out / "tables" / "claims.json").read_text())["rows"]
    assert {c["params"] for c in claims} == {"paper-corrected", "paper-table2"}
    assert all(c["verdict"] in ("holds", "does not hold", "inconclusive", "not testable") for c in claims)
    assert all({"ci_low", "ci_high", "reading", "testable_if"} <= c.keys() for c in claims)
    for c in claims:  # an interval is ordered and in the row's unit; a not-testable row says what would fix it
        if c["ci_low"] is not None:
            assert c["ci_low"] <= c["ci_high"], c["claim"]
        if c["verdict"] == "not testable":
            assert c["testable_if"], c["claim"]
    m = json.loads((out / "manifest.json").read_text())
    assert m["version"] and "paper-table2" in m["params"] and m["trials"]["computed"] == outcome.stats.computed
    assert m["study_config"]["table4_trials"] == 2 and m["wall_time_s"] > 0


def test_table4_numbers_come_from_the_stored_trials(tiny_run):
    """Recompute Table IV's mean/SD independently from the trial files on disk."""
    out, _ = tiny_run
    docs = [d for d in _stored(out) if d["trial"]["study"] == "table4" and d["trial"]["params_name"] ==
            "paper-corrected"]
    with open(out / "tables" / "table4_model_uncertainty.csv") as fh:
        rows = {r["condition"]: r for r in csv.DictReader(fh)}
    for cond in TABLE4_ROWS:
        for ctrl in ("PID", "PID (tuned)", "MPC-PID"):
            vals = [d["result"]["rmse_deg"] for d in docs if d["trial"]["label"] == f"{cond}|{ctrl}"]
            assert len(vals) == TINY.table4_trials
            assert math.isclose(float(rows[cond][f"{ctrl} mean"]), float(np.mean(vals)), rel_tol=1e-12)
            assert math.isclose(float(rows[cond][f"{ctrl} SD"]), float(np.std(vals, ddof=1)), rel_tol=1e-9)
        # the paper's columns are the paper's numbers, not ours
        assert float(rows[cond]["paper (real flight) MPC-PID mean"]) == PAPER_TABLE4[cond][0][0]
    # the plant changed, the controller did not: +30% mass trials differ from baseline, same seeds
    base = {d["trial"]["seed"]: d for d in docs if d["trial"]["label"] == "baseline|MPC-PID"}
    heavy = {d["trial"]["seed"]: d for d in docs if d["trial"]["label"] == "+30% mass|MPC-PID"}
    assert base.keys() == heavy.keys()
    for s in base:
        assert heavy[s]["trial"]["scenario"]["mass_scale"] == 1.3
        assert heavy[s]["trial"]["params"] == base[s]["trial"]["params"]
        assert heavy[s]["result"]["rmse_deg"] != base[s]["result"]["rmse_deg"]


def test_tuned_pid_uses_disjoint_seeds_and_is_in_table4(tiny_run):
    out, _ = tiny_run
    docs = _stored(out)
    train = {d["trial"]["seed"] for d in docs if d["trial"]["study"] == "tuning"}
    evals = {d["trial"]["seed"] for d in docs if d["trial"]["study"] != "tuning"}
    assert train == set(TINY.tune_seeds) and not train & evals
    tuned = json.loads((out / "tuning" / "paper-corrected.json").read_text())
    assert tuned["best_cost_deg"] <= tuned["table3_cost_deg"]
    t4 = [d for d in docs if d["trial"]["study"] == "table4" and d["trial"]["label"].endswith("|PID (tuned)")
          and d["trial"]["params_name"] == "paper-corrected"]
    assert t4 and all(d["trial"]["params"]["pid"]["angle_gains"] == tuned["override"]["pid"]["angle_gains"]
                      for d in t4)


def test_rerun_loads_everything_and_tables_are_byte_identical(tiny_run, tmp_path):
    out, first = tiny_run
    before = _tables(out)
    with ProcessExecutor(2) as ex:
        again = run_pipeline(out, TINY, None, ex, progress=False)
    assert again.stats.computed == 0 and again.stats.loaded == first.stats.computed + first.stats.loaded
    assert _tables(out) == before
    # a fresh folder with one local worker process gives the same bytes
    with ProcessExecutor(1) as ex:
        run_pipeline(tmp_path / "p2", TINY, None, ex, progress=False)
    assert _tables(tmp_path / "p2") == before


def test_dask_local_cluster_gives_byte_identical_tables(tiny_run, tmp_path, dask_cluster):
    out, _ = tiny_run
    with make_executor(scheduler=dask_cluster.scheduler_address) as ex:
        assert ex.warnings == []  # the workers run under deterministic_env()
        o = run_pipeline(tmp_path / "dask", TINY, None, ex, progress=False)
    assert o.stats.loaded == 0
    assert _tables(tmp_path / "dask") == _tables(out)


def test_dask_workers_with_another_qp_solver_build_are_warned_about(dask_cluster, monkeypatch):
    """A worker whose DAQP binary differs from this machine's gets a warning (its trials would be stored under
    this machine's keys). Simulated by giving this process another build name: the workers report their own."""
    import sphere_mpc.control.mpc as mpc_mod

    real = mpc_mod.qp_solver_build()
    monkeypatch.setattr(mpc_mod, "qp_solver_build", lambda: "daqp 0.0 other-build")
    with make_executor(scheduler=dask_cluster.scheduler_address) as ex:
        assert any("another QP solver build" in w and real in w for w in ex.warnings)


def test_params_file_is_the_main_set_and_printed_back(tmp_path):
    f = tmp_path / "heavy.toml"
    f.write_text('base = "paper-corrected"\nname = "heavy"\n[vehicle]\nmass_kg = 1.4\n')
    cfg = StudyConfig(quick=True, table4_trials=1, arpi_trials=1, tracking_s=1.0, step_s=1.0, disturbance_s=1.5,
                      voltage_s=1.0, delay_steps=(0,), tune_budget=1, tune_batch=1, tune_seeds=(1,), section_v=False)
    with ProcessExecutor(2) as ex:
        run_pipeline(tmp_path / "r", cfg, str(f), ex, progress=False)
    m = json.loads((tmp_path / "r" / "manifest.json").read_text())
    assert m["parameter_sets"] == ["heavy", "paper-table2"]
    assert "mass_kg = 1.4" in m["params"]["heavy"]
    docs = [d for d in _stored(tmp_path / "r") if d["trial"]["params_name"] == "heavy"]
    assert docs and all(d["trial"]["params"]["vehicle"]["mass_kg"] == 1.4 for d in docs)
    assert all(d["trial"]["params"]["mpc"]["max_solve_time_s"] == 10.0 for d in docs)


def _one_line_exit2(argv, capsys):
    rc = cli_main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, err
    assert len(err) == 1 and "error" in err[0]
    return err[0]


def test_bad_input_one_line_exit_2_and_nothing_lost(tmp_path, capsys):
    out = tmp_path / "out"
    store = TrialStore(out)
    # something already computed
    from repro_toy import toy_trials

    from sphere_mpc.experiments.runner import run_trials

    run_trials(toy_trials(3), store, InlineExecutor(), progress=False)
    before = {p: p.read_bytes() for p in (out / "trials").rglob("*.json")}
    assert "--trials" in _one_line_exit2(["--out", str(out), "--trials", "0"], capsys)
    assert "--workers" in _one_line_exit2(["--out", str(out), "--workers", "0"], capsys)
    t0 = time.monotonic()
    assert "scheduler" in _one_line_exit2(["--out", str(out), "--scheduler", "tcp://127.0.0.1:9"], capsys)
    assert time.monotonic() - t0 < 20
    assert "scheduler" in _one_line_exit2(["--out", str(out), "--scheduler", "127.0.0.1:9"], capsys)
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle\nmass_kg = ")
    assert "bad.toml" in _one_line_exit2(["--out", str(out), "--params", str(bad)], capsys)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[vehicle]\nmass_gk = 1.0\n")
    assert "mass_gk" in _one_line_exit2(["--out", str(out), "--params", str(unknown)], capsys)
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    assert "output" in _one_line_exit2(["--out", str(blocker / "sub")], capsys)
    assert "output" in _one_line_exit2(["--out", str(blocker)], capsys)
    assert {p: p.read_bytes() for p in (out / "trials").rglob("*.json")} == before
    assert not (out / "report.html").exists()


def test_interrupted_quick_run_resumes_without_recomputing(tmp_path):
    """Ctrl-C a real `reproduce --quick` midway; the rerun finishes and loads every finished trial."""
    out = tmp_path / "r"
    cmd = [sys.executable, "-m", "sphere_mpc.experiments.cli", "--quick", "--trials", "1", "--out", str(out),
           "--workers", "2", "--no-progress"]
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    store = TrialStore(out)
    deadline = time.monotonic() + 90
    while store.count() < 30 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the run finished before it could be interrupted")
    assert proc.returncode == 130, err
    assert "rerun to resume" in err.strip().splitlines()[-1]
    finished = {p: p.read_bytes() for p in (out / "trials").glob("*/*.json")}
    assert finished and not (out / "report.html").exists()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    m = re.search(r"(\d+) trials computed, (\d+) loaded", r.stdout)
    computed, loaded = int(m.group(1)), int(m.group(2))
    assert loaded == len(finished)
    assert computed == store.count() - len(finished)
    for p, b in finished.items():
        assert p.read_bytes() == b
    assert (out / "report.html").exists()


@pytest.mark.slow
def test_quick_cli_writes_a_complete_report(tmp_path):
    """The whole --quick run end to end (its 2-minute budget is measured by the acceptance check, not here:
    wall-clock limits do not belong in tests)."""
    r = subprocess.run([sys.executable, "-m", "sphere_mpc.experiments.cli", "--quick", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=300, env=dict(os.environ, MPLBACKEND="Agg"))
    assert r.returncode == 0, r.stderr
    html = (tmp_path / "report.html").read_text()
    assert len(re.findall(r'<img[^>]+src="data:image', html)) >= 6


def test_a_controller_that_cannot_be_built_fails_the_run(tmp_path, monkeypatch, capsys):
    """The comparison is what the paper is about: without MPC-PID the run fails (one line, exit 1) before any
    trial runs, instead of reporting its claims as 'not tested'."""
    from dataclasses import replace

    from sphere_mpc.control import registry
    from sphere_mpc.errors import ControllerError

    def no_solver(params, **switches):
        raise ImportError("No module named 'daqp'")

    monkeypatch.setitem(registry._ENTRIES, "mpc-pid", replace(registry.entry("mpc-pid"), factory=no_solver))
    with InlineExecutor() as ex, pytest.raises(ControllerError, match="controller 'mpc-pid' cannot be built"):
        run_pipeline(tmp_path / "a", TINY, None, ex, progress=False)
    assert not _stored(tmp_path / "a")
    rc = cli_main(["--quick", "--workers", "1", "--no-progress", "--out", str(tmp_path / "b")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1
    assert err == ["sphere-mpc reproduce: error: controller 'mpc-pid' cannot be built: ImportError: "
                   "No module named 'daqp'"]
    assert not (tmp_path / "b" / "report.html").exists()
