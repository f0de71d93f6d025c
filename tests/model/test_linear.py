"""Reduced model (eq. 14), analytic Jacobians, ZOH discretisation and the fractional-delay split."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.signal import cont2discrete

from sphere_mpc.errors import ConfigError
from sphere_mpc.model.linear import (
    C_OUTPUT,
    compose,
    discretize_with_delay,
    dynamics,
    hover_model,
    hover_point,
    jacobians,
    linearize,
    zoh,
)
from sphere_mpc.params import Params, paper_table2


def random_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    x = np.array([rng.uniform(-2, 2), rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3),
                  rng.uniform(-2, 2), *rng.uniform(-3, 3, 3)])
    u = np.array([rng.uniform(5, 30), *rng.uniform(-0.5, 0.5, 3)])
    return x, u


@pytest.mark.parametrize("params", [Params(), paper_table2()], ids=["corrected", "table2"])
def test_jacobians_match_finite_differences(params):
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, u = random_state(rng)
        a, b = jacobians(params, x, u)
        h = 1e-6
        a_fd = np.column_stack([(dynamics(params, x + h * e, u) - dynamics(params, x - h * e, u)) / (2 * h)
                                for e in np.eye(8)])
        b_fd = np.column_stack([(dynamics(params, x, u + h * e) - dynamics(params, x, u - h * e)) / (2 * h)
                                for e in np.eye(4)])
        np.testing.assert_allclose(a, a_fd, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(b, b_fd, rtol=1e-6, atol=1e-8)


def _euler_from_rotation(r: np.ndarray) -> np.ndarray:
    """ZYX Euler angles [roll, pitch, yaw] of a body-to-world rotation matrix."""
    return np.array([np.arctan2(r[2, 1], r[2, 2]), -np.arcsin(r[2, 0]), np.arctan2(r[1, 0], r[0, 0])])


def _rotation(phi: float, th: float, psi: float) -> np.ndarray:
    cz, sz, cy, sy, cx, sx = np.cos(psi), np.sin(psi), np.cos(th), np.sin(th), np.cos(phi), np.sin(phi)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return rz @ ry @ rx


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def test_kinematics_and_euler_equations_against_independent_physics():
    """Rows 2-4 against R' = R [w]x; rows 6-8 against J w' = -w x (J w) + tau (the physical sign)."""
    params = Params()
    jx, jy, jz = params.vehicle.inertia_kg_m2
    jmat = np.diag([jx, jy, jz])
    rng = np.random.default_rng(2)
    for _ in range(10):
        x, u = random_state(rng)
        f = dynamics(params, x, u)
        w = x[5:8]
        r0 = _rotation(*x[1:4])
        h = 1e-6
        e_plus = _euler_from_rotation(r0 @ expm(_skew(w) * h))
        e_minus = _euler_from_rotation(r0 @ expm(-_skew(w) * h))
        np.testing.assert_allclose(f[1:4], (e_plus - e_minus) / (2 * h), rtol=1e-5, atol=1e-6)
        wdot = np.linalg.solve(jmat, -np.cross(w, jmat @ w) + u[1:4])
        np.testing.assert_allclose(f[5:8], wdot, rtol=1e-12, atol=1e-12)
        assert f[4] == pytest.approx(u[0] / params.vehicle.mass_kg * (r0 @ [0, 0, 1])[2]
                                     - params.vehicle.gravity_m_s2)


def test_gyroscopic_sign_differs_from_printed_eq14():
    """The printed eq. 14 row 6 would give the opposite coupling: make sure we do not use it."""
    params = paper_table2()  # unequal J_y, J_z so the coupling is visible
    jx, jy, jz = params.vehicle.inertia_kg_m2
    x = np.zeros(8)
    x[6], x[7] = 2.0, 3.0  # q, r
    f = dynamics(params, x, np.array([12.0, 0, 0, 0]))
    printed = -(jy - jz) * 2.0 * 3.0 / jx
    assert f[5] == pytest.approx(-printed)
    assert f[5] != pytest.approx(printed)


def test_zoh_matches_scipy_cont2discrete():
    params = Params()
    rng = np.random.default_rng(3)
    for dt in (0.005, 0.02, 0.1):
        x, u = random_state(rng)
        m = linearize(params, x, u, dt)
        # the affine term as an extra constant input column
        bc_aug = np.hstack([m.B_c, m.f_lin[:, None]])
        ad, bd, *_ = cont2discrete((m.A_c, bc_aug, np.eye(8), np.zeros((8, 5))), dt, method="zoh")
        np.testing.assert_allclose(m.A, ad, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(m.B, bd[:, :4], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(m.c, bd[:, 4], rtol=1e-10, atol=1e-12)
        assert m.C.shape == (4, 8) and np.array_equal(m.C, C_OUTPUT)


def test_hover_model_affine_term_zero_and_exact_at_hover():
    params = Params()
    m = hover_model(params, 0.02)
    np.testing.assert_array_equal(m.c, np.zeros(8))
    x0, u0 = hover_point(params, z_m=1.0)
    # small input around hover: linear prediction vs nonlinear integration (first order agreement)
    du = np.array([0.5, 0.01, -0.01, 0.002])
    sol = solve_ivp(lambda t, y: dynamics(params, y, u0 + du), (0, 0.02), x0, rtol=1e-11, atol=1e-13)
    lin = m.step(x0, u0 + du)
    np.testing.assert_allclose(lin, sol.y[:, -1], atol=1e-6)
    # at exact hover the state stays put
    np.testing.assert_allclose(m.step(x0, u0), x0, atol=1e-14)


def test_linearized_model_is_first_order_exact_at_general_point():
    """Deviation form with the affine term c = Gamma f(x_lin, u_lin): error is second order in dt."""
    params = Params()
    rng = np.random.default_rng(4)
    x, u = random_state(rng)
    x[1:3] *= 0.5
    errs = []
    for dt in (0.004, 0.002):
        m = linearize(params, x, u, dt)
        sol = solve_ivp(lambda t, y: dynamics(params, y, u), (0, dt), x, rtol=1e-12, atol=1e-14)
        errs.append(np.max(np.abs(m.step(x, u) - sol.y[:, -1])))
        # the absolute-form step equals the deviation form
        np.testing.assert_allclose(m.step(x, u), x + m.c, atol=1e-12)
    assert errs[1] < errs[0] / 5  # at least ~dt^2 behaviour (the linearisation error is O(dt^2 |f|))


def test_compose_equals_direct_discretisation():
    params = Params()
    rng = np.random.default_rng(6)
    x, u = random_state(rng)
    m10 = linearize(params, x, u, 0.01)
    m20 = linearize(params, x, u, 0.02)
    m2 = compose(m10, 2)
    for name in ("A", "B", "c"):
        np.testing.assert_allclose(getattr(m2, name), getattr(m20, name), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(m2.offset, m20.offset, rtol=1e-10, atol=1e-12)
    assert m2.dt_s == pytest.approx(0.02)
    with pytest.raises(ConfigError):
        compose(m10, 0)


def test_linearize_rejects_bad_input():
    params = Params()
    x, u = hover_point(params)
    with pytest.raises(ConfigError):
        linearize(params, np.full(8, np.nan), u, 0.02)
    with pytest.raises(ConfigError):
        linearize(params, x, u, 0.0)
    bad = x.copy()
    bad[2] = np.pi / 2
    with pytest.raises(ConfigError):
        linearize(params, bad, u, 0.02)


@pytest.mark.parametrize("delay", [0.0, 0.004, 0.01, 0.013, 0.02, 0.03])
def test_fractional_delay_discretisation_matches_exact_simulation(delay):
    params = Params()
    rng = np.random.default_rng(5)
    x_lin, u_lin = random_state(rng)
    x_lin[1:3] *= 0.3
    a_c, b_c = jacobians(params, x_lin, u_lin)
    h = 0.01
    phi, g0, g1, d = discretize_with_delay(a_c, b_c, h, delay)
    n_steps = 6
    u_seq = rng.normal(size=(n_steps + 5, 4)) * [1.0, 0.05, 0.05, 0.01]  # u[k] sent at k h

    def u_at(t):  # input in effect at time t: u[k] sent at k h arrives at k h + delay
        k = int(np.floor((t - delay) / h + 1e-12))
        return u_seq[k] if k >= 0 else np.zeros(4)

    x = rng.normal(size=8) * 0.1
    x_exact = x.copy()
    for k in range(n_steps):
        # exact: piecewise integration with breakpoints at the arrival times
        t0, t1 = k * h, (k + 1) * h
        cuts = sorted({t0, t1, *[j * h + delay for j in range(-2, n_steps + 2) if t0 < j * h + delay < t1]})
        for ta, tb in zip(cuts[:-1], cuts[1:], strict=True):
            uu = u_at(0.5 * (ta + tb))
            ad, bd, _ = zoh(a_c, b_c, tb - ta)
            x_exact = ad @ x_exact + bd @ uu
        u_now = u_seq[k - d + 1] if k - d + 1 >= 0 else np.zeros(4)
        u_old = u_seq[k - d] if k - d >= 0 else np.zeros(4)
        x = phi @ x + g0 @ u_now + g1 @ u_old
        np.testing.assert_allclose(x, x_exact, rtol=1e-9, atol=1e-12)


def test_fractional_delay_split_against_solve_ivp():
    params = Params()
    x_lin, u_lin = hover_point(params)
    a_c, b_c = jacobians(params, x_lin, u_lin)
    h, delay = 0.02, 0.03  # Table IV's 30 ms against the 20 ms step
    phi, g0, g1, d = discretize_with_delay(a_c, b_c, h, delay)
    assert d == 2
    u_prev, u_prev2 = np.array([1.0, 0.1, -0.05, 0.01]), np.array([-0.5, -0.1, 0.02, 0.0])
    x0 = np.array([0.0, 0.1, -0.1, 0.0, 0.2, 0.5, -0.3, 0.1])
    # with d = 2: x[1] = phi x[0] + g0 u[-1] + g1 u[-2]; u[-2] (sent at -40 ms) is in effect on [0, 10 ms),
    # u[-1] (sent at -20 ms) on [10 ms, 20 ms)
    sol = solve_ivp(lambda t, y: a_c @ y + b_c @ (u_prev2 if t < 0.01 else u_prev), (0, h), x0,
                    rtol=1e-12, atol=1e-14, max_step=1e-3)
    np.testing.assert_allclose(phi @ x0 + g0 @ u_prev + g1 @ u_prev2, sol.y[:, -1], rtol=1e-7, atol=1e-9)


def test_compiled_linearize_equals_jacobians_dynamics_and_scipy_zoh():
    """linearize()'s one compiled call gives what jacobians(), dynamics() and an scipy expm ZOH give."""
    params = Params()
    rng = np.random.default_rng(11)
    for _ in range(5):
        x = np.concatenate([rng.normal(0, 0.4, 4), rng.normal(0, 1.0, 4)])
        u = np.array([13.0, 0.0, 0.0, 0.0]) + rng.normal(0, 0.2, 4)
        m = linearize(params, x, u, 0.01)
        a_c, b_c = jacobians(params, x, u)
        f0 = dynamics(params, x, u)
        np.testing.assert_allclose(m.A_c, a_c, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(m.B_c, b_c, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(m.f_lin, f0, rtol=1e-14, atol=1e-14)
        aug = np.zeros((13, 13))
        aug[:8, :8], aug[:8, 8:12], aug[:8, 12] = a_c, b_c, f0
        e = expm(aug * 0.01)
        np.testing.assert_allclose(m.A, e[:8, :8], rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(m.B, e[:8, 8:12], rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(m.c, e[:8, 12], rtol=1e-13, atol=1e-14)
