"""Metrics against closed-form responses."""

import math

import numpy as np
import pytest

from sphere_mpc.sim.metrics import compute_metrics


def first_order(T=0.2, A_deg=30.0, t_step=0.5, n=200001, t_end=5.0):
    t = np.linspace(0, t_end, n)
    y = np.where(t >= t_step, A_deg * (1 - np.exp(-(t - t_step) / T)), 0.0)
    ref = np.where(t >= t_step, A_deg, 0.0)
    return t, np.radians(ref), np.radians(y)


def test_first_order_step():
    T, A = 0.2, 30.0
    t, ref, y = first_order(T, A)
    m = compute_metrics(t, ref, y, step_times_s=[0.5])
    assert m["rise_time_s"] == pytest.approx(T * math.log(9), abs=1e-4)
    assert m["settling_time_s"] == pytest.approx(T * math.log(50), abs=1e-4)  # 2 % band
    assert m["overshoot_deg"] == pytest.approx(0.0, abs=1e-12)
    assert m["iae_deg_s"] == pytest.approx(A * T, rel=1e-4)
    assert m["itae_deg_s2"] == pytest.approx(A * T * (0.5 + T), rel=1e-3)  # int (t0 + s) A e^{-s/T} ds
    assert m["arpi"] == pytest.approx(1.0 / T, rel=1e-4)
    assert m["final_error_deg"] == pytest.approx(A * math.exp(-4.5 / T), abs=1e-9)


def test_second_order_overshoot():
    zeta, wn, A = 0.3, 10.0, 20.0
    t = np.linspace(0, 4, 400001)
    wd = wn * math.sqrt(1 - zeta ** 2)
    phi = math.acos(zeta)
    y = A * (1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / math.sqrt(1 - zeta ** 2))
    m = compute_metrics(t, np.radians(np.full_like(t, A)), np.radians(y), step_times_s=[0.0])
    assert m["overshoot_deg"] == pytest.approx(A * math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)), rel=1e-4)


def test_rmse_and_max_of_known_signal():
    t = np.linspace(0, 1, 100001)
    e = np.radians(2.0) * np.sin(2 * np.pi * 5 * t)
    m = compute_metrics(t, e, np.zeros_like(t))
    assert m["rmse_deg"] == pytest.approx(2.0 / math.sqrt(2), rel=1e-4)
    assert m["max_error_deg"] == pytest.approx(2.0, rel=1e-6)
    assert m["arpi"] is None and m["overshoot_deg"] is None


def test_yaw_error_wraps():
    t = np.linspace(0, 1, 11)
    m = compute_metrics(t, np.full(11, math.radians(179.0)), np.full(11, math.radians(-179.0)), wrap=True)
    assert m["max_error_deg"] == pytest.approx(2.0)
