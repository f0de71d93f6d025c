"""Condensed constrained linear MPC (paper Algorithm 1) solved by DAQP (dense dual active set).

Prediction (Algorithm 1 lines 7-22) over ``N`` steps of ``dt`` with the absolute affine model
``x[k+1] = A x[k] + B u[k] + Dd d rho^k + o`` (``o`` = the model's ``offset``, gravity at hover; ``Dd d`` the
disturbance term of Algorithm 2, decaying by ``rho`` per step as the detector's estimate does), condensed to
``X = Tbar x_0 + Sbar U + Sdbar d + sbar`` (:mod:`.condensing`); the QP is solved by DAQP through :mod:`.qp`.

Cost (Algorithm 1 lines 4-6, 26-29; ``Q = C' Wq' Wq C``, ``R = Wr' Wr``, radians, squared as written)::

    J = sum_{k=1}^{N} (x_k - x_ref,k)' Q (x_k - x_ref,k) + sum_{k=0}^{N-1} (u_k - u_r)' R (u_k - u_r)

with ``x_ref,k = C' r_k`` (so ``x' Q x_ref = x' C' W r``: the paper's ``K = -2 (Wq' Wq) C`` term) and
``u_r`` the input reference (hover thrust m g, zero torques). With ``terminal_cost`` the last stage weight
``Q`` is replaced by the DARE solution ``P`` of (A, B, Q, R), which makes the unconstrained first move
the infinite-horizon discrete LQR feedback. ``MpcResult.cost`` is this J of the returned plan, with every
constant (the same number whichever path solved the QP).

Constraints: per-rotor thrust ``rotor_thrust_min_n <= F_i <= rotor_thrust_max_n`` (DESIGN.md reading of
Table II). ``u_k = M F_k`` (mixer, eq. 7) is invertible, so the QP is posed in the rotor thrusts
``F = [F_0; ...; F_{N-1}]`` (4N): the rotor limits become simple bounds, which DAQP handles without
forming constraint rows. ``u = M F`` is the same QP (a change of variables); the plan is returned as
wrenches ``u``. Optional angle (|phi|, |theta|) and body-rate (|p|, |q|, |r|) bounds on x_1..x_N are
soft constraints (DAQP ``sense = 8``: exact when feasible, minimally violated otherwise, so a
disturbance that pushes the state outside them never makes the QP infeasible).

Two modes, chosen by ``LinearMPC.solve(mode=...)``. Fixed model (``"fixed"``, the default): H is
constant; DAQP is set up (Cholesky factor) once and each solve only updates the linear term ``f`` (one
matrix-vector product ``[Fx Fr Fd f0] [x; r; d; 1]``) and warm-starts from the previous active set; in the
controller the whole fixed-model step (detector, delay prediction, the unconstrained check, Tm, command) is
one compiled call (``mpc_pid._nb_outer_step`` on ``fixed_step_terms``, then ``finish_fixed_step``).
Re-linearised model (``"relinearised"``, with ``model=``): H and f are rebuilt from the given model every
cycle by a compiled kernel that uses the block-Toeplitz structure of the output rows
(:func:`.condensing._nb_condense`), factored by LAPACK; see ``_solve_relin_fast``.
"""

from __future__ import annotations

import math
import time
from enum import StrEnum

import numba
import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.linalg.lapack import dpotrf, dpotrs, dtrtri

from ..errors import ConfigError
from ..model.linear import C_OUTPUT, N_INPUTS, N_OUTPUTS, N_STATES, DiscreteModel, hover_model, zoh
from ..model.mixer import mixer_matrix
from ..params import Params
from .condensing import (
    DISTURBANCE_STATES,
    PredictionMatrices,
    _nb_condense,
    dense_qp_terms,
    disturbance_matrix,
    prediction_matrices,
)
from .delay import _NO_PIECES, _nb_propagate
from .qp import DaqpModels, QpFailure, QpStatus, daqp_build, qp_solver_build, qp_status

# re-exported: callers import these from here (the QP and condensing pieces live in .qp and .condensing)
__all__ = ["DISTURBANCE_STATES", "LinearMPC", "MpcResult", "PredictionMatrices", "QpStatus", "SolveMode",
           "daqp_build", "disturbance_matrix", "limit_blas_threads", "prediction_matrices", "qp_solver_build"]


class SolveMode(StrEnum):
    """Which QP :meth:`LinearMPC.solve` poses: the fixed model's (factored once) or a re-linearised model's."""

    FIXED = "fixed"
    RELINEARISED = "relinearised"


# module constants: an enum member looked up on its class costs ~0.1 us, and solve() is on the 2 us fast path
_FIXED = SolveMode.FIXED
_OPTIMAL, _SOFT_OPTIMAL = QpStatus.OPTIMAL, QpStatus.SOFT_OPTIMAL
_MODES = {m.value: m for m in SolveMode}  # a str-valued member hashes as its value: either spelling finds it

_ANGLE_STATES = (1, 2)
_RATE_STATES = (5, 6, 7)



