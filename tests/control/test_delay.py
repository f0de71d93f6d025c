"""Input-delay compensation (eq. 8-11, Algorithm 1 lines 23-25)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sphere_mpc.control.delay import InputDelayPredictor, SegmentPropagator
from sphere_mpc.control.mpc import LinearMPC
from sphere_mpc.errors import ConfigError
from sphere_mpc.model.linear import hover_point, linearize
from sphere_mpc.params import Params


@pytest.mark.parametrize("k", [1, 2, 3])
def test_k_step_delay_compensated_loop_equals_undelayed_loop_shifted(k):
    params = Params()
    mpc = LinearMPC(params)
    m = mpc.model
    h = m.dt_s  # commands every prediction step here, so the delay is k whole steps
    prop = SegmentPropagator(m.A_c, m.B_c, m.continuous_offset())
    pred = InputDelayPredictor(k * h, mpc.u_ref)
    x0, _ = hover_point(params, z_m=1.0)
    ref = np.array([1.2, np.radians(30), np.radians(-10), 0.1])  # rotor limits active at the start
    n = 40
    # delayed plant with compensation
    x = x0.copy()
    sent: list[np.ndarray] = []
    xs_d, us_d = [x.copy()], []
    for j in range(n + k):
        t = j * h
        x_hat = pred.predict(prop, x, t, t + k * h)
        res = mpc.solve(x_hat, ref)
        assert res.ok
        pred.record(t, res.plan[0])
        sent.append(res.plan[0])
        us_d.append(res.plan[0])
        u_applied = sent[j - k] if j - k >= 0 else mpc.u_ref
        x = m.step(x, u_applied)
        xs_d.append(x.copy())
    # undelayed loop started where the delayed plant is when the first command arrives
    mpc2 = LinearMPC(params)
    x = xs_d[k].copy()
    xs_u, us_u = [x.copy()], []
    for _ in range(n):
        res = mpc2.solve(x, ref)
        us_u.append(res.plan[0])
        x = m.step(x, res.plan[0])
        xs_u.append(x.copy())
    np.testing.assert_allclose(np.array(xs_d[k:k + n + 1]), np.array(xs_u), atol=1e-8)
    np.testing.assert_allclose(np.array(us_d[:n]), np.array(us_u), atol=1e-7)
    # and without compensation the delayed loop is a different (worse-damped) loop
    assert not np.allclose(np.array(us_d[:n]), np.array([mpc.solve(xx, ref).plan[0] for xx in xs_d[:n]]))


def _exact_piecewise(a_c, b_c, w_c, x0, t0, t1, u_of_t, breaks):
    """solve_ivp over [t0, t1], restarted at every input switch."""
    cuts = sorted({t0, t1, *[b for b in breaks if t0 < b < t1]})
    x = x0.copy()
    for ta, tb in zip(cuts[:-1], cuts[1:], strict=True):
        u = u_of_t(0.5 * (ta + tb))
        sol = solve_ivp(lambda t, y, u=u: a_c @ y + b_c @ u + w_c, (ta, tb), x, rtol=1e-12, atol=1e-14)
        x = sol.y[:, -1]
    return x


@pytest.mark.parametrize("delay", [0.010, 0.025, 0.030, 0.047])
def test_fractional_delay_prediction_matches_exact_simulation(delay):
    """Commands every 10 ms, delays that are not whole 20 ms prediction steps (Table IV's 10 and 30 ms)."""
    params = Params()
    x_lin = np.array([1.0, 0.3, -0.2, 0.1, 0.2, 0.4, -0.3, 0.2])
    u_lin = np.array([13.5, 0.0, 0.0, 0.0])
    m = linearize(params, x_lin, u_lin, 0.02)  # non-hover point: the affine term matters
    w_c = m.continuous_offset()
    prop = SegmentPropagator(m.A_c, m.B_c, w_c)
    u_def = np.array([12.5, 0, 0, 0])
    pred = InputDelayPredictor(delay, u_def)
    rng = np.random.default_rng(1)
    t_sent = np.cumsum(rng.uniform(0.008, 0.012, 12))  # slightly irregular send times
    u_sent = rng.normal(size=(12, 4)) * [1.0, 0.05, 0.05, 0.01] + u_def
    for ts, u in zip(t_sent, u_sent, strict=True):
        pred.record(ts, u)

    def u_of_t(t):
        live = np.nonzero(t_sent + delay <= t)[0]
        return u_sent[live[-1]] if live.size else u_def

    t_meas = t_sent[-1] - 0.003  # a measurement slightly older than the send time
    t_eff = t_sent[-1] + delay
    x_meas = x_lin + rng.normal(size=8) * 0.05
    x_pred = pred.predict(prop, x_meas, t_meas, t_eff)
    x_true = _exact_piecewise(m.A_c, m.B_c, w_c, x_meas, t_meas, t_eff, u_of_t, t_sent + delay)
    np.testing.assert_allclose(x_pred, x_true, rtol=1e-8, atol=1e-10)
    # segments tile the interval and switch exactly at the arrival times
    segs = pred.segments(t_meas, t_eff)
    assert sum(h for h, _ in segs) == pytest.approx(t_eff - t_meas, abs=1e-12)
    assert len(segs) == 1 + int(np.sum((t_sent + delay > t_meas) & (t_sent + delay < t_eff - 1e-12)))


def test_zero_delay_prediction_is_identity_and_input_lookup():
    pred = InputDelayPredictor(0.0, np.array([12.5, 0, 0, 0]))
    pred.record(0.0, np.array([13.0, 0.1, 0, 0]))
    pred.record(0.01, np.array([14.0, 0.2, 0, 0]))
    assert pred.segments(0.02, 0.02) == []
    np.testing.assert_array_equal(pred.input_at(0.005), [13.0, 0.1, 0, 0])
    np.testing.assert_array_equal(pred.input_at(-0.1), [12.5, 0, 0, 0])
    pred.set_delay(0.02)
    np.testing.assert_array_equal(pred.input_at(0.025), [13.0, 0.1, 0, 0])
    np.testing.assert_array_equal(pred.input_at(0.031), [14.0, 0.2, 0, 0])


def test_bad_delay_and_out_of_order_commands_rejected():
    pred = InputDelayPredictor(0.0, np.zeros(4))
    for bad in (-0.01, float("nan"), 10.0):
        with pytest.raises(ConfigError):
            pred.set_delay(bad)
    pred.record(1.0, np.zeros(4))
    with pytest.raises(ConfigError):
        pred.record(0.5, np.zeros(4))


def test_prune_keeps_what_the_prediction_needs():
    pred = InputDelayPredictor(0.03, np.zeros(4))
    for j in range(300):
        pred.record(j * 0.01, np.full(4, float(j)))
        pred.prune(j * 0.01)
    t = 299 * 0.01
    # the command in effect at t was sent at t - 30 ms
    np.testing.assert_array_equal(pred.input_at(t), np.full(4, 296.0))


def test_predict_equals_piecewise_propagation_through_buffer_wrap_and_prune():
    """The one-product prediction over the command array equals stepping the pieces of ``segments``, also
    after the bounded buffer dropped entries, was pruned and compacted (irregular send times)."""
    params = Params()
    m = linearize(params, np.array([0.5, 0.2, -0.1, 0.3, 0.2, 0.4, -0.3, 0.1]),
                  np.array([13.0, 0.01, -0.02, 0.005]), 0.01)
    prop = SegmentPropagator(m.A_c, m.B_c, m.continuous_offset())
    rng = np.random.default_rng(5)
    pred = InputDelayPredictor(0.027, np.array([12.5, 0.0, 0.0, 0.0]), max_entries=5)
    t = 0.0
    for j in range(60):
        t += 0.01 + rng.uniform(-0.003, 0.003)
        pred.record(t, rng.normal(12.5, 1.0, 4))
        if j % 7 == 3:
            pred.prune(t, keep_s=0.03)
        x = rng.normal(0.0, 0.3, 8)
        t_from = t - rng.uniform(0.0, 0.04)
        t_to = t + rng.uniform(0.0, 0.05)
        ref = x.copy()
        for dur, u in pred.segments(t_from, t_to):
            ref = prop.step(ref, u, dur)
        np.testing.assert_allclose(pred.predict(prop, x, t_from, t_to), ref, rtol=1e-9, atol=1e-9)
