"""The real trial function: plain JSON numbers, interrupted runs never stored, stopped runs flagged."""

from __future__ import annotations

import json

import numpy as np
import pytest

import sphere_mpc.sim as sim_pkg
from sphere_mpc.experiments.runner import InlineExecutor, RunStats, TrialStore, run_trials
from sphere_mpc.experiments.studies import MPC_PID, PID, make_trial
from sphere_mpc.experiments.trials import disturbance_numbers, run_sim_trial
from sphere_mpc.params import load_params
from sphere_mpc.sim import StopReason


def _trial(spec=PID, **sc):
    scenario = {"kind": "step", "axis": "roll", "angle_deg": 10.0, "duration_s": 1.0, **sc}
    return make_trial("t", "x", load_params(), spec, scenario, seed=5, series=True)


def test_result_is_plain_json_and_series_downsampled():
    r = run_sim_trial(_trial())
    assert r["ok"] and json.loads(json.dumps(r, allow_nan=False)) == r
    assert 0 < r["rmse_deg"] < 10 and r["arpi"] > 0
    assert "wall_time_s" not in r and not any(k.startswith("solve_time") for k in r)
    assert len(r["series"]["t_s"]) <= 600 and r["series"]["ref_deg"][-1] == pytest.approx(10.0)


def test_same_trial_same_result_and_seed_matters():
    a, b = run_sim_trial(_trial(MPC_PID)), run_sim_trial(_trial(MPC_PID))
    assert a == b
    t = _trial(MPC_PID)
    other = make_trial("t", "x", load_params(), MPC_PID, dict(t.scenario), seed=6, series=True)
    assert run_sim_trial(other)["rmse_deg"] != a["rmse_deg"]


class _Fake:
    def __init__(self, stop):
        self.stop_reason = stop
        n = 50
        self.t_s = np.linspace(0, 1, n)
        self.euler_rad = np.zeros((n, 3))
        self.rates_rad_s = np.zeros((n, 3))
        self.reference = np.zeros((n, 4))
        self.z_m = np.ones(n)
        self.voltage_v = np.full(n, 11.0)

    def metrics(self):
        return {"rmse_deg": 0.1}


def test_interrupted_simulation_is_never_stored(tmp_path, monkeypatch):
    monkeypatch.setattr(sim_pkg, "simulate", lambda p, c, s: _Fake(StopReason.INTERRUPTED))
    store = TrialStore(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        run_trials([_trial()], store, InlineExecutor(), progress=False)
    assert store.count() == 0


def test_stopped_run_is_flagged_not_counted(tmp_path, monkeypatch):
    monkeypatch.setattr(sim_pkg, "simulate", lambda p, c, s: _Fake(StopReason.NON_FINITE_STATE))
    s = RunStats()
    (r,) = run_trials([_trial()], TrialStore(tmp_path), InlineExecutor(), progress=False, stats=s)
    assert r["ok"] is False and "non-finite" in r["error"] and s.computed == 1


def test_disturbance_numbers_against_hand_computed_signal():
    t = np.arange(0, 3, 0.01)
    ref = np.zeros_like(t)
    ang = np.where(t >= 1.0, 8.0 * np.exp(-(t - 1.0) / 0.2), 0.0)  # 8 deg, decays with tau 0.2 s
    d = disturbance_numbers(t, ang, ref, 1.0, band_deg=1.0)
    assert d["peak_deviation_deg"] == pytest.approx(8.0)
    # 8 exp(-x/0.2) = 1 -> x = 0.2 ln 8 = 0.4159; first sample inside the band after that
    assert d["recovery_time_s"] == pytest.approx(0.42, abs=0.011)
    never = disturbance_numbers(t, np.where(t >= 1.0, 5.0, 0.0), ref, 1.0)
    assert np.isnan(never["recovery_time_s"])