# ----- compiled kernels (numba): the per-cycle arithmetic without numpy's per-call overhead ---------------
@numba.njit(cache=True)
def _nb_shortcut(k: np.ndarray, x: np.ndarray, ref: np.ndarray, d: np.ndarray, lo: float, hi: float,
                 z: np.ndarray, w: np.ndarray, kr: np.ndarray, delta: np.ndarray) -> bool:
    """``z = [x; ref; d; 1]``, ``w = K z + Kr delta`` (the unconstrained minimiser; ``delta`` the preview's
    departure from ``ref`` over the horizon, size 0 for a held reference); True if ``lo <= w <= hi``.

    A NaN/inf anywhere in z reaches every element of w (0 * NaN = NaN) and fails both bounds, so True also
    certifies finite input.
    """
    for i in range(8):
        z[i] = x[i]
    for i in range(4):
        z[8 + i] = ref[i]
        z[12 + i] = d[i]
    z[16] = 1.0
    ok = True
    nz = z.shape[0]
    for i in range(k.shape[0]):
        s = 0.0
        for j in range(nz):
            s += k[i, j] * z[j]
        for j in range(delta.shape[0]):
            s += kr[i, j] * delta[j]
        w[i] = s
        if not (s >= lo and s <= hi):
            ok = False
    return ok


@numba.njit(cache=True)
def _nb_input_rates(pz: np.ndarray, pw: np.ndarray, z: np.ndarray, w: np.ndarray, out: np.ndarray) -> None:
    """``out = P_z z + P_w w`` (7,): first wrench and Tm's rates in one pass. (Outputs are passed in: boxing
    an array allocated inside costs more than the arithmetic.)"""
    for i in range(pz.shape[0]):
        s = 0.0
        for j in range(z.shape[0]):
            s += pz[i, j] * z[j]
        for j in range(w.shape[0]):
            s += pw[i, j] * w[j]
        out[i] = s


@numba.njit(cache=True)
def _nb_rollout_input_rates(a: np.ndarray, bw: np.ndarray, off: np.ndarray, dvec: np.ndarray, x0: np.ndarray,
                            w: np.ndarray, mix: np.ndarray, k: int, out: np.ndarray, d_decay: float) -> None:
    """``out = [M w_0 (4); rates of x_(k+1) (3)]`` for ``x[j+1] = A x[j] + Bw w_j + off + dvec rho^j`` minus the
    rates of the disturbance-only response ``x[j+1] = A x[j] + dvec rho^j`` from 0 (Tm excludes the disturbance
    term), ``rho = d_decay``, shape (7,)."""
    n = x0.shape[0]
    xf = x0.copy()
    xd = np.zeros(n)
    nf = np.empty(n)
    nd = np.empty(n)
    dk = 1.0
    for step in range(k + 1):
        for i in range(n):
            s = 0.0
            sd = 0.0
            for j in range(n):
                s += a[i, j] * xf[j]
                sd += a[i, j] * xd[j]
            u = 0.0
            for q in range(4):
                u += bw[i, q] * w[4 * step + q]
            nf[i] = s + (u + off[i] + dvec[i] * dk)
            nd[i] = sd + dvec[i] * dk
        xf[:] = nf
        xd[:] = nd
        dk *= d_decay
    for i in range(4):
        s = 0.0
        for q in range(4):
            s += mix[i, q] * w[q]
        out[i] = s
    for i in range(3):
        out[4 + i] = xf[5 + i] - xd[5 + i]


@numba.njit(cache=True)
def _nb_fixed_step(pieces: np.ndarray, x: np.ndarray, ubuf: np.ndarray, row0: int, k: np.ndarray, ref: np.ndarray,
                   d: np.ndarray, lo: float, hi: float, pz: np.ndarray, pw: np.ndarray, x0: np.ndarray,
                   z: np.ndarray, w: np.ndarray, ur: np.ndarray, kr: np.ndarray, delta: np.ndarray) -> int:
    """One fixed-model step without the QP solver: ``x0`` = x propagated through the delay pieces
    (:func:`.delay._nb_propagate`), then :func:`_nb_shortcut` from x0 (with the preview ``kr``, ``delta``) and,
    if the unconstrained minimiser is inside the rotor bounds, Tm's products :func:`_nb_input_rates` into
    ``ur``. Returns 0 (bounds violated or non-finite: the QP solver is needed), 1 (``w`` optimal, ``ur``
    finite), 2 (``w`` optimal, ``ur`` not finite)."""
    _nb_propagate(pieces, x, ubuf, row0, x0)
    if not _nb_shortcut(k, x0, ref, d, lo, hi, z, w, kr, delta):
        return 0
    _nb_input_rates(pz, pw, z, w, ur)
    s = 0.0
    for i in range(ur.shape[0]):
        s += ur[i] * ur[i]
    return 1 if math.isfinite(s) else 2


_WARM = [False]
#: the preview arguments of a held reference (no departure from ``ref`` over the horizon)
_NO_KR = np.zeros((0, 0))
_NO_DELTA = np.zeros(0)


def _warm_up_kernels() -> None:
    """Compile (or load from numba's cache) every kernel once, so no control cycle pays for it."""
    if _WARM[0]:
        return
    n, nu = N_STATES, 4 * 2
    z, w, out = np.zeros(17), np.zeros(nu), np.empty(7)
    _nb_shortcut(np.zeros((nu, 17)), np.zeros(n), np.zeros(4), np.zeros(4), 0.0, 1.0, z, w, _NO_KR, _NO_DELTA)
    _nb_input_rates(np.zeros((7, 17)), np.zeros((7, nu)), z, w, out)
    a, bw = np.eye(n), np.zeros((n, 4))
    _nb_rollout_input_rates(a, bw, np.zeros(n), np.zeros(n), np.zeros(n), w, np.eye(4), 0, out, 1.0)
    _nb_condense(a, bw, np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(4), np.ones(4), np.eye(4), np.zeros(4), 2,
                 np.empty((nu, nu)), np.empty(nu), 1.0)
    zoh(np.zeros((n, n)), np.zeros((n, 4)), 0.01, np.zeros(n))  # the compiled expm behind every ZOH
    _nb_fixed_step(_NO_PIECES, np.zeros(n), np.zeros((1, 4)), 0, np.zeros((nu, 17)), np.zeros(4), np.zeros(4), 0.0, 1.0,
                   np.zeros((7, 17)), np.zeros((7, nu)), np.empty(n), z, w, out, _NO_KR, _NO_DELTA)
    _WARM[0] = True


