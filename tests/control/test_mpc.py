"""Condensed MPC (Algorithm 1): prediction matrices, QP optimality against CVXPY + Clarabel, LQR limit."""

from __future__ import annotations

import sys
from dataclasses import replace

import cvxpy as cp
import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from sphere_mpc.control.mpc import LinearMPC, disturbance_matrix, prediction_matrices
from sphere_mpc.model.linear import hover_model, hover_point, linearize
from sphere_mpc.model.mixer import wrench_constraint
from sphere_mpc.params import Params


def _params(**mpc) -> Params:
    p = Params()
    return replace(p, mpc=replace(p.mpc, **mpc))


def test_prediction_matrices_match_brute_force_rollout():
    rng = np.random.default_rng(0)
    for trial in range(3):
        if trial == 0:
            m = hover_model(Params(), 0.02)
            a, b, off = m.A, m.B, m.offset
        else:
            a = np.eye(8) + 0.1 * rng.normal(size=(8, 8))
            b = rng.normal(size=(8, 4))
            off = rng.normal(size=8)
        dd = rng.normal(size=(8, 4))
        n = 7
        pm = prediction_matrices(a, b, dd, off, n)
        x0, d = rng.normal(size=8), rng.normal(size=4)
        u = rng.normal(size=(n, 4))
        x, xs = x0.copy(), []
        for k in range(n):
            x = a @ x + b @ u[k] + dd @ d + off
            xs.append(x)
        pred = pm.Tbar @ x0 + pm.Sbar @ u.ravel() + pm.Sdbar @ d + pm.sbar
        np.testing.assert_allclose(pred, np.concatenate(xs), rtol=1e-10, atol=1e-10)
        # Sbar block structure: A^(i-j) B below the diagonal, zero above (Algorithm 1 lines 9-14)
        np.testing.assert_allclose(pm.Sbar[8 * 3:8 * 4, 4 * 1:4 * 2], np.linalg.matrix_power(a, 2) @ b)
        assert np.all(pm.Sbar[0:8, 4:] == 0.0)


def cvxpy_reference(params: Params, model, x0, ref, dist=None, u_ref=None, terminal_p=None, horizon=None,
                    rotor=True, angle_limit=None, rate_limit=None, with_cost=False, d_decay=None):
    """The same MPC posed independently (states as variables, wrench inputs, mixer constraints); with
    ``with_cost`` also its optimal objective (Algorithm 1's J, constants included). The disturbance of step k is
    ``dist * d_decay**k`` (default Algorithm 2's detector decay per step)."""
    mp = params.mpc
    n = horizon or mp.horizon
    w = np.diag(np.square(mp.wq))
    r = np.diag(np.square(mp.wr))
    ur = np.array([params.vehicle.hover_thrust_n, 0, 0, 0]) if u_ref is None else u_ref
    dd = disturbance_matrix() @ (np.zeros(4) if dist is None else dist)
    rho = mp.disturbance_decay ** (mp.step_s * params.timing.outer_rate_hz) if d_decay is None else d_decay
    ref = np.tile(ref, (n, 1)) if np.ndim(ref) == 1 else ref
    x = cp.Variable((n + 1, 8))
    u = cp.Variable((n, 4))
    g, lo, hi = wrench_constraint(params.vehicle)
    cons = [x[0] == x0]
    cost = 0
    for k in range(n):
        cons.append(x[k + 1] == model.A @ x[k] + model.B @ u[k] + model.offset + dd * rho ** k)
        if rotor:
            cons += [g @ u[k] >= lo, g @ u[k] <= hi]
        if angle_limit is not None:
            cons += [cp.abs(x[k + 1, 1:3]) <= angle_limit]
        if rate_limit is not None:
            cons += [cp.abs(x[k + 1, 5:8]) <= rate_limit]
        cost += cp.quad_form(u[k] - ur, r)
        if terminal_p is not None and k == n - 1:
            xr = np.concatenate([ref[k], np.zeros(4)])
            cost += cp.quad_form(x[k + 1] - xr, terminal_p)
        else:
            cost += cp.quad_form(x[k + 1, :4] - ref[k], w)
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    assert prob.status == cp.OPTIMAL
    if with_cost:
        return u.value, x.value[1:], prob.value
    return u.value, x.value[1:]


