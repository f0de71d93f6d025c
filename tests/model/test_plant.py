"""The truth model against independent oracles: conservation laws, solve_ivp, analytic exponentials."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sphere_mpc.model import plant as pm
from sphere_mpc.model.plant import Plant, euler_from_state, quat_from_euler, rotation_matrix
from sphere_mpc.params import Params

TABLE_I = (1065.1, 0.098375, -41.317)  # paper Table I, typed here independently of params.py


def ideal_params(**vehicle_changes):
    p = Params()
    return replace(p, battery=replace(p.battery, ideal=True),
                   vehicle=replace(p.vehicle, **vehicle_changes))


def no_drag(**extra):
    return ideal_params(drag_linear_n_s_m=0.0, drag_quadratic_n_s2_m2=0.0, rot_drag_linear_nm_s=0.0,
                        rot_drag_quadratic_nm_s2=0.0, **extra)


def test_hover_stays_put_for_10_s():
    p = ideal_params()
    plant = Plant(p)
    x0 = pm.initial_state(p, z_m=1.0)
    v = plant.terminal_voltage(x0)
    duty = plant.duty_for_rotor_speeds(x0[13:17], v)
    x = x0.copy()
    for _ in range(10_000):
        x = plant.step(x, duty, 1e-3)
    assert np.max(np.abs(x - x0)) < 1e-9


def _stopped_rotor_duty(plant):
    return np.zeros(4)  # eq. 12 at zero duty asks for a negative speed: the ESC holds the rotor stopped


def test_torque_free_tumbling_conserves_momentum_and_energy_and_matches_solve_ivp():
    p = no_drag()
    plant = Plant(p)
    J = np.diag(p.vehicle.inertia_kg_m2)
    x = pm.initial_state(p, z_m=0.0, hover=False)
    x[6:10] = quat_from_euler(0.3, -0.2, 0.5)
    x[10:13] = [2.0, -1.5, 3.0]
    duty = _stopped_rotor_duty(plant)

    def momentum(s):
        return rotation_matrix(s[6:10]) @ (J @ s[10:13])

    def energy(s):
        return 0.5 * s[10:13] @ J @ s[10:13]

    L0, E0 = momentum(x), energy(x)
    traj = [x.copy()]
    dt, n = 1e-3, 3000
    for _ in range(n):
        x = plant.step(x, duty, dt)
        traj.append(x.copy())
    assert np.all(x[13:17] == 0.0)
    assert np.linalg.norm(momentum(x) - L0) / np.linalg.norm(L0) < 1e-9
    assert abs(energy(x) - E0) / E0 < 1e-9

    # independent implementation: Euler's equations + quaternion kinematics, adaptive RK45 at tight tolerance
    jx, jy, jz = p.vehicle.inertia_kg_m2

    def f(t, s):
        q, w = s[:4], s[4:]
        wx, wy, wz = w
        dw = [(jy - jz) * wy * wz / jx, (jz - jx) * wz * wx / jy, (jx - jy) * wx * wy / jz]
        qw, qx, qy, qz = q
        dq = 0.5 * np.array([-qx * wx - qy * wy - qz * wz, qw * wx + qy * wz - qz * wy,
                             qw * wy - qx * wz + qz * wx, qw * wz + qx * wy - qy * wx])
        return np.concatenate([dq, dw])

    s0 = np.concatenate([traj[0][6:10], traj[0][10:13]])
    sol = solve_ivp(f, (0, n * dt), s0, rtol=1e-12, atol=1e-12, t_eval=[n * dt])
    q_ref = sol.y[:4, -1] / np.linalg.norm(sol.y[:4, -1])
    assert min(np.linalg.norm(q_ref - x[6:10]), np.linalg.norm(q_ref + x[6:10])) < 1e-8
    assert np.allclose(sol.y[4:, -1], x[10:13], atol=1e-8)


def test_gyroscopic_term_conserves_total_angular_momentum():
    """Spinning rotors (1, 3 at one speed, 2, 4 at another; no drag torque) on a rotating body: the body's
    plus the rotors' angular momentum, R (J w + h e_z), is conserved only with eq. 5's physically correct sign."""
    p = no_drag(drag_torque_coeff_nm_s2=1e-30)
    plant = Plant(p)
    J = np.diag(p.vehicle.inertia_kg_m2)
    jr = p.vehicle.rotor_inertia_kg_m2
    x = pm.initial_state(p, z_m=0.0, hover=False)
    x[13:17] = [1500.0, 1000.0, 1500.0, 1000.0]
    x[10:13] = [1.0, -0.7, 0.4]
    v = plant.terminal_voltage(x)
    duty = plant.duty_for_rotor_speeds(x[13:17], v)
    spin = np.array([-1.0, 1.0, -1.0, 1.0])  # rotors 1, 3 clockwise from above (yaw torque +C_M w^2)

    def total(s):
        h = jr * np.dot(spin, s[13:17])
        return rotation_matrix(s[6:10]) @ (J @ s[10:13] + np.array([0, 0, h]))

    L0 = total(x)
    for _ in range(2000):
        x = plant.step(x, duty, 1e-3)
    assert np.linalg.norm(total(x) - L0) / np.linalg.norm(L0) < 1e-8
    # and the effect is not negligible: without the rotors' momentum the body's own momentum changes
    body = rotation_matrix(x[6:10]) @ (J @ x[10:13])
    assert np.linalg.norm(body - L0) > 1e-4


def test_motor_lag_step_matches_exponential():
    p = ideal_params()
    plant = Plant(p)
    x = pm.initial_state(p, z_m=0.0)
    w0 = x[13]
    v = plant.terminal_voltage(x)
    w_target = np.array([1800.0, w0, w0, w0])
    duty = plant.duty_for_rotor_speeds(w_target, v)
    tau = p.vehicle.motor_time_constant_s
    for k in range(1, 101):
        x = plant.step(x, duty, 1e-3)
        expected = 1800.0 + (w0 - 1800.0) * math.exp(-k * 1e-3 / tau)
        assert x[13] == pytest.approx(expected, rel=1e-8)


def test_eq12_reproduced_at_table_i_coefficients():
    plant = Plant(Params())
    a0, aw, av = TABLE_I
    for w, volt in [(1000.0, 12.0), (1409.0, 11.7), (2400.0, 10.5)]:
        expected = a0 + aw * w + av * volt
        assert pm.duty_from_rotor_speed(plant.P, w, volt) == pytest.approx(expected, rel=1e-12)
        assert pm.rotor_speed_from_duty(plant.P, expected, volt) == pytest.approx(w, rel=1e-12)


@pytest.mark.parametrize("ideal", [True, False])
def test_rotor_limits_respected(ideal):
    p = ideal_params() if ideal else Params()
    plant = Plant(p)
    x = pm.initial_state(p)
    for _ in range(500):
        x = plant.step(x, np.full(4, 1000.0), 1e-3)  # full duty
    w_max = p.vehicle.rotor_speed_max_rad_s
    assert np.all(x[13:17] <= w_max + 1e-9)
    if ideal:  # a real pack sags at full power; an ideal one reaches the 9.5 N limit exactly
        assert p.vehicle.thrust_coeff_n_s2 * x[13] ** 2 == pytest.approx(9.5, rel=1e-6)
    for _ in range(500):
        x = plant.step(x, np.zeros(4), 1e-3)
    assert np.all(x[13:17] >= 0.0)


def test_battery_sags_with_current_and_drains():
    p = Params()
    plant = Plant(p)
    x = pm.initial_state(p)
    ocv = p.battery.open_circuit_v(p.battery.soc_initial)
    v = plant.terminal_voltage(x)
    # hover shaft power sum C_M w^3, electrical = / efficiency; V = OCV - R0 I (RC pair at rest)
    w = x[13]
    p_el = 4 * p.vehicle.drag_torque_coeff_nm_s2 * w ** 3 / p.battery.efficiency
    i = p_el / v
    assert v == pytest.approx(ocv - p.battery.r0_ohm * i, rel=1e-9)
    duty = plant.duty_for_rotor_speeds(x[13:17], v)
    for _ in range(1000):
        x = plant.step(x, duty, 1e-3)
    dsoc = p.battery.soc_initial - x[17]
    assert dsoc == pytest.approx(i * 1.0 / (3600 * p.battery.capacity_ah), rel=0.05)


def test_euler_conversion_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(50):
        e = rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        s = np.zeros(19)
        s[6:10] = quat_from_euler(*e)
        assert np.allclose(euler_from_state(s), e, atol=1e-9)


def test_tilted_thrust_and_drag_forces_against_newton():
    """Eq. 2 and the drag model: the linear acceleration of a tilted, moving vehicle equals
    (R e_z sum F + F_drag) / m - g e_z, computed here from the rotation matrix and the drag law."""
    p = ideal_params()
    plant = Plant(p)
    v = p.vehicle
    x = pm.initial_state(p, z_m=5.0)
    x[6:10] = quat_from_euler(0.4, -0.25, 1.0)
    x[3:6] = [3.0, -2.0, 1.0]
    wind = np.array([1.0, 0.5, 0.0])
    volt = plant.terminal_voltage(x)
    dx = plant.derivative(x, plant.duty_for_rotor_speeds(x[13:17], volt), wind=wind)
    thrust = v.thrust_coeff_n_s2 * np.sum(x[13:17] ** 2)
    va = x[3:6] - wind
    drag = -(v.drag_linear_n_s_m + v.drag_quadratic_n_s2_m2 * np.linalg.norm(va)) * va
    expected = (rotation_matrix(x[6:10])[:, 2] * thrust + drag) / v.mass_kg - np.array([0, 0, v.gravity_m_s2])
    assert np.allclose(dx[3:6], expected, rtol=1e-12, atol=1e-12)
    # the drag acts at the centre of pressure above the centre of mass: torque = r x F (body frame), no
    # other torque here (equal rotors, no body rate)
    fb = rotation_matrix(x[6:10]).T @ drag
    tau = np.cross([0.0, 0.0, v.drag_center_offset_m], fb)
    J = np.array(v.inertia_kg_m2)
    assert np.allclose(dx[10:13], tau / J, rtol=1e-10, atol=1e-12)


def test_rotor_speed_command_follows_the_motor_lag_exponential():
    """Commanded speeds bypass the ESC: w(t) = w_c + (w0 - w_c) exp(-t / tau_m). RK4's per-step factor differs
    from exp(-h / tau) by at most (h / tau)^5 / 120: the bound after n steps is n times that."""
    p = ideal_params()
    plant = Plant(p)
    x = pm.initial_state(p, z_m=5.0)
    w0 = x[13:17].copy()
    w_c = w0 * np.array([1.1, 0.9, 1.05, 0.95])
    tau = p.vehicle.motor_time_constant_s
    per_step = (1e-3 / tau) ** 5 / 120
    for n in range(1, 31):
        x = plant.step_rotor_speeds(x, w_c, 1e-3)
        exact = w_c + (w0 - w_c) * math.exp(-n * 1e-3 / tau)
        assert np.all(np.abs(x[13:17] - exact) <= 1.01 * n * per_step * np.abs(w0 - w_c) + 1e-9)


def test_rotor_thrust_command_of_a_quarter_weight_each_hovers():
    p = ideal_params()
    plant = Plant(p)
    x0 = pm.initial_state(p, z_m=1.0)
    per_rotor = p.vehicle.mass_kg * p.vehicle.gravity_m_s2 / 4
    x = x0.copy()
    for _ in range(2000):
        x = plant.step_rotor_thrusts(x, [per_rotor] * 4, 1e-3)
    assert np.max(np.abs(x[:13] - x0[:13])) < 1e-9
    with pytest.raises(ValueError, match="rotor thrusts"):
        plant.step_rotor_thrusts(x, [1.0, -1.0, 1.0, 1.0], 1e-3)
    with pytest.raises(ValueError, match="rotor speeds"):
        plant.step_rotor_speeds(x, [1.0, math.nan, 1.0, 1.0], 1e-3)


def test_shared_wrench_moments_equal_the_mixer_rows():
    """The rotor positions' moments r_i x F_i e_z (rigid body) reproduce the mixer's roll and pitch rows, and the
    wrench's yaw torque at rest is the mixer's drag reaction row (independent: model.mixer)."""
    from sphere_mpc.model.mixer import mixer_matrix

    p = no_drag()
    plant = Plant(p)
    M = mixer_matrix(p.vehicle)
    r = pm.rotor_positions_m(p.vehicle.arm_length_m)
    moments = np.cross(r, np.array([0.0, 0.0, 1.0]))  # moment per newton of each rotor's thrust
    assert np.allclose(moments[:, 0], M[1]) and np.allclose(moments[:, 1], M[2])
    x = pm.initial_state(p, z_m=1.0)
    x[13:17] = [900.0, 1000.0, 1100.0, 1050.0]
    v = plant.terminal_voltage(x)
    w = plant.wrench(x, plant.duty_for_rotor_speeds(x[13:17], v))
    thrusts = w[pm.W_THRUST:pm.W_THRUST + 4]
    assert np.allclose(thrusts, p.vehicle.thrust_coeff_n_s2 * x[13:17] ** 2, rtol=1e-12)
    # at rest, level, steady rotors: the only body torque besides the thrusts' moments is the drag reaction
    assert np.allclose(w[pm.W_TORQUE:pm.W_TORQUE + 2], 0.0, atol=1e-12)
    assert w[pm.W_TORQUE + 2] == pytest.approx(M[3] @ thrusts, rel=1e-9)
