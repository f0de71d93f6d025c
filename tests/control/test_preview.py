"""Reference preview (Algorithm 2 line 14, rbar over the horizon): the MPC's closed loop on the linear model
equals a cycle-by-cycle CVXPY solve of the same QP with the same preview; the fused fixed-model path equals the
separate path with a preview; the PID's reference feedforward is the reference's analytic rate."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_mpc import cvxpy_reference

from sphere_mpc.control.base import Measurement
from sphere_mpc.control.mpc_pid import MpcPidController
from sphere_mpc.control.pid import PidController
from sphere_mpc.model.linear import hover_model
from sphere_mpc.params import Params
from sphere_mpc.sim.scenarios import Reference, Scenario, Segment


def _meas(t: float, x: np.ndarray) -> Measurement:
    return Measurement(t, x[1:4].copy(), x[5:8].copy(), float(x[0]), float(x[4]), 12.0)


def _sine_ramp() -> Scenario:
    ref = Reference(segments=(Segment("hold", 0.1, 0.0), Segment("ramp", 0.3, 25.0),
                              Segment("sine", 2.0, 10.0, amplitude_deg=25.0, frequency_hz=2.0)))
    return Scenario(kind="hover", axis="roll", duration_s=3.0, reference=ref)


def test_closed_loop_on_the_linear_model_equals_cvxpy_with_the_same_preview():
    """Plant: the 10 ms ZOH hover model (the MPC's own 20 ms model is the same dynamics); every cycle the MPC's
    first input (variant ``mpc``: torques and thrust as commanded, no tilt compensation) equals Clarabel's
    solution of the QP posed independently with rbar = the scenario's reference at t + offsets."""
    p = Params()
    params = replace(p, pid=replace(p.pid, tilt_compensation=False), mpc=replace(p.mpc, suppression=False))
    c = MpcPidController(params, "mpc")
    c.set_input_delay(0.0)
    sc = _sine_ramp()
    plant = hover_model(params, 1.0 / params.timing.outer_rate_hz)
    model20 = hover_model(params, params.mpc.step_s)
    np.testing.assert_allclose(c.preview_offsets_s, 0.02 * np.arange(1, 21))
    x = np.zeros(8)
    x[0] = 1.0
    worst = 0.0
    for i in range(60):
        t = i * 0.01
        rbar = sc.reference_at(t + c.preview_offsets_s)
        cmd = c.update(t, _meas(t, x), rbar)
        u = np.array([cmd.thrust_n, *cmd.setpoint])
        u_cvx, _ = cvxpy_reference(params, model20, x, rbar)
        worst = max(worst, float(np.max(np.abs(u - u_cvx[0]))))
        x = plant.A @ x + plant.B @ u + plant.offset
    assert worst < 2e-5
    assert c.mpc.counts["daqp"] > 0 and c.mpc.counts["shortcut"] > 0  # both the bound-active and free cycles
    assert np.degrees(np.max(np.abs(x[1]))) > 5  # it did track something


def test_preview_moves_the_plan_before_the_reference_does():
    """The same QP with a held reference does not anticipate a step 0.1 s ahead; with the preview it does."""
    c = MpcPidController(Params())
    held = MpcPidController(Params(), preview=False)
    assert held.preview_offsets_s.size == 0
    sc = Scenario(kind="step", axis="roll", angle_deg=20.0, step_time_s=0.1)
    x = np.zeros(8)
    x[0] = 1.0
    a = c.update(0.0, _meas(0.0, x), sc.reference_at(c.preview_offsets_s))
    b = held.update(0.0, _meas(0.0, x), sc.reference_at(0.0))
    assert a.setpoint[0] > 0.05 and abs(b.setpoint[0]) < 1e-9


@pytest.mark.parametrize("variant", ["mpc-pid", "mpc"])
def test_fused_path_equals_separate_path_with_a_preview(variant):
    """Fused compiled step (z carries r_1, the rest of rbar enters through -H^-1 Fr) against the separate steps
    (predictor, LinearMPC.solve with the (N, 4) reference posed in full, DAQP every cycle), with delay
    compensation and the disturbance detector on."""
    params = Params()
    rng = np.random.default_rng(7)
    fused, plain = MpcPidController(params, variant), MpcPidController(params, variant, fused=False)
    for c in (fused, plain):
        c.set_input_delay(0.03)
    np.testing.assert_allclose(fused.preview_offsets_s, 0.03 + 0.02 * np.arange(1, 21))
    sc = _sine_ramp()
    x = np.zeros(8)
    x[0] = 1.0
    for i in range(150):
        t = i * 0.01
        x = 0.9 * x + rng.normal(scale=[0.01, 0.05, 0.02, 0.02, 0.02, 0.5, 0.2, 0.2])  # jolts fire the detector
        x[0] += 0.1
        m = _meas(t, x)
        rbar = sc.reference_at(t + fused.preview_offsets_s)
        a, b = fused.update(t, m, rbar), plain.update(t, m, rbar)
        np.testing.assert_allclose(a.setpoint, b.setpoint, rtol=1e-7, atol=1e-8)
        assert a.thrust_n == pytest.approx(b.thrust_n, rel=1e-9, abs=1e-8)
    assert fused.mpc.counts["shortcut"] > 0 and fused.mpc.counts["daqp"] > 0
    assert fused.detector.fire_count == plain.detector.fire_count > 0


def test_pid_feedforward_is_the_advanced_setpoint_plus_the_analytic_reference_rate():
    """pid-ff asks for r(t + delay) and r(t + delay + period); on a ramp its command is the plain PID's for the
    advanced setpoint plus the ramp's slope (rad/s), until the rate limit."""
    params = Params()
    ff = PidController(params, feedforward=True)
    plain = PidController(params)
    ff.set_input_delay(0.05)
    np.testing.assert_allclose(ff.preview_offsets_s, [0.05, 0.06])
    slope_deg_s = 20.0
    sc = Scenario(kind="hover", reference=Reference(segments=(Segment("ramp", 2.0, 40.0),)))
    rng = np.random.default_rng(1)
    for i in range(50):
        t = i * 0.01
        m = Measurement(t, rng.normal(scale=0.02, size=3), rng.normal(scale=0.1, size=3), 1.0, 0.0, 12.0)
        a = ff.update(t, m, sc.reference_at(t + ff.preview_offsets_s))
        b = plain.update(t, m, sc.reference_at(t + 0.05))
        lim = params.pid.rate_limit_rad_s
        want = np.clip(b.setpoint + [np.radians(slope_deg_s), 0.0, 0.0], -lim, lim)
        np.testing.assert_allclose(a.setpoint, want, atol=1e-9)
        assert a.thrust_n == b.thrust_n
    # the plain PID has no preview and refuses one
    assert plain.preview_offsets_s.size == 0
    before = plain.stats.rejected_measurements
    plain.update(1.0, m, np.zeros((2, 4)))
    assert plain.stats.rejected_measurements == before + 1