def _cost(params, plan, states, ref):
    w = np.square(params.mpc.wq)
    r = np.square(params.mpc.wr)
    ur = np.array([params.vehicle.hover_thrust_n, 0, 0, 0])
    return float(np.sum(w * (states[:, :4] - ref) ** 2) + np.sum(r * (plan - ur) ** 2))


def _rotor_thrusts(params, plan):
    g, _, _ = wrench_constraint(params.vehicle)
    return plan @ g.T


@pytest.mark.parametrize("case", range(6))
def test_qp_matches_cvxpy_clarabel_on_random_instances(case):
    params = Params()
    rng = np.random.default_rng(10 + case)
    mpc = LinearMPC(params)
    x0, _ = hover_point(params, z_m=rng.uniform(0, 2))
    x0[1:4] = rng.uniform(-0.3, 0.3, 3)
    big = case % 2 == 0  # even cases: large steps so rotor limits are active
    x0[4:] = rng.normal(size=4) * (0.3 if big else 0.02)
    ref = np.array([x0[0] + rng.uniform(-0.5, 0.5), *(rng.uniform(-0.6, 0.6, 3) if big else
                                                     x0[1:4] + rng.uniform(-0.01, 0.01, 3))])
    dist = rng.normal(size=4) * 0.01 if case >= 4 else None
    res = mpc.solve(x0, ref, disturbance=dist)
    assert res.ok, res.status
    u_ref, x_ref = cvxpy_reference(params, mpc.model, x0, ref, dist)
    np.testing.assert_allclose(res.plan, u_ref, atol=1e-4)
    np.testing.assert_allclose(res.states, x_ref, atol=1e-4)
    # same optimal cost (the independent solver's plan is no better than ours)
    c_daqp, c_cv = _cost(params, res.plan, res.states, ref), _cost(params, u_ref, x_ref, ref)
    assert c_daqp == pytest.approx(c_cv, rel=1e-6, abs=1e-8)
    f = _rotor_thrusts(params, res.plan)
    v = params.vehicle
    assert np.all(f >= v.rotor_thrust_min_n - 1e-6) and np.all(f <= v.rotor_thrust_max_n + 1e-6)
    active = np.any(np.isclose(f, v.rotor_thrust_min_n, atol=1e-6) | np.isclose(f, v.rotor_thrust_max_n, atol=1e-6))
    if big:
        assert active, "this instance was meant to hit the rotor limits"
    else:
        assert not active


def test_qp_with_reference_trajectory_and_relinearised_model_matches_cvxpy():
    params = Params()
    rng = np.random.default_rng(3)
    mpc = LinearMPC(params)
    x0 = np.array([1.0, 0.4, -0.2, 0.3, 0.1, 0.5, -0.4, 0.2])
    u_lin = np.array([14.0, 0.0, 0.0, 0.0])
    model = linearize(params, x0, u_lin, params.mpc.step_s)
    ref = np.column_stack([np.linspace(1.0, 1.2, 20), rng.uniform(-0.5, 0.5, (20, 3))])
    res = mpc.solve(x0, ref, mode="relinearised", model=model, u_ref=u_lin)
    assert res.ok
    u_cv, x_cv = cvxpy_reference(params, model, x0, ref, u_ref=u_lin)
    np.testing.assert_allclose(res.plan, u_cv, atol=5e-5)
    np.testing.assert_allclose(res.states, x_cv, atol=1e-5)
    # a second call reuses the re-linearised solver (warm start) and must give the same answer
    res2 = mpc.solve(x0, ref, mode="relinearised", model=model, u_ref=u_lin)
    np.testing.assert_allclose(res2.plan, res.plan, atol=1e-9)


