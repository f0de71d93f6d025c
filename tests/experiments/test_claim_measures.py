"""The measures the new claims read, on signals whose answer is known in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from sphere_mpc.experiments.studies.collision import return_numbers
from sphere_mpc.experiments.studies.delay import initial_change_deg
from sphere_mpc.experiments.studies.step import rate_reversals


def _run(t, angle, ref, **extra):
    series = {"t_s": list(t), "angle_deg": list(angle), "ref_deg": list(ref), "rate_deg_s": [0.0] * len(t)}
    return {"ok": True, "series": series, **extra}


def test_rate_reversals_count_sign_changes_beyond_the_band():
    t = np.linspace(0.0, 2.0, 4001)
    rate = 20.0 * np.sin(2 * np.pi * 2.0 * t)  # 2 Hz: a sign change every 0.25 s, 7 of them inside (0, 2)
    assert rate_reversals(t, rate, 0.0) == 7
    assert rate_reversals(t, rate, 1.0) == 3  # after t = 1 s: at 1.25, 1.5, 1.75
    assert rate_reversals(t, 4.0 * np.sin(2 * np.pi * 2.0 * t), 0.0) == 0  # inside the ±5 deg/s band: noise
    noisy = np.where(t < 1.0, 30.0, -30.0) + np.where(np.arange(t.size) % 2, 3.0, -3.0)  # chatter inside the band
    assert rate_reversals(t, noisy, 0.0) == 1


def test_initial_change_is_the_move_toward_the_target_over_the_window():
    t = np.arange(0.0, 1.0, 0.004)
    ref = np.where(t >= 0.5, 30.0, 0.0)
    ang = np.where(t >= 0.5, 100.0 * (t - 0.5), 0.0)  # 100 deg/s from the step: 5 deg after 50 ms
    assert initial_change_deg(_run(t, ang, ref), 0.05) == pytest.approx(5.0, abs=0.45)
    assert initial_change_deg(_run(t, np.zeros_like(t), ref), 0.05) == 0.0
    assert initial_change_deg(_run(t, -ang, -ref), 0.05) == pytest.approx(5.0, abs=0.45)  # a negative step


def test_return_numbers_overshoot_and_censoring():
    t = np.arange(0.0, 4.0, 0.005)
    ref = np.zeros_like(t)
    # after t = 1 s: a 30 deg excursion that decays through zero to -2 deg and back (a damped cosine)
    tau = np.clip(t - 1.0, 0.0, None)
    err = np.where(t >= 1.0, 30.0 * np.exp(-tau / 0.6) * np.cos(2 * np.pi * 0.5 * tau), 0.0)
    r = _run(t, err, ref, peak_deviation_deg=30.0, recovery_time_s=2.0)
    got = return_numbers(r, 4.0)
    # closed form: the first minimum of exp(-x/0.6) cos(pi x) after the zero crossing at x = 0.5
    x = np.linspace(0.5, 2.0, 200001)
    want = float(np.max(-30.0 * np.exp(-x / 0.6) * np.cos(np.pi * x)))
    assert got["overshoot_deg"] == pytest.approx(want, rel=2e-3)
    assert got["converged"] == 1.0 and got["censored"] == 0.0 and got["return_time_s"] == 2.0
    never = return_numbers(_run(t, err, ref, peak_deviation_deg=30.0, recovery_time_s=None), 4.0)
    assert never["censored"] == 1.0 and never["converged"] == 0.0 and never["return_time_s"] == 3.0