class MpcResult:
    """One MPC solve: the whole plan, the predicted states, status, cost and timing.

    ``plan (N, 4)``: wrenches [thrust N, tau_x, tau_y, tau_z N m] for steps 0..N-1; ``states (N, 8)``:
    predicted x_1..x_N; ``disturbance_states (N, 8)``: the part of ``states`` due to the disturbance
    term alone (``Sdbar d``); ``cost``: the objective J of Algorithm 1 (module docstring) of this plan, every
    constant included, ``None`` for a failed solve. From the fast paths these are formed on first access only.
    """

    __slots__ = ("_plan", "_states", "_dstates", "_src", "_cost", "_cost_terms", "status", "ok", "solve_time_s",
                 "iterations", "detail")

    def __init__(self, plan: np.ndarray | None, states: np.ndarray | None, status: QpStatus, ok: bool,
                 solve_time_s: float, iterations: int | None, cost: float | None = None,
                 disturbance_states: np.ndarray | None = None, source: tuple | None = None,
                 cost_terms: tuple | None = None, detail: str = "") -> None:
        self._plan, self._states, self._dstates, self._src = plan, states, disturbance_states, source
        self._cost, self._cost_terms = cost, cost_terms
        self.status, self.ok, self.solve_time_s, self.iterations = status, ok, solve_time_s, iterations
        self.detail = detail  # a failure's free text (which exception, which flag, how long); "" when solved

    @property
    def reason(self) -> str:
        """The status with its detail, for a log line."""
        return f"{self.status} ({self.detail})" if self.detail else str(self.status)

    @property
    def cost(self) -> float | None:
        """J of the plan and its predicted states (formed on first access; ``None`` when not ``ok``)."""
        if self._cost is None and self.ok:
            if self._cost_terms is not None:
                w_stack, r, ref, u_ref, p_terminal = self._cost_terms
            elif self._src is not None and self._src[0] == "fixed":
                mpc, z = self._src[1], self._src[3]
                w_stack, r, ref, u_ref, p_terminal = mpc._w_stack, mpc.R, z[8:12], mpc.u_ref, mpc._fixed["P"]
            else:
                return None
            self._cost = plan_cost(self.plan, self.states, ref, u_ref, w_stack, r, p_terminal)
        return self._cost

    # Sources of the lazily formed quantities:
    #   ("fixed", mpc, w, z): fixed model, states = [T 0 Sd sc] z + S w
    #   ("rollout", mpc, w, A, Bw, offset, dvec, x0): a re-linearised model, states by rolling out
    def _rollout(self, steps: int, with_input: bool = True) -> np.ndarray:
        _, mpc, w, a, bw, off, dvec, x0 = self._src
        x = x0.copy() if with_input else np.zeros_like(x0)
        out = np.empty((steps, N_STATES))
        for k in range(steps):
            dk = dvec * mpc.d_decay ** k
            x = a.dot(x) + (bw.dot(w[4 * k:4 * k + 4]) + off + dk if with_input else dk)
            out[k] = x
        return out

    @property
    def plan(self) -> np.ndarray:
        if self._plan is None:
            mpc, w = self._src[1], self._src[2]
            self._plan = w.reshape(mpc.horizon, N_INPUTS) @ mpc._mt
        return self._plan

    @property
    def states(self) -> np.ndarray:
        if self._states is None:
            if self._src[0] == "fixed":
                _, mpc, w, z = self._src
                self._states = (mpc._state_z @ z + mpc._fixed["S"] @ w).reshape(mpc.horizon, N_STATES)
            else:
                self._states = self._rollout(self._src[1].horizon)
        return self._states

    @property
    def disturbance_states(self) -> np.ndarray:
        if self._dstates is None:
            if self._src is None:
                return np.zeros_like(self.states)
            if self._src[0] == "fixed":
                _, mpc, _, z = self._src
                self._dstates = (mpc._fixed["Sd"] @ z[12:16]).reshape(mpc.horizon, N_STATES)
            else:
                self._dstates = self._rollout(self._src[1].horizon, with_input=False)
        return self._dstates

    def first_input(self) -> np.ndarray:
        """``plan[0]`` (4,)."""
        if self._plan is None and self._src is not None:
            return self._src[1].M.dot(self._src[2][:N_INPUTS])
        return self.plan[0].copy()

    def input_and_rates(self, k: int) -> np.ndarray:
        """``[plan[0] (4); rates of x_{k+1} without the disturbance term (3)]`` as one (7,) array."""
        if self._states is None and self._src is not None and self._src[0] == "fixed":
            _, mpc, w, z = self._src
            pz, pw = mpc._input_rate_blocks(k)
            out = np.empty(7)
            _nb_input_rates(pz, pw, z, w, out)
            return out
        if self._states is None and self._src is not None and self._src[0] == "rollout":
            _, mpc, w, a, bw, off, dvec, x0 = self._src
            out = np.empty(7)
            _nb_rollout_input_rates(a, bw, off, dvec, x0, w, mpc.M, k, out, mpc.d_decay)
            return out
        return np.concatenate([self.first_input(), self.rates_at(k, include_disturbance=False)])

    def rates_at(self, k: int, include_disturbance: bool = True) -> np.ndarray:
        """Predicted body rates [p, q, r] at x_{k+1} (3,), optionally without the disturbance term."""
        if self._states is None and self._src is not None:
            if self._src[0] == "fixed":
                _, mpc, w, z = self._src
                rz, rz_nd, rs = mpc._rate_blocks(k)
                return (rz if include_disturbance else rz_nd).dot(z) + rs.dot(w)
            r = self._rollout(k + 1)[k, 5:8]
            if not include_disturbance:
                r = r - self._rollout(k + 1, with_input=False)[k, 5:8]
            return r
        r = self.states[k, 5:8].copy()
        if not include_disturbance:
            r -= self.disturbance_states[k, 5:8]
        return r


