"""Disturbance detector (Algorithm 2) and its entry into the QP (the Fd term)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sphere_mpc.control.base import Measurement
from sphere_mpc.control.disturbance import DisturbanceDetector
from sphere_mpc.control.mpc import LinearMPC, disturbance_matrix, prediction_matrices
from sphere_mpc.control.mpc_pid import MpcPidController
from sphere_mpc.errors import ConfigError
from sphere_mpc.model.linear import hover_point
from sphere_mpc.params import Params


def test_fires_only_above_threshold_per_channel_and_decays():
    det = DisturbanceDetector(threshold=0.5, gain=0.1, decay=0.8)
    np.testing.assert_array_equal(det.update(np.array([0.49, -0.5, 0.3, 0.0])), np.zeros(4))
    assert det.fire_count == 0
    est = det.update(np.array([0.0, 0.7, -0.51, 0.0]))
    np.testing.assert_allclose(est, [0.0, 0.7, -0.51, 0.0])
    assert det.fire_count == 1 and list(det.fired) == [False, True, True, False]
    est = det.update(np.array([0.0, 0.1, -0.6, 0.0]))  # p below Th: decays; q above: replaced
    np.testing.assert_allclose(est, [0.0, 0.56, -0.6, 0.0])
    np.testing.assert_allclose(det.prediction_term(2.0), 0.1 * 2.0 * est)
    det.update(np.array([np.nan, 0.0, 0.0, 0.0]))  # non-finite residual ignored
    assert np.all(np.isfinite(det.estimate))


def test_disabled_detector_is_zero():
    det = DisturbanceDetector(threshold=0.0, gain=0.1, decay=0.5, enabled=False)
    np.testing.assert_array_equal(det.update(np.full(4, 10.0)), np.zeros(4))
    np.testing.assert_array_equal(det.prediction_term(2.0), np.zeros(4))


def test_bad_configuration_rejected():
    with pytest.raises(ConfigError):
        DisturbanceDetector(threshold=-1, gain=0.1, decay=0.5)
    with pytest.raises(ConfigError):
        DisturbanceDetector(threshold=0.5, gain=0.1, decay=1.0)


def test_disturbance_enters_prediction_through_sdbar():
    """Sdbar d adds the same per-step increment Dd d in every step: x_k gains sum_{i<k} A^i Dd d."""
    mpc = LinearMPC(Params())
    pm = mpc.prediction()
    d = np.array([0.0, 0.02, 0.0, 0.0])  # a roll-rate increment per step
    dx = (pm.Sdbar @ d).reshape(-1, 8)
    np.testing.assert_allclose(dx[:, 5], 0.02 * np.arange(1, mpc.horizon + 1))  # rate ramps
    assert np.all(np.diff(dx[:, 1]) > 0)  # roll angle accelerates away
    ref = prediction_matrices(mpc.model.A, mpc.model.B, disturbance_matrix(), mpc.model.offset, mpc.horizon)
    np.testing.assert_allclose(ref.Sdbar, pm.Sdbar)


def test_qp_unchanged_with_zero_disturbance_and_counteracts_a_kick():
    mpc = LinearMPC(Params())
    x0, _ = hover_point(Params(), z_m=1.0)
    ref = np.array([1.0, 0.0, 0.0, 0.0])
    a = mpc.solve(x0, ref)
    b = mpc.solve(x0, ref, disturbance=np.zeros(4))
    np.testing.assert_allclose(a.plan, b.plan, atol=1e-9)
    c = mpc.solve(x0, ref, disturbance=np.array([0.0, 0.05, 0.0, 0.0]))
    assert c.plan[0, 1] < a.plan[0, 1] - 1e-3  # a positive roll-rate disturbance: negative roll torque


def _meas(t, roll=0.0, p=0.0, z=1.0):
    return Measurement(t_s=t, euler_rad=np.array([roll, 0.0, 0.0]), rates_rad_s=np.array([p, 0.0, 0.0]),
                       z_m=z, vz_m_s=0.0, voltage_v=11.5)


def test_controller_detector_threshold_and_switch():
    params = Params()
    ref = np.array([1.0, 0.0, 0.0, 0.0])
    on = MpcPidController(params, suppression=True)
    off = MpcPidController(params, suppression=False)
    for c in (on, off):
        c.set_input_delay(0.0)
    th = params.mpc.disturbance_threshold
    # quiet hover: no residual above Th, commands identical with and without suppression
    for i in range(5):
        ca = on.update(i * 0.01, _meas(i * 0.01), ref)
        cb = off.update(i * 0.01, _meas(i * 0.01), ref)
        np.testing.assert_allclose(ca.setpoint, cb.setpoint, atol=1e-12)
    assert on.detector.fire_count == 0
    # a kick: the roll rate jumps by more than Th in one cycle
    t = 0.05
    ca = on.update(t, _meas(t, p=2 * th), ref)
    cb = off.update(t, _meas(t, p=2 * th), ref)
    assert on.detector.fire_count == 1 and off.detector.fire_count == 0
    np.testing.assert_array_equal(off.last_disturbance, np.zeros(4))
    assert on.last_disturbance[1] > 0
    assert ca.setpoint[0] < cb.setpoint[0]  # suppression brakes harder against the kick
    # a jump just below Th does not fire
    c3 = MpcPidController(params)
    c3.set_input_delay(0.0)
    c3.update(0.0, _meas(0.0), ref)
    c3.update(0.01, _meas(0.01, p=0.9 * th), ref)
    assert c3.detector.fire_count == 0


def test_suppression_off_qp_equals_plain_mpc():
    params = replace(Params(), mpc=replace(Params().mpc, suppression=False))
    c = MpcPidController(params)
    c.set_input_delay(0.0)
    ref = np.array([1.0, 0.2, 0.0, 0.0])
    c.update(0.0, _meas(0.0), ref)
    cmd = c.update(0.01, _meas(0.01, p=3.0), ref)
    x = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 3.0, 0.0, 0.0])
    plain = LinearMPC(params).solve(c.predictor.predict(c._hover_prop, x, 0.01, 0.01), ref)
    np.testing.assert_allclose(cmd.setpoint, plain.states[params.mpc.lookahead_steps - 1, 5:8], atol=1e-9)