@pytest.mark.parametrize("big", [False, True])
def test_relinearised_fast_path_matches_cvxpy_and_generic_path(big):
    """Held reference, re-linearised model: the output-row-only QP (with and without active rotor limits)."""
    params = Params()
    x0 = np.array([1.0, 0.35, -0.15, 0.2, 0.1, 0.3, -0.2, 0.1])
    if not big:
        x0[4:] *= 0.05
    u_lin = np.array([params.vehicle.hover_thrust_n / (np.cos(0.35) * np.cos(0.15)), 0.0, 0.0, 0.0])
    model = linearize(params, x0, u_lin, params.mpc.step_s)
    ref = np.array([1.1, -0.3, 0.4, 0.0]) if big else np.array([1.0, 0.36, -0.15, 0.2])
    d = np.array([0.0, 0.01, 0.0, 0.0])
    mpc = LinearMPC(params)
    res = mpc.solve(x0, ref, mode="relinearised", model=model, u_ref=u_lin, disturbance=d)
    assert res.ok
    u_cv, x_cv = cvxpy_reference(params, model, x0, ref, dist=d, u_ref=u_lin)
    np.testing.assert_allclose(res.plan, u_cv, atol=1e-4)
    np.testing.assert_allclose(res.states, x_cv, atol=1e-4)
    f = _rotor_thrusts(params, res.plan)
    assert np.any(np.isclose(f, 0.0, atol=1e-6) | np.isclose(f, 9.5, atol=1e-6)) == big
    # the generic path (an (N, 4) reference with the same rows) gives the same answer
    relin = {"mode": "relinearised", "model": model, "u_ref": u_lin, "disturbance": d}
    res_g = mpc.solve(x0, np.tile(ref, (mpc.horizon, 1)), **relin)
    np.testing.assert_allclose(res.plan, res_g.plan, atol=1e-6)
    # rates without the disturbance term (Tm) = full prediction minus the Sdbar d part
    fresh = mpc.solve(x0, ref, **relin)  # nothing formed yet: lazy path
    for k in (0, 1, 5):
        np.testing.assert_allclose(fresh.rates_at(k, include_disturbance=False),
                                   res_g.states[k, 5:8] - res_g.disturbance_states[k, 5:8], atol=1e-6)
        np.testing.assert_allclose(res.rates_at(k, include_disturbance=False),
                                   res_g.states[k, 5:8] - res_g.disturbance_states[k, 5:8], atol=1e-6)
        # the compiled first-input-and-rates pass (Tm) of the re-linearised path
        lazy = mpc.solve(x0, ref, **relin)
        np.testing.assert_allclose(lazy.input_and_rates(k), np.concatenate(
            [res_g.plan[0], res_g.states[k, 5:8] - res_g.disturbance_states[k, 5:8]]), atol=1e-6)


def test_block_toeplitz_condensing_equals_dense_qp_terms():
    """The compiled re-linearised condensing (H, f) equals the dense Sbar' Qbar Sbar construction."""
    from sphere_mpc.control.mpc import _nb_condense

    params = Params()
    rng = np.random.default_rng(3)
    mpc = LinearMPC(params)
    for _ in range(3):
        x0 = np.concatenate([rng.normal(0, 0.3, 4), rng.normal(0, 0.5, 4)])
        u_lin = np.array([params.vehicle.hover_thrust_n * 1.1, 0.01, -0.02, 0.0])
        model = linearize(params, x0, u_lin, params.mpc.step_s)
        ref, d = rng.normal(0, 0.3, 4), rng.normal(0, 0.02, 4)
        t = mpc._qp_terms(model, u_lin)
        f_dense = t["Fx"] @ x0 + t["Fr_held"] @ ref + t["Fd"] @ d + t["f0"]
        nu = 4 * mpc.horizon
        h, f = np.empty((nu, nu)), np.empty(nu)
        _nb_condense(model.A, model.B @ mpc.M, model.offset, mpc.E @ d, x0, ref, np.diag(mpc.W).copy(),
                     mpc.M.T @ mpc.R @ mpc.M, mpc.M.T @ mpc.R @ u_lin, mpc.horizon, h, f, mpc.d_decay)
        np.testing.assert_allclose(h, t["H"], rtol=1e-10, atol=1e-9 * np.abs(t["H"]).max())
        np.testing.assert_allclose(f, f_dense, rtol=1e-10, atol=1e-9 * np.abs(f_dense).max())
        np.testing.assert_array_equal(h, h.T)


def test_soft_state_bounds_equal_hard_bounds_when_feasible():
    params = _params(angle_limit_rad=0.35, rate_limit_rad_s=1.5)
    mpc = LinearMPC(params)
    x0, _ = hover_point(params, z_m=1.0)
    ref = np.array([1.0, 0.6, 0.0, 0.0])  # asks for more than the angle limit
    res = mpc.solve(x0, ref)
    assert res.ok
    u_cv, x_cv = cvxpy_reference(params, mpc.model, x0, ref, angle_limit=0.35, rate_limit=1.5)
    np.testing.assert_allclose(res.states, x_cv, atol=1e-4)
    assert np.max(np.abs(res.states[:, 1])) <= 0.35 + 1e-4
    assert np.max(np.abs(res.states[:, 1])) > 0.34  # the bound is active
    # an initial state outside the rate bound: soft, so still a solution (no infeasibility)
    x_bad = x0.copy()
    x_bad[5] = 3.0
    assert mpc.solve(x_bad, ref).ok


