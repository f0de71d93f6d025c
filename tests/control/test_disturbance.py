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
    det = DisturbanceDetector(threshold=np.array([5.0, 50.0, 50.0, 50.0]), gain=0.1, decay=0.8)
    np.testing.assert_array_equal(det.update(np.array([4.9, -50.0, 30.0, 0.0])), np.zeros(4))
    assert det.fire_count == 0
    est = det.update(np.array([0.0, 70.0, -51.0, 0.0]))
    np.testing.assert_allclose(est, [0.0, 70.0, -51.0, 0.0])
    assert det.fire_count == 1 and list(det.fired) == [False, True, True, False]
    est = det.update(np.array([5.1, 10.0, -60.0, 0.0]))  # z above its own Th; p below: decays; q replaced
    np.testing.assert_allclose(est, [5.1, 56.0, -60.0, 0.0])
    np.testing.assert_allclose(det.prediction_term(0.02), 0.1 * 0.02 * est)
    assert det.step_decay(2.0) == pytest.approx(0.64)
    det.update(np.array([np.nan, 0.0, 0.0, 0.0]))  # non-finite residual ignored
    assert np.all(np.isfinite(det.estimate))


def test_disabled_detector_is_zero():
    det = DisturbanceDetector(threshold=0.0, gain=0.1, decay=0.5, enabled=False)
    np.testing.assert_array_equal(det.update(np.full(4, 10.0)), np.zeros(4))
    np.testing.assert_array_equal(det.prediction_term(0.02), np.zeros(4))


def test_bad_configuration_rejected():
    with pytest.raises(ConfigError):
        DisturbanceDetector(threshold=-1, gain=0.1, decay=0.5)
    with pytest.raises(ConfigError):
        DisturbanceDetector(threshold=0.5, gain=0.1, decay=1.0)


@pytest.mark.parametrize("rho", [1.0, 0.64, 0.0])
def test_disturbance_enters_prediction_through_sdbar(rho):
    """Step k's increment is d rho^k: on the hover model the rates are pure integrators of it, so the rate of
    x_k is the geometric sum d (1 - rho^k) / (1 - rho) (k d when held), and every block equals the roll-out."""
    mpc = LinearMPC(Params(), disturbance_decay_per_step=rho)
    pm = mpc.prediction()
    d = np.array([0.0, 0.02, 0.0, 0.0])  # a roll-rate increment in the first step
    dx = (pm.Sdbar @ d).reshape(-1, 8)
    k = np.arange(1, mpc.horizon + 1)
    closed = 0.02 * k if rho == 1.0 else 0.02 * (1 - rho ** k) / (1 - rho)
    np.testing.assert_allclose(dx[:, 5], closed, rtol=1e-12, atol=1e-15)
    a, e = mpc.model.A, disturbance_matrix()
    x = np.zeros(8)
    for i in range(mpc.horizon):  # the definition, step by step
        x = a @ x + e @ d * rho ** i
        np.testing.assert_allclose(dx[i], x, rtol=1e-12, atol=1e-15)
    ref = prediction_matrices(mpc.model.A, mpc.model.B, disturbance_matrix(), mpc.model.offset, mpc.horizon, rho)
    np.testing.assert_allclose(ref.Sdbar, pm.Sdbar)


def test_default_decay_per_step_is_the_detectors():
    p = Params()
    rho = LinearMPC(p).d_decay
    assert rho == pytest.approx(p.mpc.disturbance_decay ** (p.mpc.step_s * p.timing.outer_rate_hz))


def test_qp_unchanged_with_zero_disturbance_and_counteracts_a_kick():
    mpc = LinearMPC(Params())
    x0, _ = hover_point(Params(), z_m=1.0)
    ref = np.array([1.0, 0.0, 0.0, 0.0])
    a = mpc.solve(x0, ref)
    b = mpc.solve(x0, ref, disturbance=np.zeros(4))
    np.testing.assert_allclose(a.plan, b.plan, atol=1e-9)
    c = mpc.solve(x0, ref, disturbance=np.array([0.0, 0.05, 0.0, 0.0]))
    assert c.plan[0, 1] < a.plan[0, 1] - 1e-3  # a positive roll-rate disturbance: negative roll torque


def _meas(t, roll=0.0, p=0.0, z=1.0, tau=None):
    return Measurement(t_s=t, euler_rad=np.array([roll, 0.0, 0.0]), rates_rad_s=np.array([p, 0.0, 0.0]),
                       z_m=z, vz_m_s=0.0, voltage_v=11.5, applied_torque_nm=tau)


