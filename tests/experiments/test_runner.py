"""The trial engine: keys, atomic store, resume after a kill, identical results for every executor."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from repro_toy import TOY_FN, toy_trials

from sphere_mpc.experiments.runner import (
    InlineExecutor,
    ProcessExecutor,
    RunStats,
    SchedulerError,
    Trial,
    TrialError,
    TrialStore,
    canonical_json,
    make_executor,
    run_trials,
    trial_key,
)

HERE = Path(__file__).resolve().parent


def _table(results):
    return canonical_json([[r["rmse_deg"], r["max_error_deg"], r["seed"]] for r in results])


def test_key_changes_with_every_field_and_not_with_dict_order():
    t = toy_trials(1)[0]
    k = trial_key(t)
    assert len(k) == 64 and int(k, 16) >= 0
    same = Trial(study=t.study, label=t.label, params_name=t.params_name, params={"b": [1, 2], "a": 1.0},
                 controller=t.controller, switches=dict(t.switches),
                 scenario=dict(reversed(t.scenario.items())), seed=t.seed, fn=TOY_FN)
    assert trial_key(same) == k
    variants = [
        {"seed": t.seed + 1}, {"controller": "other"}, {"params": {"a": 1.0000001, "b": [1, 2]}},
        {"switches": {"gain": 2.0}}, {"scenario": {"sleep_s": 0.0, "bias": 0.6}}, {"series": True},
    ]
    keys = set()
    for v in variants:
        d = {f: getattr(t, f) for f in ("study", "label", "params_name", "params", "controller", "switches",
                                         "scenario", "seed", "series", "fn")}
        d.update(v)
        keys.add(trial_key(Trial(**d)))
    assert k not in keys and len(keys) == len(variants)


def test_nonfinite_configuration_is_rejected():
    t = toy_trials(1)[0]
    bad = Trial(study="x", label="x", params_name="x", params={"a": float("nan")}, controller="pid",
                fn=TOY_FN)
    with pytest.raises(ValueError, match="non-finite"):
        trial_key(bad)
    assert trial_key(t)


def test_store_layout_atomic_and_resume(tmp_path):
    trials = toy_trials(6)
    store = TrialStore(tmp_path)
    s1 = RunStats()
    r1 = run_trials(trials, store, InlineExecutor(), progress=False, stats=s1)
    assert (s1.computed, s1.loaded) == (6, 0)
    for t in trials:
        p = tmp_path / "trials" / t.key[:2] / f"{t.key}.json"
        doc = json.loads(p.read_text())
        assert doc["key"] == t.key and doc["trial"]["seed"] == t.seed
    assert not list(tmp_path.rglob("*.tmp"))
    s2 = RunStats()
    r2 = run_trials(trials, store, InlineExecutor(), progress=False, stats=s2)
    assert (s2.computed, s2.loaded) == (0, 6)
    assert _table(r1) == _table(r2)


def test_corrupt_or_foreign_file_is_recomputed(tmp_path):
    trials = toy_trials(3)
    store = TrialStore(tmp_path)
    run_trials(trials, store, InlineExecutor(), progress=False)
    store.path(trials[0].key).write_text("{not json")
    store.path(trials[1].key).write_bytes(store.path(trials[2].key).read_bytes())  # another trial's file
    s = RunStats()
    res = run_trials(trials, store, InlineExecutor(), progress=False, stats=s)
    assert (s.computed, s.loaded) == (2, 1)
    assert [r["seed"] for r in res] == [t.seed for t in trials]


def test_duplicates_computed_once(tmp_path):
    t = toy_trials(2)
    s = RunStats()
    res = run_trials([t[0], t[1], t[0]], TrialStore(tmp_path), InlineExecutor(), progress=False, stats=s)
    assert s.computed == 2 and res[0] == res[2]


def test_trial_failure_names_the_trial_and_keeps_finished(tmp_path):
    ok = toy_trials(3)
    bad = Trial(study="toy", label="broken", params_name="toy", params={}, controller="pid",
                scenario={"fail": True}, seed=7, fn=TOY_FN)
    store = TrialStore(tmp_path)
    with ProcessExecutor(2) as ex, pytest.raises(TrialError, match="broken"):
        run_trials([*ok, bad], store, ex, progress=False)
    with pytest.raises(RuntimeError, match="toy failure"):
        run_trials([bad], store, InlineExecutor(), progress=False)
    s = RunStats()
    run_trials(ok, store, InlineExecutor(), progress=False, stats=s)
    assert s.loaded + s.computed == 3 and s.loaded >= 1


def test_same_results_inline_processes_and_worker_counts(tmp_path):
    trials = toy_trials(9, sleep_s=0.01)
    tables = []
    for i, ex in enumerate([InlineExecutor(), ProcessExecutor(2), ProcessExecutor(3)]):
        with ex:
            tables.append(_table(run_trials(trials, TrialStore(tmp_path / str(i)), ex, progress=False)))
    assert tables[0] == tables[1] == tables[2]


def test_dask_local_cluster_gives_byte_identical_results(tmp_path, dask_cluster):
    trials = toy_trials(8, sleep_s=0.01)
    with ProcessExecutor(2) as ex:
        local = _table(run_trials(trials, TrialStore(tmp_path / "local"), ex, progress=False))
    with make_executor(scheduler=dask_cluster.scheduler_address) as ex:
        assert "dask" in ex.description
        s = RunStats()
        dask_res = run_trials(trials, TrialStore(tmp_path / "dask"), ex, progress=False, stats=s)
    assert s.computed == 8
    assert _table(dask_res) == local
    a = sorted(p.name for p in (tmp_path / "local").rglob("*.json"))
    b = sorted(p.name for p in (tmp_path / "dask").rglob("*.json"))
    assert a == b


def test_unreachable_scheduler_fails_fast():
    t0 = time.monotonic()
    with pytest.raises(SchedulerError, match="cannot reach"):
        make_executor(scheduler="tcp://127.0.0.1:9")
    assert time.monotonic() - t0 < 20


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_killed_run_resumes_without_recomputing(tmp_path, sig):
    n = 16
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))
    cmd = [sys.executable, "-m", "repro_toy", str(tmp_path), str(n), "0.15", "2"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    store = TrialStore(tmp_path)
    deadline = time.monotonic() + 60
    while store.count() < 4 and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, sig)
    proc.wait(timeout=30)
    done_before = {p: p.read_bytes() for p in (tmp_path / "trials").glob("*/*.json")}
    assert 4 <= len(done_before) < n, "the kill came too late to test resuming"
    # SIGKILL may leave a temporary file, never a partial file under a final name
    assert not list(tmp_path.rglob("*.tmp")) or sig == signal.SIGKILL
    for b in done_before.values():
        json.loads(b)  # every file under a final name is complete
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120, check=True)
    stats = json.loads(out.stdout.strip().splitlines()[-1])
    assert stats["n"] == n
    assert stats["loaded"] == len(done_before)
    assert stats["computed"] == n - len(done_before)
    for p, b in done_before.items():
        assert p.read_bytes() == b  # finished trials were not rewritten