def test_terminal_dare_cost_first_move_equals_discrete_lqr():
    params = _params(terminal_cost=True)
    mpc = LinearMPC(params, rotor_constraints=False)
    m = mpc.model
    w = np.diag(np.square(params.mpc.wq))
    q = m.C.T @ w @ m.C
    r = np.diag(np.square(params.mpc.wr))
    p = solve_discrete_are(m.A, m.B, q, r)
    k = np.linalg.solve(r + m.B.T @ p @ m.B, m.B.T @ p @ m.A)
    rng = np.random.default_rng(4)
    ur = mpc.u_ref
    for _ in range(5):
        x0 = np.concatenate([[1.0], rng.normal(size=7) * 0.05])
        ref = np.array([1.0 + rng.normal() * 0.05, *(rng.normal(size=3) * 0.05)])
        xr = np.concatenate([ref, np.zeros(4)])
        # x_ref is an equilibrium of the hover model with u = u_ref only if gravity is balanced:
        # the LQR law acts on deviations from it
        res = mpc.solve(x0, ref)
        assert res.ok
        np.testing.assert_allclose(res.plan[0], ur - k @ (x0 - xr), rtol=1e-6, atol=1e-7)
    # and with the constrained solver, small deviations keep the rotors inside: same first move
    mpc_c = LinearMPC(params)
    res_c = mpc_c.solve(x0, ref)
    np.testing.assert_allclose(res_c.plan[0], ur - k @ (x0 - xr), rtol=1e-6, atol=1e-7)