def test_controller_detector_threshold_and_switch():
    params = Params()
    ref = np.array([1.0, 0.0, 0.0, 0.0])
    on = MpcPidController(params, suppression=True)
    off = MpcPidController(params, suppression=False)
    for c in (on, off):
        c.set_input_delay(0.0)
    th = params.mpc.disturbance_threshold_rad_s2
    dt = 0.01
    # quiet hover: no residual above Th, commands identical with and without suppression
    for i in range(5):
        ca = on.update(i * dt, _meas(i * dt), ref)
        cb = off.update(i * dt, _meas(i * dt), ref)
        np.testing.assert_allclose(ca.setpoint, cb.setpoint, atol=1e-12)
    assert on.detector.fire_count == 0
    # a kick: the roll rate jumps by twice Th's increment in one cycle (rad/s^2 x cycle)
    t = 0.05
    ca = on.update(t, _meas(t, p=2 * th * dt), ref)
    cb = off.update(t, _meas(t, p=2 * th * dt), ref)
    assert on.detector.fire_count == 1 and off.detector.fire_count == 0
    np.testing.assert_array_equal(off.last_disturbance, np.zeros(4))
    assert on.last_disturbance[1] > 0
    assert ca.setpoint[0] < cb.setpoint[0]  # suppression brakes harder against the kick
    # a jump just below Th does not fire
    c3 = MpcPidController(params)
    c3.set_input_delay(0.0)
    c3.update(0.0, _meas(0.0), ref)
    c3.update(dt, _meas(dt, p=0.9 * th * dt), ref)
    assert c3.detector.fire_count == 0


def _exact_step(params, x, tau_nm, dt):
    """The reduced model's hover linearisation, one exact step by scipy's expm (independent of the controller's
    propagators): thrust m g, body torques ``tau_nm``."""
    from scipy.linalg import expm

    from sphere_mpc.model.linear import jacobians

    x_h, u_h = hover_point(params, z_m=1.0)
    a_c, b_c = jacobians(params, x_h, u_h)
    n, m = b_c.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = a_c, b_c
    e = expm(big * dt)
    du = np.array([0.0, *tau_nm])
    return x_h + e[:n, :n] @ (x - x_h) + e[:n, n:] @ du


@pytest.mark.parametrize("fused", [True, False])
def test_residual_with_applied_torques(fused):
    """On the model's own plant the residual against the applied torques is zero to rounding, although the
    rate loop's torques are not the MPC's plan; an extra constant torque is estimated as tau / J in rad/s^2."""
    params = Params()
    jx = params.vehicle.inertia_kg_m2[0]
    ref = np.array([1.0, 0.0, 0.0, 0.0])
    dt = 0.01
    for tau_dist, expect_fire in ((0.0, False), (0.6, True)):
        c = MpcPidController(params, fused=fused)
        c.set_input_delay(0.0)
        x, _ = hover_point(params, z_m=1.0)
        tau_applied = np.array([0.05, -0.02, 0.01])  # what "the rate loop" applies: not the MPC's plan
        res = []
        for i in range(6):
            m = Measurement(i * dt, x[1:4].copy(), x[5:8].copy(), float(x[0]), float(x[4]), 11.5,
                            tau_applied.copy())
            c.update(i * dt, m, ref)
            if i:
                res.append(c.last_residual.copy())
            x = _exact_step(params, x, tau_applied + np.array([tau_dist, 0.0, 0.0]), dt)
        res = np.array(res)
        np.testing.assert_allclose(res[:, 0], 0.0, atol=1e-9)  # thrust m g: the command's thrust holds z
        np.testing.assert_allclose(res[:, 1], tau_dist / jx, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(res[:, 2:], 0.0, atol=1e-9)
        assert (c.detector.fire_count > 0) == expect_fire
        if expect_fire:
            assert c.detector.estimate[1] == pytest.approx(tau_dist / jx, rel=1e-6)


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


@pytest.mark.parametrize("field", ["disturbance_threshold_rad_s2", "disturbance_threshold_z_m_s2"])
@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf")])
def test_thresholds_are_validated_in_params(field, bad):
    from sphere_mpc.params import MpcParams

    with pytest.raises(ConfigError, match=field):
        MpcParams(**{field: bad})
