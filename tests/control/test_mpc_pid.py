"""MPC-PID cascade: the Controller contract, Tm (eq. 13), never-unsafe fallbacks, closed loop on the plant."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sphere_mpc import sim
from sphere_mpc.control.base import CommandMode, Controller, Measurement
from sphere_mpc.control.mpc import LinearMPC, MpcResult
from sphere_mpc.control.mpc_pid import MpcPidController
from sphere_mpc.errors import ConfigError
from sphere_mpc.params import Params


def meas(t, roll=0.0, pitch=0.0, yaw=0.0, p=0.0, q=0.0, r=0.0, z=1.0, vz=0.0, v=11.5):
    return Measurement(t_s=t, euler_rad=np.array([roll, pitch, yaw]), rates_rad_s=np.array([p, q, r]),
                       z_m=z, vz_m_s=vz, voltage_v=v)


REF = np.array([1.0, math.radians(30), 0.0, 0.0])


def _in_limits(params, cmd):
    v = params.vehicle
    ok = np.all(np.isfinite(cmd.setpoint)) and math.isfinite(cmd.thrust_n)
    ok &= 4 * v.rotor_thrust_min_n <= cmd.thrust_n <= 4 * v.rotor_thrust_max_n
    if cmd.mode == CommandMode.RATES:
        ok &= bool(np.all(np.abs(cmd.setpoint) <= params.pid.rate_limit_rad_s + 1e-12))
    else:
        ok &= bool(np.all(np.abs(cmd.setpoint[:2]) <= v.arm_length_m * v.rotor_thrust_max_n + 1e-12))
    return bool(ok)


def test_contract_and_variants():
    params = Params()
    c = MpcPidController(params)
    assert isinstance(c, Controller)
    assert c.name == "mpc-pid" and c.inner_rate_gains == params.pid.mpc_rate_gains
    assert c.voltage_compensation is params.mpc.voltage_compensation
    m = MpcPidController(params, variant="mpc", voltage_compensation=False)
    assert m.inner_rate_gains is None and m.voltage_compensation is False
    cmd = m.update(0.0, meas(0.0), REF)
    assert cmd.mode == CommandMode.TORQUES
    assert c.update(0.0, meas(0.0), REF).mode == CommandMode.RATES
    with pytest.raises(ConfigError):
        MpcPidController(params, variant="lqr")
    with pytest.raises(ConfigError):
        c.set_input_delay(-1.0)


def test_tm_rates_are_the_plans_rates_lookahead_steps_ahead():
    for la in (1, 2, 3):
        params = replace(Params(), mpc=replace(Params().mpc, lookahead_steps=la))
        c = MpcPidController(params, suppression=False)
        c.set_input_delay(0.0)
        cmd = c.update(0.0, meas(0.0, roll=0.1, p=0.2), REF)
        x = np.array([1.0, 0.1, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0])
        res = LinearMPC(params).solve(x, REF)
        np.testing.assert_allclose(cmd.setpoint, res.states[la - 1, 5:8], atol=1e-9)
        # thrust passes through, tilt-compensated (level model)
        assert cmd.thrust_n == pytest.approx(res.plan[0, 0] / math.cos(0.1), rel=1e-9)
        # the mpc variant sends the first torque move itself
        m = MpcPidController(params, variant="mpc", suppression=False)
        m.set_input_delay(0.0)
        np.testing.assert_allclose(m.update(0.0, meas(0.0, roll=0.1, p=0.2), REF).setpoint, res.plan[0, 1:],
                                   atol=1e-9)


def test_bad_measurement_rejected_and_previous_command_held():
    params = Params()
    c = MpcPidController(params)
    c.set_input_delay(0.02)
    good = c.update(0.0, meas(0.0), REF)
    for bad in (meas(0.01, roll=float("nan")), meas(0.01, p=1e3), meas(0.01, v=-1.0), meas(0.01, z=float("inf"))):
        held = c.update(0.01, bad, REF)
        assert held is good
    assert c.stats.rejected_measurements == 4
    assert len(c.stats.events) == 4 and all("rejected" in e for e in c.stats.events)
    assert c.stats.fallbacks == 0
    held = c.update(0.02, meas(0.02), np.array([1.0, float("nan"), 0.0, 0.0]))  # a bad reference too
    assert held is good and c.stats.rejected_measurements == 5


def _failing(monkeypatch, c, fail_after):
    real = c.mpc.solve
    calls = {"n": 0}

    def solve(*a, **k):
        calls["n"] += 1
        if calls["n"] > fail_after:
            nan = np.full((c.mpc.horizon, 4), np.nan)
            return MpcResult(nan, np.full((c.mpc.horizon, 8), np.nan), "forced failure", False, 0.0, None)
        return real(*a, **k)

    monkeypatch.setattr(c.mpc, "solve", solve)
    c.fused = False  # the fused fast path would not call the replaced solve


@pytest.mark.parametrize("variant", ["mpc-pid", "mpc"])
def test_solver_failure_falls_back_to_shifted_plan_then_hover(monkeypatch, variant):
    params = Params()
    c = MpcPidController(params, variant=variant)
    c.set_input_delay(0.0)
    first = c.update(0.0, meas(0.0), REF)
    plan = c._plan
    _failing(monkeypatch, c, fail_after=0)
    cmds = [c.update(0.01 * k, meas(0.01 * k), REF) for k in range(1, 60)]
    assert all(_in_limits(params, cmd) for cmd in [first, *cmds])
    assert c.stats.fallbacks == 59
    # within the horizon: the shifted previous plan (step k of the plan at t = k * 20 ms)
    k_step = 2  # t = 0.04 s -> plan step 2
    cmd = cmds[3]
    if variant == "mpc":
        np.testing.assert_allclose(cmd.setpoint, plan.plan[k_step, 1:], atol=1e-9)
    else:
        k_rate = k_step + params.mpc.lookahead_steps - 1  # eq. 13: the rate `lookahead_steps` steps ahead
        np.testing.assert_allclose(cmd.setpoint, plan.rates_at(k_rate, include_disturbance=False), atol=1e-9)
    # beyond the horizon (N * 20 ms = 0.4 s): safe hover
    assert np.all(cmds[-1].setpoint == 0.0)
    assert cmds[-1].thrust_n == pytest.approx(params.vehicle.hover_thrust_n, rel=0.2)
    assert any("safe hover" in e for e in c.stats.events) and any("shifted" in e for e in c.stats.events)


def test_non_finite_predicted_state_falls_back(monkeypatch):
    params = Params()
    c = MpcPidController(params, input_delay_s=0.03)
    assert c.predictor.delay_s == pytest.approx(0.03)
    good = c.update(0.0, meas(0.0), REF)
    monkeypatch.setattr(c.predictor, "predict", lambda *a, **k: np.full(8, np.nan))
    c.fused = False  # the fused fast path would not call the replaced predict
    cmds = [c.update(0.01 * k, meas(0.01 * k), REF) for k in range(1, 5)]
    assert c.stats.fallbacks == 4
    assert all(_in_limits(params, cmd) for cmd in [good, *cmds])
    assert all("non-finite" in e for e in c.stats.events)


def test_time_out_counts_as_fallback_and_stays_safe():
    params = replace(Params(), mpc=replace(Params().mpc, max_solve_time_s=1e-9))
    c = MpcPidController(params)
    c.set_input_delay(0.04)
    cmds = [c.update(0.01 * k, meas(0.01 * k, roll=0.01 * k), REF) for k in range(10)]
    assert c.stats.fallbacks == 10
    assert all(_in_limits(params, cmd) for cmd in cmds)
    assert any("time-out" in e for e in c.stats.events)


def test_solver_exception_never_reaches_the_motors(monkeypatch):
    params = Params()
    c = MpcPidController(params, variant="mpc")
    c.set_input_delay(0.0)

    def boom(*a, **k):
        raise RuntimeError("solver crashed")

    import daqp

    monkeypatch.setattr(daqp, "Model", boom)
    c.mpc.unconstrained_shortcut = False
    cmds = [c.update(0.01 * k, meas(0.01 * k), REF) for k in range(5)]
    assert c.stats.fallbacks == 5 and all(_in_limits(params, cmd) for cmd in cmds)
    assert all("solver exception" in e for e in c.stats.events)


def test_delay_compensation_switch_changes_the_start_state():
    params = Params()
    on = MpcPidController(params, delay_compensation=True)
    off = MpcPidController(params, delay_compensation=False)
    for c in (on, off):
        c.set_input_delay(0.04)
    a = [on.update(0.01 * k, meas(0.01 * k, roll=0.02 * k, p=2.0), REF) for k in range(4)]
    b = [off.update(0.01 * k, meas(0.01 * k, roll=0.02 * k, p=2.0), REF) for k in range(4)]
    assert not np.allclose(a[-1].setpoint, b[-1].setpoint)
    assert off.predictor.delay_s == 0.0 and on.predictor.delay_s == pytest.approx(0.04)


def test_relinearize_mode_runs_and_matches_its_own_qp():
    params = Params()
    c = MpcPidController(params, relinearize=True, suppression=False)
    c.set_input_delay(0.0)
    cmd = c.update(0.0, meas(0.0, roll=0.3, p=0.5), REF)
    assert _in_limits(params, cmd)
    assert c.switches()["relinearize"] is True
    # thrust is not tilt-compensated on top: the re-linearised model already contains cos(phi) cos(theta)
    assert cmd.thrust_n == pytest.approx(c._plan.plan[0, 0])


# ----- closed loop on the nonlinear plant (the simulator) ----------------------------------------------------
def _step(params, latency_s, **sw):
    c = MpcPidController(params, **sw)
    res = sim.simulate(params, c, sim.Scenario(kind="step", axis="roll", angle_deg=30.0, duration_s=5.0,
                                               latency_s=latency_s, seed=0))
    return res.metrics(), c


@pytest.mark.parametrize("latency_s", [0.0, 0.040])
def test_closed_loop_30deg_roll_step(latency_s):
    """Paper Fig. 9 claim: <= 1 deg overshoot, settles; with the Tm look-ahead of 2 steps (docs)."""
    params = replace(Params(), mpc=replace(Params().mpc, lookahead_steps=2))
    m, c = _step(params, latency_s)
    assert m["overshoot_deg"] <= 1.0
    assert abs(m["final_error_deg"]) <= 0.5
    assert m["fallbacks"] == 0 and m["unsafe_commands"] == 0
    assert m["solves"] == 500


def test_closed_loop_ablation_switches_change_results():
    params = Params()
    a, _ = _step(params, 0.04)
    b, _ = _step(params, 0.04, delay_compensation=False)
    # the compensation must help, not merely change things: 40 ms uncompensated makes the step overshoot
    assert a["overshoot_deg"] + 1.0 < b["overshoot_deg"]
    # with the reference held (no preview) it also lowers the RMSE; with the preview the compensated loop starts
    # moving before the step and its RMSE is not lower (docs/paper-notes.md, the preview row)
    a, _ = _step(params, 0.04, preview=False)
    b, _ = _step(params, 0.04, delay_compensation=False, preview=False)
    assert a["overshoot_deg"] + 1.0 < b["overshoot_deg"]
    assert a["rmse_deg"] < b["rmse_deg"]
    c = MpcPidController(params)
    d = MpcPidController(params, suppression=False)
    sc = sim.Scenario(kind="disturbance", axis="roll", duration_s=3.0, seed=0)
    mc = sim.simulate(params, c, sc).metrics()
    md = sim.simulate(params, d, sc).metrics()
    assert c.detector.fire_count > 0 and d.detector.fire_count == 0
    assert mc["max_error_deg"] != md["max_error_deg"]
    # whether the term helps is measured, not assumed: the suppression study (reproduce) reports it per case


@pytest.mark.parametrize("variant", ["mpc-pid", "mpc"])
@pytest.mark.parametrize("with_tau", [False, True])
def test_fused_fixed_step_equals_predict_solve_and_tm(variant, with_tau):
    """The fixed model's one-call fast path (delay prediction + unconstrained shortcut + Tm) gives the commands
    of the separate steps (predictor.predict, LinearMPC.solve, input_and_rates), DAQP cycles and detector
    firings included; with and without reported applied torques (Algorithm 2's residual)."""
    params = Params()
    rng = np.random.default_rng(4)
    fused, plain = MpcPidController(params, variant), MpcPidController(params, variant, fused=False)
    separate_solves = []
    real_solve = fused.mpc.solve
    fused.mpc.solve = lambda *a, **k: separate_solves.append(1) or real_solve(*a, **k)
    for c in (fused, plain):
        c.set_input_delay(0.03)
    ref = np.array([0.0, np.radians(30), 0.0, 0.0])
    for j in range(120):
        t = 0.01 * j
        e = np.radians([30.0 * min(1.0, j / 40), 0.0, 0.0]) + rng.normal(0, 0.05, 3)
        w = rng.normal(0, 0.3, 3) + (rng.normal(0, 2.0, 3) if j % 17 == 5 else 0.0)
        m = Measurement(t_s=t, euler_rad=e, rates_rad_s=w, z_m=0.02 * rng.normal(), vz_m_s=0.1 * rng.normal(),
                        voltage_v=12.0, applied_torque_nm=rng.normal(0, 0.2, 3) if with_tau else None)
        a, b = fused.update(t, m, ref), plain.update(t, m, ref)
        np.testing.assert_allclose(a.setpoint, b.setpoint, rtol=1e-9, atol=1e-11)
        assert a.thrust_n == pytest.approx(b.thrust_n, rel=1e-12)
    assert fused.mpc.counts["shortcut"] > 0 and fused.mpc.counts["daqp"] > 0
    assert fused.mpc.counts == plain.mpc.counts
    assert fused.detector.fire_count == plain.detector.fire_count > 0
    assert not separate_solves  # fused=True: the one compiled call, never LinearMPC.solve


# ----- re-linearised mode (Algorithm 2 line 5): the lift-vs-attitude coupling ----------------------------------
def test_relinearised_lift_coupling_makes_the_attitude_an_altitude_actuator():
    """The mechanism behind the literal re-linearised model's bad closed loop (docs/paper-notes.md).

    At roll 0.05 rad with a 10 deg reference the roll dynamics of the re-linearised and the hover model are the
    same; the first roll torque differs only through dz''/dphi = -(T/m) sin(phi) cos(theta): with it, the torque
    depends on the altitude bookkeeping (thrust reference above / at the linearisation thrust: 2x / 0.7x the
    fixed model's), i.e. the MPC rolls to regulate altitude (Table III: z weight 8100, angle 4, thrust 25).
    Without it (frozen tilt, the default) the roll torque is the fixed model's.
    """
    from sphere_mpc.model.linear import compose, linearize

    params = Params()
    mpc = LinearMPC(params, rotor_constraints=False)
    x = np.array([1.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    ref = np.array([1.0, math.radians(10.0), 0.0, 0.0])
    mg = mpc.u_ref[0]
    u_lin = np.array([mg / math.cos(x[1]), 0.0, 0.0, 0.0])
    u_hi = np.array([mg / math.cos(ref[1]), 0.0, 0.0, 0.0])  # the controller's input reference
    tau_fixed = mpc.solve(x, ref).first_input()[1]
    coupled = compose(linearize(params, x, u_lin, 0.01), 2)
    frozen = compose(linearize(params, x, u_lin, 0.01, lift_coupling=False), 2)
    assert coupled.A_c[4, 1] == pytest.approx(-u_lin[0] / params.vehicle.mass_kg * math.sin(x[1]))
    assert frozen.A_c[4, 1] == 0.0 and frozen.A_c[4, 2] == 0.0
    mask = np.ones_like(coupled.A_c, dtype=bool)
    mask[4, 1:3] = False
    np.testing.assert_array_equal(frozen.A_c[mask], coupled.A_c[mask])
    np.testing.assert_array_equal(frozen.f_lin, coupled.f_lin)
    tau_c_hi = mpc.solve(x, ref, mode="relinearised", model=coupled, u_ref=u_hi).first_input()[1]
    tau_c_lin = mpc.solve(x, ref, mode="relinearised", model=coupled, u_ref=u_lin).first_input()[1]
    assert tau_c_hi > 1.8 * tau_fixed  # the plan climbs; rolling further sheds lift
    assert tau_c_lin < 0.8 * tau_fixed  # rolling sheds lift the thrust reference does not give back
    for u_r in (u_lin, u_hi):
        tau_f = mpc.solve(x, ref, mode="relinearised", model=frozen, u_ref=u_r).first_input()[1]
        assert tau_f == pytest.approx(tau_fixed, rel=1e-6)


def _ideal_loop(params, controller, angle_deg, duration_s=2.0):
    """Closed loop on the ideal eq. 14 plant: torques and thrust applied exactly (RK4, 1 ms), 10 ms re-solve,
    no delay. Returns (peak roll deg, final roll deg, max |z - z_ref| m)."""
    from sphere_mpc.model.linear import dynamics

    controller.set_input_delay(0.0)
    x = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    ref = np.array([1.0, math.radians(angle_deg), 0.0, 0.0])
    h, peak, dz = 0.001, -np.inf, 0.0
    for k in range(int(round(duration_s / 0.01))):
        t = 0.01 * k
        cmd = controller.update(t, Measurement(t_s=t, euler_rad=x[1:4].copy(), rates_rad_s=x[5:8].copy(), z_m=x[0],
                                               vz_m_s=x[4], voltage_v=11.5), ref)
        u = np.r_[cmd.thrust_n, cmd.setpoint]
        for _ in range(10):
            k1 = dynamics(params, x, u)
            k2 = dynamics(params, x + h / 2 * k1, u)
            k3 = dynamics(params, x + h / 2 * k2, u)
            k4 = dynamics(params, x + h * k3, u)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        peak, dz = max(peak, math.degrees(x[1])), max(dz, abs(x[0] - 1.0))
    assert controller.stats.fallbacks == 0
    return peak, math.degrees(x[1]), dz


@pytest.mark.parametrize("angle_deg", [10.0, 30.0])
def test_relinearised_closed_loop_on_ideal_plant_agrees_with_fixed(angle_deg):
    """MPC torques on the ideal eq. 14 plant: the re-linearised MPC (frozen tilt) follows the fixed model's step
    (the attitude dynamics are the same to first order); the literal Jacobian overshoots (13.2 deg on 10 deg,
    48.5 deg on 30 deg before the change)."""
    params = Params()
    fixed = _ideal_loop(params, MpcPidController(params, "mpc", suppression=False), angle_deg)
    relin = _ideal_loop(params, MpcPidController(params, "mpc", suppression=False, relinearize=True), angle_deg)
    assert relin[0] == pytest.approx(fixed[0], abs=0.05)
    assert relin[1] == pytest.approx(fixed[1], abs=0.05)
    assert relin[2] < 0.03
    literal = _ideal_loop(params, MpcPidController(params, "mpc", suppression=False, relinearize=True,
                                                   relin_lift_coupling=True), angle_deg)
    assert literal[0] > angle_deg * 1.25  # the mechanism: the attitude regulates altitude


@pytest.mark.parametrize("angle_deg", [10.0, 30.0])
def test_relinearised_mpc_pid_settles_step_on_nonlinear_plant(angle_deg):
    """``--relinearize`` on the simulated vehicle (before: 18.1 / 26.1 deg overshoot, final error 5.6 / 27.4 deg, a
    +-25 deg limit cycle): small overshoot, settled like the fixed model."""
    params = Params()
    c = MpcPidController(params, relinearize=True)
    m = sim.simulate(params, c, sim.Scenario(kind="step", axis="roll", angle_deg=angle_deg, duration_s=5.0,
                                             seed=0)).metrics()
    assert m["overshoot_deg"] <= 1.0
    assert abs(m["final_error_deg"]) <= 0.5
    assert m["altitude_rmse_m"] < 0.02
    assert m["fallbacks"] == 0 and m["unsafe_commands"] == 0


def test_command_kernel_tilt_compensates_and_clamps():
    """``_nb_command``: thrust / max(cos phi cos theta, 0.5) clamped to the rotors' total; NaN attitude skips
    the compensation; setpoints (rates or torques) clamped per axis."""
    from sphere_mpc.control.mpc_pid import _nb_command

    out = np.empty(4)
    lim = [1.0, 2.0, 0.5]

    def terms(tilt, hi):
        return np.array([float(tilt), 0.0, hi, *lim])

    u0 = np.array([10.0, 3.0, -3.0, 0.2])
    x = np.zeros(8)
    x[1], x[2] = 0.3, -0.2
    _nb_command(u0, np.array([5.0, -0.5, -9.0]), x, terms(True, 38.0), True, out)
    assert out[0] == pytest.approx(10.0 / (np.cos(0.3) * np.cos(-0.2)), rel=1e-15)
    np.testing.assert_array_equal(out[1:], [1.0, -0.5, -0.5])
    x[1] = 1.4  # cos phi cos theta < 0.5: the compensation saturates at 2x
    _nb_command(u0, np.zeros(3), x, terms(True, 38.0), False, out)
    assert out[0] == 20.0
    np.testing.assert_array_equal(out[1:], [1.0, -2.0, 0.2])  # torques, clamped
    x[1] = np.nan
    _nb_command(u0, np.zeros(3), x, terms(True, 38.0), True, out)
    assert out[0] == 10.0  # non-finite attitude: no compensation
    _nb_command(np.array([50.0, 0, 0, 0]), np.zeros(3), x, terms(False, 38.0), True, out)
    assert out[0] == 38.0