def test_unconstrained_gain_is_the_unconstrained_qp():
    params = Params()
    mpc = LinearMPC(params, rotor_constraints=False)
    k_first, k_all = mpc.unconstrained_gain()
    x0 = np.array([0.9, 0.05, -0.02, 0.01, 0.0, 0.1, 0.0, -0.1])
    ref = np.array([1.0, 0.1, 0.0, 0.0])
    d = np.array([0.01, -0.02, 0.0, 0.0])
    res = mpc.solve(x0, ref, disturbance=d)
    z = np.concatenate([x0, ref, d, [1.0]])
    np.testing.assert_allclose(k_all @ z, res.plan.ravel(), rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(k_first @ z, res.plan[0], rtol=1e-7, atol=1e-8)


def test_warm_started_sequence_equals_cold_solves():
    params = Params()
    warm = LinearMPC(params)
    rng = np.random.default_rng(5)
    for _ in range(15):
        x0 = np.concatenate([[1.0], rng.normal(size=7) * 0.3])
        ref = np.array([1.0, *rng.uniform(-0.6, 0.6, 3)])
        a = warm.solve(x0, ref)
        b = LinearMPC(params).solve(x0, ref)
        assert a.ok and b.ok
        np.testing.assert_allclose(a.plan, b.plan, atol=1e-6)


def test_reset_keeps_the_factorisation_and_starts_the_next_solve_cold(monkeypatch):
    """The fixed model's Hessian is factored once: reset() empties DAQP's working set but keeps the solver; the
    next solve is a cold start, equal to a new solver's iterations and plan."""
    import daqp

    params = Params()
    mpc = LinearMPC(params)
    mpc.unconstrained_shortcut = False  # DAQP every solve
    rng = np.random.default_rng(9)
    states = [np.concatenate([[0.0], rng.normal(size=7) * 0.8]) for _ in range(4)]
    ref = np.zeros(4)
    for x in states[:3]:
        assert mpc.solve(x, ref).ok
    made = []
    real_model = daqp.Model
    monkeypatch.setattr(daqp, "Model", lambda: made.append(1) or real_model())
    mpc.reset()
    after_reset = mpc.solve(states[3], ref)
    assert made == []  # no new solver set up (no refactorisation)
    fresh = LinearMPC(params)
    fresh.unconstrained_shortcut = False
    cold = fresh.solve(states[3], ref)
    assert after_reset.ok and cold.ok and after_reset.iterations == cold.iterations > 1
    np.testing.assert_allclose(after_reset.plan, cold.plan, atol=1e-9)


def test_non_finite_input_gives_failed_result_not_exception():
    mpc = LinearMPC(Params())
    res = mpc.solve(np.full(8, np.nan), np.zeros(4))
    assert not res.ok and "non-finite" in res.status
    res = mpc.solve(np.zeros(8), np.array([np.inf, 0, 0, 0]))
    assert not res.ok


def test_weights_are_radians_squared():
    """Q = C'(Wq'Wq)C, R = Wr'Wr with Table III values (Algorithm 1 lines 4-5)."""
    mpc = LinearMPC(Params())
    np.testing.assert_allclose(np.diag(mpc.Q)[:4], [8100.0, 4.0, 4.0, 4.0])
    np.testing.assert_allclose(np.diag(mpc.Q)[4:], 0.0)
    np.testing.assert_allclose(np.diag(mpc.R), [25.0, 0.25, 0.25, 0.25])


def test_fixed_path_lazy_rates_equal_full_prediction():
    mpc = LinearMPC(Params())
    x0 = np.array([1.0, 0.1, -0.05, 0.0, 0.1, 0.3, -0.2, 0.1])
    ref = np.array([1.0, 0.5, 0.0, 0.0])
    d = np.array([0.0, 0.02, -0.01, 0.0])
    full = mpc.solve(x0, ref, disturbance=d)
    states, dstates = full.states, full.disturbance_states
    for k in (0, 1, 7):
        fresh = mpc.solve(x0, ref, disturbance=d)
        np.testing.assert_allclose(fresh.rates_at(k), states[k, 5:8], atol=1e-9)
        np.testing.assert_allclose(fresh.rates_at(k, include_disturbance=False),
                                   states[k, 5:8] - dstates[k, 5:8], atol=1e-9)
        np.testing.assert_allclose(fresh.first_input(), full.plan[0], atol=1e-9)
    # disturbance part is the Sdbar d rollout
    np.testing.assert_allclose(dstates.ravel(), mpc.prediction().Sdbar @ d, atol=1e-12)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/maps")
def test_limit_blas_threads_finds_numpys_openblas():
    from sphere_mpc.control.mpc import limit_blas_threads

    np.ones((4, 4)) @ np.ones((4, 4))
    assert limit_blas_threads(1) >= 1


@pytest.mark.slow
def test_bench_quick_reports_the_contract_keys():
    """``sphere-mpc bench`` smoke run: the JSON contract (no timing assertions: speed lives in the bench)."""
    from sphere_mpc.benchmark import run_bench

    res = run_bench(quick=True)
    for key in ("mpc_fixed_us_median", "mpc_fixed_us_p99", "mpc_relin_us_median", "cvxpy_us_median",
                "closed_form_us_median", "speedup_vs_cvxpy", "sim_pid_rtf", "sim_mpc_pid_rtf", "machine"):
        assert key in res
    assert res["speedup_vs_cvxpy"] == pytest.approx(res["cvxpy_us_median"] / res["mpc_fixed_us_median"])
    assert 0.0 < res["qp_constrained_fraction"] < 1.0  # rotor limits active in part of the cycles
    assert res["detector_fired_cycles"] > 0 and res["fallbacks"] == 0
    assert res["cvxpy_max_plan_diff"] < 0.1 and res["osqp_direct_max_plan_diff"] < 0.1  # same QP


@pytest.mark.parametrize("path", ["shortcut", "daqp", "generic", "relin-fast", "relin-fast-daqp", "relin-generic",
                                  "terminal"])
def test_cost_is_the_plans_objective_with_its_constants_on_every_path(path):
    """``MpcResult.cost`` equals the optimal objective of the same MPC posed in CVXPY (J with every constant),
    whichever path solved it: the unconstrained shortcut, DAQP, the generic path, the re-linearised ones."""
    params = _params(terminal_cost=True) if path == "terminal" else Params()
    mpc = LinearMPC(params)
    x0, _ = hover_point(params, z_m=1.0)
    big = path in ("daqp", "relin-fast-daqp", "generic", "terminal")
    x0[1:4] = [0.2, -0.1, 0.05]
    x0[4:] = [0.3, 1.5, -1.0, 0.4] if big else [0.01, 0.02, -0.01, 0.0]
    ref = np.array([1.1, -0.3, 0.4, 0.0]) if big else np.array([1.0, 0.21, -0.1, 0.05])
    d = np.array([0.0, 0.01, -0.02, 0.0])
    model, u_ref, kw = mpc.model, None, {}
    if path.startswith("relin"):
        u_ref = np.array([params.vehicle.hover_thrust_n / (np.cos(0.2) * np.cos(0.1)), 0.0, 0.0, 0.0])
        model = linearize(params, x0, u_ref, params.mpc.step_s)
        kw = {"mode": "relinearised", "model": model, "u_ref": u_ref}
    if path == "daqp":
        mpc.unconstrained_shortcut = False
    reference = np.tile(ref, (mpc.horizon, 1)) if path in ("generic", "relin-generic") else ref
    p = mpc.terminal_weight(model) if path == "terminal" else None
    res = mpc.solve(x0, reference, disturbance=d, **kw)
    assert res.ok
    if path in ("shortcut", "relin-fast"):
        assert res.iterations == 0  # the unconstrained minimiser was the optimum
    elif path in ("daqp", "relin-fast-daqp"):
        assert res.iterations > 0
    _, _, j_cv = cvxpy_reference(params, model, x0, reference, dist=d, u_ref=u_ref, terminal_p=p, with_cost=True)
    assert res.cost == pytest.approx(j_cv, rel=1e-6)
    assert res.cost > 0.0


def test_cost_summed_term_by_term_over_the_plan():
    """The cost is Algorithm 1's J evaluated on the returned plan and states (no solver involved)."""
    params = Params()
    mpc = LinearMPC(params)
    x0 = np.array([1.0, 0.1, -0.05, 0.0, 0.1, 0.3, -0.2, 0.1])
    ref = np.array([1.2, 0.5, 0.0, 0.0])
    res = mpc.solve(x0, ref)
    w, r = np.square(params.mpc.wq), np.square(params.mpc.wr)
    ur = np.array([params.vehicle.hover_thrust_n, 0, 0, 0])
    j = sum(w @ (res.states[k, :4] - ref) ** 2 + r @ (res.plan[k] - ur) ** 2 for k in range(mpc.horizon))
    assert res.cost == pytest.approx(j, rel=1e-12)
    assert mpc.solve(np.full(8, np.nan), ref).cost is None


def test_solve_mode_must_match_the_model_argument():
    from sphere_mpc.errors import ConfigError

    params = Params()
    mpc = LinearMPC(params)
    x0, u0 = hover_point(params, z_m=1.0)
    model = linearize(params, x0, u0, params.mpc.step_s)
    with pytest.raises(ConfigError, match="relinearised"):
        mpc.solve(x0, np.zeros(4), model=model)  # the old silent switch
    with pytest.raises(ConfigError, match="needs model="):
        mpc.solve(x0, np.zeros(4), mode="relinearised")
    with pytest.raises(ConfigError, match="u_ref"):
        mpc.solve(x0, np.zeros(4), u_ref=u0 * 1.1)
    with pytest.raises(ConfigError, match="mode must be"):
        mpc.solve(x0, np.zeros(4), mode="adaptive")
    # the fixed mode by name or default, and the re-linearised mode at the hover point: the same plan
    a = mpc.solve(x0, np.array([1.0, 0.1, 0.0, 0.0]))
    b = mpc.solve(x0, np.array([1.0, 0.1, 0.0, 0.0]), mode="fixed")
    c = mpc.solve(x0, np.array([1.0, 0.1, 0.0, 0.0]), mode="relinearised", model=model)
    np.testing.assert_allclose(b.plan, a.plan, atol=1e-12)
    np.testing.assert_allclose(c.plan, a.plan, atol=1e-8)


def test_every_status_is_an_enum_member_with_its_detail_apart():
    """Solved and failed solves carry a QpStatus (compared by identity, not text); the free text is `detail`."""
    from sphere_mpc.control.qp import QpStatus

    mpc = LinearMPC(Params())
    ok = mpc.solve(np.zeros(8), np.array([1.0, 0.1, 0.0, 0.0]))
    assert ok.status is QpStatus.OPTIMAL and ok.detail == "" and ok.reason == "optimal"
    bad = mpc.solve(np.full(8, np.nan), np.array([1.0, 0.1, 0.0, 0.0]))
    assert bad.status is QpStatus.NON_FINITE_INPUT and not bad.ok and bad.cost is None