def plan_cost(plan: np.ndarray, states: np.ndarray, reference: np.ndarray, u_ref: np.ndarray, w_stack: np.ndarray,
              r: np.ndarray, p_terminal: np.ndarray | None = None) -> float:
    """J of Algorithm 1 summed over the plan: ``sum_k (y_k - r_k)' W_k (y_k - r_k) + (u_k - u_r)' R (u_k - u_r)``
    with ``y_k`` the outputs of ``states[k]``, ``W_k`` = ``diag(w_stack[4k:4k+4])``, plus ``(x_N - C' r_N)' P
    (x_N - C' r_N)`` when ``p_terminal`` weights the last state; ``reference`` (4,) held or (N, 4)."""
    n = plan.shape[0]
    ref = np.broadcast_to(reference, (n, N_OUTPUTS))
    e = states[:, :N_OUTPUTS] - ref
    j = float(np.sum(w_stack.reshape(n, N_OUTPUTS) * e * e))
    if p_terminal is not None:
        xe = states[-1] - C_OUTPUT.T @ ref[-1]
        j += float(xe @ p_terminal @ xe)
    du = plan - u_ref
    return j + float(np.sum((du @ r) * du))


class LinearMPC:
    """Condensed constrained MPC of Algorithm 1; see the module docstring.

    Parameters
    ----------
    params : Params
        ``params.mpc`` (horizon N, step dt, Wq, Wr, terminal cost, bounds) and ``params.vehicle``
        (model, mixer, rotor limits).
    model : DiscreteModel, optional
        Prediction model for the fixed mode; default the hover model at ``params.mpc.step_s``.
    horizon, terminal_cost, angle_limit_rad, rate_limit_rad_s : optional
        Override the ``params.mpc`` values.
    rotor_constraints : bool
        Per-rotor thrust limits on (default) or off (unconstrained QP, except soft state bounds).
    disturbance_decay_per_step : float, optional
        ``rho``: the disturbance term of step k is ``d rho^k`` (:mod:`.condensing`). Default: Algorithm 2's
        detector model, ``mpc.disturbance_decay ** (step / control period)``; 1 holds it constant.
    """

    def __init__(self, params: Params, model: DiscreteModel | None = None, *, horizon: int | None = None,
                 terminal_cost: bool | None = None, angle_limit_rad: float | None = None,
                 rate_limit_rad_s: float | None = None, rotor_constraints: bool = True,
                 disturbance_decay_per_step: float | None = None) -> None:
        mp = params.mpc
        self.params = params
        self.horizon = int(mp.horizon if horizon is None else horizon)
        if self.horizon < 1:
            raise ConfigError(f"mpc horizon must be >= 1, got {self.horizon}")
        self.terminal_cost = bool(mp.terminal_cost if terminal_cost is None else terminal_cost)
        self.angle_limit_rad = mp.angle_limit_rad if angle_limit_rad is None else angle_limit_rad
        self.rate_limit_rad_s = mp.rate_limit_rad_s if rate_limit_rad_s is None else rate_limit_rad_s
        self.rotor_constraints = rotor_constraints
        self.model = hover_model(params, mp.step_s) if model is None else model
        self.step_s = self.model.dt_s
        if disturbance_decay_per_step is None:
            disturbance_decay_per_step = mp.disturbance_decay ** (self.step_s * params.timing.outer_rate_hz)
        if not 0.0 <= disturbance_decay_per_step <= 1.0:
            raise ConfigError(f"disturbance decay per step must be in [0, 1], got {disturbance_decay_per_step!r}")
        self.d_decay = float(disturbance_decay_per_step)
        v = params.vehicle
        wq = np.asarray(mp.wq, dtype=float)
        wr = np.asarray(mp.wr, dtype=float)
        self.W = np.diag(wq) @ np.diag(wq)  # Wq' Wq (4x4)
        self.Q = C_OUTPUT.T @ self.W @ C_OUTPUT  # Algorithm 1 line 4
        self.R = np.diag(wr) @ np.diag(wr)  # line 5
        self.u_ref = np.array([v.hover_thrust_n, 0.0, 0.0, 0.0])
        self.M = mixer_matrix(v)
        self.E = disturbance_matrix()
        n_u = N_INPUTS * self.horizon
        self._mb = np.kron(np.eye(self.horizon), self.M)  # U = Mb F
        lo = v.rotor_thrust_min_n if rotor_constraints else -1e30
        hi = v.rotor_thrust_max_n if rotor_constraints else 1e30
        self._f_lo = np.full(n_u, lo)
        self._f_hi = np.full(n_u, hi)
        self._state_rows = self._state_bound_rows()
        self._w_stack = np.tile(np.diag(self.W), self.horizon)
        if self.terminal_cost:
            self._w_stack[-N_OUTPUTS:] = 0.0  # the last stage is weighted by P instead
        self._rw_blk = np.kron(np.eye(self.horizon), self.M.T @ self.R @ self.M)
        self._qp = DaqpModels(iter_limit=1000)
        #: fixed model: if the unconstrained minimiser satisfies the rotor bounds it is the QP's optimum and
        #: DAQP is skipped for that cycle (exact; ``False`` calls DAQP every cycle)
        self.unconstrained_shortcut = True
        #: fast-path cycles solved by the unconstrained check / by DAQP (for the benchmark)
        self.counts = {"shortcut": 0, "daqp": 0}
        self._setup_fixed()

    # ----- building blocks -------------------------------------------------------------------------
    def _state_bound_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """Row indices into X (8N) and their limits for the optional soft state bounds."""
        rows, lims = [], []
        for k in range(self.horizon):
            if self.angle_limit_rad is not None:
                for i in _ANGLE_STATES:
                    rows.append(k * N_STATES + i)
                    lims.append(self.angle_limit_rad)
            if self.rate_limit_rad_s is not None:
                for i in _RATE_STATES:
                    rows.append(k * N_STATES + i)
                    lims.append(self.rate_limit_rad_s)
        return np.array(rows, dtype=int), np.array(lims, dtype=float)

    def terminal_weight(self, model: DiscreteModel) -> np.ndarray:
        """DARE solution P (8x8) of (A, B, Q, R)."""
        return solve_discrete_are(model.A, model.B, self.Q, self.R)

    def prediction(self, model: DiscreteModel | None = None) -> PredictionMatrices:
        """Tbar, Sbar, Sdbar (for ``Dd = E``, unit disturbance gain, decay ``d_decay``) and sbar of ``model``
        (u-space)."""
        model = self.model if model is None else model
        return prediction_matrices(model.A, model.B, self.E, model.offset, self.horizon, self.d_decay)

    def _qp_terms(self, model: DiscreteModel, u_ref: np.ndarray) -> dict[str, np.ndarray]:
        """Hessian and linear-term matrices in rotor-thrust space for ``model`` (:func:`.dense_qp_terms`)."""
        p = self.terminal_weight(model) if self.terminal_cost else None
        return dense_qp_terms(model.A, model.B @ self.M, self.E, model.offset, self.horizon, self._w_stack,
                              self._rw_blk, self.M.T @ self.R @ u_ref, p, self.d_decay)

    @property
    def iter_limit(self) -> int:
        """DAQP's iteration limit (applied when a solver is set up)."""
        return self._qp.iter_limit

    @iter_limit.setter
    def iter_limit(self, value: int) -> None:
        self._qp.iter_limit = value

    def reset(self) -> None:
        """Drop the solvers' warm starts: each one's next solve starts from an empty working set. The solvers
        and their factorisations are kept (the fixed model's Hessian is factored once, not per reset)."""
        self._qp.reset()

    def _setup_fixed(self) -> None:
        t = self._qp_terms(self.model, self.u_ref)
        self._fixed = t
        self._g_stack = np.hstack([t["Fx"], t["Fr_held"], t["Fd"], t["f0"][:, None]])
        self._z = np.zeros(self._g_stack.shape[1])
        self._z[16] = 1.0
        self._zero_d = np.zeros(len(DISTURBANCE_STATES))
        self._eye_nu = np.eye(N_INPUTS * self.horizon)
        self._one = np.ones(1)
        n_x = N_STATES * self.horizon
        # states = [T 0 Sd sc] [x; r; d; 1] + S w
        self._state_z = np.hstack([t["T"], np.zeros((n_x, N_OUTPUTS)), t["Sd"], t["sc"][:, None]])
        self._zero_states = np.zeros(n_x)
        self._mt = np.ascontiguousarray(self.M.T)
        self._a_empty = np.zeros((0, N_INPUTS * self.horizon))
        self._sense0 = np.zeros(N_INPUTS * self.horizon, dtype=np.int32)
        self._fast = self._state_rows[0].size == 0
        # exact unconstrained minimiser in rotor-thrust space: w = -H^-1 f = K z
        self._k_stack = -np.linalg.solve(t["H"], self._g_stack)
        self._k_ref = -np.linalg.solve(t["H"], t["Fr"])  # the preview's departure from r_1 -> minimiser
        self._lo_scalar = float(self._f_lo.min())
        self._hi_scalar = float(self._f_hi.max())
        self._rate_rows: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._mrm = np.ascontiguousarray(self.M.T @ self.R)  # u_r -> M'R u_r (each block of the f0 term)
        self._wq_diag = np.ascontiguousarray(np.diag(self.W))
        self._rw_small = np.ascontiguousarray(self.M.T @ self.R @ self.M)
        self._nu = N_INPUTS * self.horizon
        _warm_up_kernels()

    # ----- solving ---------------------------------------------------------------------------------
    def _constraints(self, t: dict[str, np.ndarray], x0: np.ndarray, dist: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        rows, lims = self._state_rows
        if rows.size == 0:
            return np.zeros((0, self._f_lo.size)), self._f_hi, self._f_lo, np.zeros(self._f_lo.size, np.int32)
        a = t["S"][rows]
        free = (t["T"] @ x0 + t["Sd"] @ dist + t["sc"])[rows]
        bu = np.concatenate([self._f_hi, lims - free])
        bl = np.concatenate([self._f_lo, -lims - free])
        sense = np.concatenate([np.zeros(self._f_lo.size, np.int32), np.full(rows.size, 8, np.int32)])
        return a, bu, bl, sense

    def _reference_term(self, t: dict[str, np.ndarray], reference: np.ndarray, held: bool) -> np.ndarray:
        if held:
            return t["Fr_held"] @ reference
        return t["Fr"] @ reference.reshape(-1)

    def solve(self, x: np.ndarray, reference: np.ndarray, *, disturbance: np.ndarray | None = None,
              mode: SolveMode | str = SolveMode.FIXED, model: DiscreteModel | None = None,
              u_ref: np.ndarray | None = None) -> MpcResult:
        """Solve the QP from state ``x (8,)`` for ``reference`` ((4,) held, or (N, 4): r_1..r_N).

        ``disturbance (4,)``: Algorithm 2's ``Dd d`` of the first prediction step on [z_dot, p, q, r] (already
        scaled by Dvalue); step k gets ``d * d_decay**k``. ``mode``: ``"fixed"`` (the model the MPC was built
        with, its QP factored once) or ``"relinearised"`` (the QP of ``model``, rebuilt every call; ``model``
        required). ``u_ref``: input
        reference (default hover thrust m g, zero torques; another one only when re-linearised). A mode that
        does not match ``model``/``u_ref`` is a :class:`ConfigError`. Never raises on solver trouble: ``ok``
        is False and ``status`` says why.
        """
        t0 = time.perf_counter()
        if model is not None or u_ref is not None or (mode is not _FIXED and mode != "fixed"):
            mode = self._check_mode(mode, model, u_ref)
        else:
            mode = _FIXED
        if (mode is _FIXED and u_ref is None and self._fast and type(x) is np.ndarray
                and x.shape == (N_STATES,)
                and type(reference) is np.ndarray and reference.shape == (N_OUTPUTS,)
                and (disturbance is None or (type(disturbance) is np.ndarray and disturbance.shape == (4,)))):
            return self._solve_fast(x, reference, disturbance, t0)
        x = np.asarray(x, dtype=float)
        ref = np.asarray(reference, dtype=float)
        held = ref.shape == (N_OUTPUTS,)
        if not held and ref.shape != (self.horizon, N_OUTPUTS):
            raise ConfigError(f"reference must have shape (4,) or ({self.horizon}, 4), got {ref.shape}")
        dist = np.zeros(len(DISTURBANCE_STATES)) if disturbance is None else np.asarray(disturbance, float)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(ref)) and np.all(np.isfinite(dist))):
            return self._failed(QpStatus.NON_FINITE_INPUT, t0)
        relin = mode is SolveMode.RELINEARISED
        u_r = self.u_ref if u_ref is None else np.asarray(u_ref, float)
        if (relin and held and not self.terminal_cost and self._state_rows[0].size == 0 and x.shape == (N_STATES,)
                and dist.shape == (len(DISTURBANCE_STATES),)):
            return self._solve_relin_fast(model, u_r, x, ref, dist, t0)
        if relin:
            t = self._qp_terms(model, u_r)
            f = t["Fx"] @ x + self._reference_term(t, ref, held) + t["Fd"] @ dist + t["f0"]
        else:
            t = self._fixed
            if held:
                z = self._z
                z[:8] = x
                z[8:12] = ref
                z[12:16] = dist
                z[16] = 1.0
                f = self._g_stack @ z
            else:
                f = t["Fx"] @ x + self._reference_term(t, ref, False) + t["Fd"] @ dist + t["f0"]
        a, bu, bl, sense = self._constraints(t, x, dist)
        changed = {"f": f}
        if relin:
            changed["H"] = t["H"]
        if a.shape[0]:  # state bounds move with the state (and their rows with the model when re-linearised)
            changed.update(bupper=bu, blower=bl)
            if relin:
                changed["A"] = a
        out = self._daqp("relin-generic" if relin else "fixed-generic",
                         lambda m: m.setup(t["H"], f, a, bu, bl, sense), lambda m: m.update(**changed), t0, sense)
        if isinstance(out, MpcResult):
            return out
        w, _, flag, info = out
        plan = (w.reshape(self.horizon, N_INPUTS)) @ self.M.T
        dstates = t["Sd"] @ dist
        states = (t["T"] @ x + t["S"] @ w + dstates + t["sc"]).reshape(self.horizon, N_STATES)
        return MpcResult(plan=plan, states=states, status=qp_status(flag), ok=True,
                         solve_time_s=time.perf_counter() - t0, iterations=int(info["iterations"]),
                         disturbance_states=dstates.reshape(self.horizon, N_STATES),
                         cost_terms=(self._w_stack, self.R, ref.copy(), u_r.copy(), t["P"]))

    def _check_mode(self, mode: SolveMode | str, model: DiscreteModel | None, u_ref: np.ndarray | None
                    ) -> SolveMode:
        """``mode`` as a :class:`SolveMode`, or a ConfigError when it does not match ``model`` / ``u_ref``."""
        mode_in, mode = mode, _MODES.get(mode) if isinstance(mode, str) else None
        if mode is None:
            raise ConfigError(f"LinearMPC.solve: mode must be 'fixed' or 'relinearised', got {mode_in!r}")
        if mode is SolveMode.RELINEARISED:
            if model is None:
                raise ConfigError("LinearMPC.solve: mode='relinearised' needs model= (the re-linearised model)")
        elif model is not None:
            raise ConfigError("LinearMPC.solve: model= is only used with mode='relinearised' (the fixed mode solves "
                              "the model the MPC was built with)")
        elif u_ref is not None and not np.array_equal(u_ref, self.u_ref):
            raise ConfigError("LinearMPC.solve: a u_ref other than the fixed QP's needs mode='relinearised'")
        return mode

    def _daqp(self, key: str, setup, update, t0: float, sense0: np.ndarray):
        """:meth:`.DaqpModels.solve` with model ``key``: ``(x, fval, flag, info)``, or a failed MpcResult."""
        out = self._qp.solve(key, setup, update, sense0)
        if type(out) is QpFailure:
            return self._failed(out.status, t0, out.detail, out.iterations)
        return out

    def _solve_fast(self, x: np.ndarray, ref: np.ndarray, dist: np.ndarray | None, t0: float) -> MpcResult:
        """Fixed model, held reference, rotor bounds only: one product for f, then DAQP's update/solve."""
        z = np.empty(17)
        w = np.empty(self._nu)
        # z = [x; r; d; 1], w = K z: the exact unconstrained minimiser -H^-1 f; inside the rotor bounds it is
        # the optimum of the convex QP (the first step of any active-set method). A NaN/inf anywhere in z
        # reaches every element of w, so passing both bounds also certifies finite input.
        if (_nb_shortcut(self._k_stack, x, ref, self._zero_d if dist is None else dist, self._lo_scalar,
                         self._hi_scalar, z, w, _NO_KR, _NO_DELTA) and self.unconstrained_shortcut):
            self.counts["shortcut"] += 1
            return MpcResult(None, None, _OPTIMAL, True, time.perf_counter() - t0, 0, None, None,
                             ("fixed", self, w, z))
        return self._solve_fixed_daqp(z, t0)

    def _solve_fixed_daqp(self, z: np.ndarray, t0: float, delta: np.ndarray | None = None,
                          cost_terms: tuple | None = None) -> MpcResult:
        """DAQP on the fixed-model QP for ``z = [x; r; d; 1]`` (f = G z, plus ``Fr delta`` for a preview that
        departs from r by ``delta`` (4N)), warm-started from its last solve."""
        if not math.isfinite(z.dot(z)):
            return self._failed(QpStatus.NON_FINITE_INPUT, t0)
        f = self._g_stack.dot(z)
        if delta is not None and delta.size:
            f = f + self._fixed["Fr"].dot(delta)
        self.counts["daqp"] += 1
        out = self._daqp("fixed",
                         lambda m: m.setup(self._fixed["H"], f, self._a_empty, self._f_hi, self._f_lo, self._sense0),
                         lambda m: m.update(f=f), t0, self._sense0)
        if isinstance(out, MpcResult):
            return out
        w, _, flag, info = out
        return MpcResult(None, None, _OPTIMAL if flag == 1 else _SOFT_OPTIMAL, True,
                         time.perf_counter() - t0, info["iterations"], None, None, ("fixed", self, w, z), cost_terms)

    def fixed_step_terms(self, k: int) -> tuple[np.ndarray, float, float, np.ndarray, np.ndarray]:
        """``(K, lo, hi, P_z, P_w)``: the constant inputs of ``_nb_fixed_step`` (delay propagation, the
        unconstrained shortcut of :meth:`solve` and :meth:`MpcResult.input_and_rates` ``(k)`` in one compiled
        pass), for the controller's fused kernel."""
        pz, pw = self._input_rate_blocks(k)
        return self._k_stack, self._lo_scalar, self._hi_scalar, pz, pw

    def preview_terms(self, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(r_1 (4,), Kr, delta)`` for a reference over the horizon ``(N, 4)`` (rows r_1..r_N): ``z`` carries
        r_1 and ``delta = rbar - [r_1; ...; r_1]`` (4N) the rest, ``w = K z + Kr delta`` with ``Kr = -H^-1 Fr``
        (Algorithm 1 line 29 with the whole rbar). A reference that stays at r_1 gives the held terms (size 0)."""
        r1 = reference[0]
        delta = (reference - r1).reshape(-1)
        if not delta.any():
            return r1, _NO_KR, _NO_DELTA
        return r1, self._k_ref, delta

    def preview_cost_terms(self, reference: np.ndarray) -> tuple:
        """The cost terms of a fixed-model result for the reference ``(N, 4)`` (its J uses every row)."""
        return (self._w_stack, self.R, np.array(reference, dtype=float), self.u_ref, self._fixed["P"])

    def finish_fixed_step(self, flag: int, z: np.ndarray, w: np.ndarray, t0: float, delta: np.ndarray | None = None,
                          cost_terms: tuple | None = None) -> MpcResult:
        """The result of a ``_nb_fixed_step`` call that returned ``flag`` for ``z = [x0; r; d; 1]`` (and the
        preview's ``delta``, with its ``cost_terms``): the unconstrained minimiser ``w`` (flag 1 or 2 with the
        shortcut on), else DAQP's solve."""
        if flag == 0 or not self.unconstrained_shortcut:
            return self._solve_fixed_daqp(z, t0, delta, cost_terms)
        self.counts["shortcut"] += 1
        return MpcResult(None, None, _OPTIMAL, True, time.perf_counter() - t0, 0, None, None,
                         ("fixed", self, w, z), cost_terms)

    def _solve_relin_fast(self, model: DiscreteModel, u_ref: np.ndarray, x: np.ndarray, ref: np.ndarray,
                          dist: np.ndarray, t0: float) -> MpcResult:
        offset = model.offset
        a = model.A
        bw = model.B.dot(self.M)
        dvec = self.E.dot(dist)
        nu = N_INPUTS * self.horizon
        h = np.empty((nu, nu))
        f = np.empty(nu)
        # the same QP as _qp_terms (tested), condensed by the compiled block-Toeplitz kernel
        _nb_condense(a, bw, offset, dvec, x, ref, self._wq_diag, self._rw_small, self._mrm.dot(u_ref),
                     self.horizon, h, f, self.d_decay)
        src_tail = (a, bw, offset, dvec, x)
        cost_terms = (self._w_stack, self.R, ref.copy(), u_ref.copy(), None)  # copies: J is formed later
        # H = L L' (LAPACK). Unconstrained minimiser first; if it violates a bound, DAQP solves the QP in
        # v = L' w, where the Hessian is the identity (set up once, never refactored) and the rotor bounds
        # become the general constraints lo <= L^-T v <= hi: only A and f change per cycle, which saves
        # DAQP's O(n^3) refactorisation of a new H (the same QP, tested against CVXPY).
        c, info = dpotrf(h, lower=1, clean=1, overwrite_a=0)
        if info != 0:
            return self._failed(QpStatus.NOT_POSITIVE_DEFINITE, t0, f"re-linearised, dpotrf {info}")
        if self.unconstrained_shortcut:
            w, info = dpotrs(c, f, lower=1)
            if info == 0:
                w = -w
                if w.min() >= self._lo_scalar and w.max() <= self._hi_scalar:
                    self.counts["shortcut"] += 1
                    return MpcResult(None, None, _OPTIMAL, True, time.perf_counter() - t0, 0, None, None,
                                     ("rollout", self, w, *src_tail), cost_terms)
        if not math.isfinite(f.dot(f)):
            return self._failed(QpStatus.NON_FINITE_INPUT, t0)
        linv, info = dtrtri(c, lower=1)
        if info != 0:
            return self._failed(QpStatus.SINGULAR_FACTOR, t0, f"re-linearised, dtrtri {info}")
        a_v = np.ascontiguousarray(linv.T)  # w = L^-T v
        f_v = linv.dot(f)
        self.counts["daqp"] += 1
        out = self._daqp("relin", lambda m: m.setup(self._eye_nu, f_v, a_v, self._f_hi, self._f_lo, self._sense0),
                         lambda m: m.update(A=a_v, f=f_v), t0, self._sense0)
        if isinstance(out, MpcResult):
            return out
        v, _, flag, info = out
        w = a_v.dot(v)
        return MpcResult(None, None, _OPTIMAL if flag == 1 else _SOFT_OPTIMAL, True,
                         time.perf_counter() - t0, info["iterations"], None, None, ("rollout", self, w, *src_tail),
                         cost_terms)

    def _input_rate_blocks(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(P_z (7 x 17), P_w (7 x 4N)): ``[u_0; rates_{k+1}] = P_z z + P_w w`` (no disturbance term)."""
        key = -1 - k
        blk = self._rate_rows.get(key)
        if blk is None:
            _, rz_nd, rs = self._rate_blocks(k)
            pz = np.zeros((7, rz_nd.shape[1]))
            pz[4:] = rz_nd
            pw = np.zeros((7, rs.shape[1]))
            pw[:4, :N_INPUTS] = self.M
            pw[4:] = rs
            blk = (pz, pw)
            self._rate_rows[key] = blk
        return blk

    def _rate_blocks(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows of [T 0 Sd sc] (with and without the Sd columns) and of S for the rates of x_{k+1}."""
        blk = self._rate_rows.get(k)
        if blk is None:
            rows = slice(k * N_STATES + 5, k * N_STATES + 8)
            rz = np.ascontiguousarray(self._state_z[rows])
            rz_nd = rz.copy()
            rz_nd[:, 12:16] = 0.0
            blk = (rz, rz_nd, np.ascontiguousarray(self._fixed["S"][rows]))
            self._rate_rows[k] = blk
        return blk

    def _failed(self, status: QpStatus, t0: float, detail: str = "", iterations: int | None = None) -> MpcResult:
        nan_plan = np.full((self.horizon, N_INPUTS), np.nan)
        return MpcResult(plan=nan_plan, states=np.full((self.horizon, N_STATES), np.nan), status=status, ok=False,
                         solve_time_s=time.perf_counter() - t0, iterations=iterations, detail=detail)

    # ----- reference quantities for tests and the benchmark ---------------------------------------
    def unconstrained_gain(self) -> tuple[np.ndarray, np.ndarray]:
        """Closed form of the unconstrained fixed-model QP: ``U* = -H^-1 f = K [x; r; d; 1]``.

        Returns ``(K_first (4 x 17), K_all (4N x 17))`` in wrench space for the held-reference stack
        ``[x (8); r (4); d (4); 1]``: the floor of any constrained solver (one matrix-vector product).
        """
        h = self._fixed["H"]
        k_w = -np.linalg.solve(h, self._g_stack)
        k_u = self._mb @ k_w
        return k_u[:N_INPUTS], k_u


def limit_blas_threads(n_threads: int = 1) -> int:
    """Limit every BLAS loaded in this process (numpy's and scipy's OpenBLAS) to ``n_threads``; returns how many.

    The MPC's matrices are small (<= 160 x 80): multi-threaded OpenBLAS only adds hand-off and spinning
    cost, which on a 2-core machine made the re-linearised step 10x slower. Process-wide
    (``threadpoolctl.threadpool_limits``, not undone); called by the MPC controllers and the benchmark,
    equivalent to ``OPENBLAS_NUM_THREADS=1`` set before start-up.
    """
    from threadpoolctl import ThreadpoolController

    blas = ThreadpoolController().select(user_api="blas")
    blas.limit(limits=n_threads)
    return len(blas.lib_controllers)
