"""Condensed constrained linear MPC (paper Algorithm 1) solved by DAQP (dense dual active set).

Prediction (Algorithm 1 lines 7-22) over ``N`` steps of ``dt`` with the absolute affine model
``x[k+1] = A x[k] + B u[k] + Dd d + o`` (``o`` = the model's ``offset``, gravity at hover; ``Dd d`` the
disturbance term of Algorithm 2)::

    X = [x_1; ...; x_N] = Tbar x_0 + Sbar U + Sdbar d + sbar
    Tbar = [A; A^2; ...; A^N]        (8N x 8)
    Sbar[i, j] = A^(i-j) B, i >= j   (8N x 4N, block lower triangular)
    Sdbar[i]  = sum_{k<i} A^k Dd     (8N x 4: the same disturbance in every step)
    sbar[i]   = sum_{k<i} A^k o      (8N)

Cost (Algorithm 1 lines 4-6, 26-29; ``Q = C' Wq' Wq C``, ``R = Wr' Wr``, radians, squared as written)::

    J = sum_{k=1}^{N} (x_k - x_ref,k)' Q (x_k - x_ref,k) + sum_{k=0}^{N-1} (u_k - u_r)' R (u_k - u_r)

with ``x_ref,k = C' r_k`` (so ``x' Q x_ref = x' C' W r``: the paper's ``K = -2 (Wq' Wq) C`` term) and
``u_r`` the input reference (hover thrust m g, zero torques). With ``terminal_cost`` the last stage weight
``Q`` is replaced by the DARE solution ``P`` of (A, B, Q, R), which makes the unconstrained first move
the infinite-horizon discrete LQR feedback.

Constraints: per-rotor thrust ``rotor_thrust_min_n <= F_i <= rotor_thrust_max_n`` (DESIGN.md reading of
Table II). ``u_k = M F_k`` (mixer, eq. 7) is invertible, so the QP is posed in the rotor thrusts
``F = [F_0; ...; F_{N-1}]`` (4N): the rotor limits become simple bounds, which DAQP handles without
forming constraint rows. ``u = M F`` is the same QP (a change of variables); the plan is returned as
wrenches ``u``. Optional angle (|phi|, |theta|) and body-rate (|p|, |q|, |r|) bounds on x_1..x_N are
soft constraints (DAQP ``sense = 8``: exact when feasible, minimally violated otherwise, so a
disturbance that pushes the state outside them never makes the QP infeasible).

Fixed model: H is constant; DAQP is set up (Cholesky factor) once and each solve only updates the
linear term ``f`` (one matrix-vector product ``[Fx Fr Fd f0] [x; r; d; 1]``) and warm-starts from the
previous active set; in the controller the whole fixed-model step (detector, delay prediction, the
unconstrained check, Tm, command) is one compiled call (``mpc_pid._nb_outer_step`` on
``fixed_step_terms``, then ``finish_fixed_step``). Re-linearised model: H and f are rebuilt from the given
model every cycle by a compiled kernel that uses the block-Toeplitz structure of the output rows
(``_nb_condense``), factored by LAPACK; see ``_solve_relin_fast``.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import numba
import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.linalg.lapack import dpotrf, dpotrs, dtrtri

from ..errors import ConfigError
from ..model.linear import C_OUTPUT, N_INPUTS, N_OUTPUTS, N_STATES, DiscreteModel, hover_model, zoh
from ..model.mixer import mixer_matrix
from ..params import Params
from ..solver_build import daqp  # refuses a DAQP build this CPU cannot run (SIGILL)
from .delay import _NO_PIECES, _nb_propagate

#: States the disturbance term acts on (Algorithm 2: z-rate and body rates): z_dot, p, q, r.
DISTURBANCE_STATES = (4, 5, 6, 7)
_ANGLE_STATES = (1, 2)
_RATE_STATES = (5, 6, 7)

#: DAQP exit flags accepted as a solution: 1 optimal, 2 optimal with soft constraints violated.
_DAQP_OK = (1, 2)
_DAQP_STATUS = {1: "optimal", 2: "soft-optimal", -1: "infeasible", -2: "cycling", -3: "unbounded",
                -4: "iteration-limit", -5: "nonconvex", -6: "overdetermined-initial-set", -7: "time-limit"}


def disturbance_matrix() -> np.ndarray:
    """``E (8x4)``: unit columns on z_dot, p, q, r; Algorithm 2's ``Dd = Dvalue * E``."""
    e = np.zeros((N_STATES, len(DISTURBANCE_STATES)))
    for j, i in enumerate(DISTURBANCE_STATES):
        e[i, j] = 1.0
    return e


# ----- compiled kernels (numba): the per-cycle arithmetic without numpy's per-call overhead ---------------
@numba.njit(cache=True)
def _nb_shortcut(k: np.ndarray, x: np.ndarray, ref: np.ndarray, d: np.ndarray, lo: float, hi: float,
                 z: np.ndarray, w: np.ndarray) -> bool:
    """``z = [x; ref; d; 1]``, ``w = K z`` (the unconstrained minimiser); True if ``lo <= w <= hi``.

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
                            w: np.ndarray, mix: np.ndarray, k: int, out: np.ndarray) -> None:
    """``out = [M w_0 (4); rates of x_(k+1) (3)]`` for ``x+ = A x + Bw w_j + off + dvec`` minus the rates of the
    disturbance-only response ``x+ = A x + dvec`` from 0 (Tm excludes the disturbance term), shape (7,)."""
    n = x0.shape[0]
    xf = x0.copy()
    xd = np.zeros(n)
    nf = np.empty(n)
    nd = np.empty(n)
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
            nf[i] = s + (u + off[i] + dvec[i])
            nd[i] = sd + dvec[i]
        xf[:] = nf
        xd[:] = nd
    for i in range(4):
        s = 0.0
        for q in range(4):
            s += mix[i, q] * w[q]
        out[i] = s
    for i in range(3):
        out[4 + i] = xf[5 + i] - xd[5 + i]


@numba.njit(cache=True)
def _nb_condense(a: np.ndarray, bw: np.ndarray, offset: np.ndarray, dvec: np.ndarray, x: np.ndarray,
                 ref: np.ndarray, wq: np.ndarray, rw: np.ndarray, ur_term: np.ndarray, horizon: int,
                 h: np.ndarray, f: np.ndarray) -> None:
    """Re-linearised QP data for a held reference, stage costs on the outputs only (no terminal cost).

    With ``G_k = C A^k Bw`` (4x4, C = [I4 0]) the output rows of Sbar are block Toeplitz,
    ``Sy[k, j] = G_(k-j)`` (k >= j), so ``H = 2 (Sy' W Sy + Rw)`` has blocks (i >= j)
    ``H_ij = 2 sum_{l=0}^{N-1-i} G_l' W G_(l+i-j) (+ 2 Rw on the diagonal)``: cumulative sums over l, O(N^2)
    4x4 products instead of the O(N^3) dense product. ``f = 2 Sy' W (y_free - r) - 2 (I kron M'R) u_r``
    with ``y_free`` the outputs of the free response ``x+ = A x + dvec + offset`` from x.
    Fills ``h (4N x 4N)`` and ``f (4N,)``.
    """
    n = a.shape[0]
    big_n = horizon
    g = np.zeros((big_n, 4, 4))  # G_k
    cp = np.zeros((4, n))  # C A^k
    for i in range(4):
        cp[i, i] = 1.0
    tmp = np.zeros((4, n))
    for k in range(big_n):
        for i in range(4):
            for j in range(4):
                s = 0.0
                for l in range(n):
                    s += cp[i, l] * bw[l, j]
                g[k, i, j] = s
        for i in range(4):
            for j in range(n):
                s = 0.0
                for l in range(n):
                    s += cp[i, l] * a[l, j]
                tmp[i, j] = s
        cp[:, :] = tmp
    # free response error e_k = y_(k+1) - r, k = 0..N-1
    e = np.zeros((big_n, 4))
    xf = x.copy()
    xn = np.empty(n)
    for k in range(big_n):
        for i in range(n):
            s = offset[i] + dvec[i]
            for l in range(n):
                s += a[i, l] * xf[l]
            xn[i] = s
        xf[:] = xn
        for i in range(4):
            e[k, i] = wq[i] * (xf[i] - ref[i])  # W e_k (W diagonal)
    # f_j = 2 sum_{k >= j} G_(k-j)' W e_k - 2 ur_term
    for j in range(big_n):
        for b in range(4):
            s = 0.0
            for k in range(j, big_n):
                for i in range(4):
                    s += g[k - j, i, b] * e[k, i]
            f[4 * j + b] = 2.0 * s - 2.0 * ur_term[b]
    # H blocks via cumulative sums P_d(m) = sum_{l<=m} G_l' W G_(l+d)
    acc = np.zeros((4, 4))
    for d in range(big_n):
        acc[:, :] = 0.0
        for m in range(big_n - d):
            for p in range(4):
                for q in range(4):
                    s = 0.0
                    for i in range(4):
                        s += g[m, i, p] * wq[i] * g[m + d, i, q]
                    acc[p, q] += s
            ii = big_n - 1 - m  # block row i with N-1-i = m
            jj = ii - d
            for p in range(4):
                for q in range(4):
                    v = 2.0 * acc[p, q]
                    if d == 0:
                        v += 2.0 * rw[p, q]
                    h[4 * ii + p, 4 * jj + q] = v
                    h[4 * jj + q, 4 * ii + p] = v


@numba.njit(cache=True)
def _nb_fixed_step(pieces: np.ndarray, x: np.ndarray, ubuf: np.ndarray, row0: int, k: np.ndarray, ref: np.ndarray,
                   d: np.ndarray, lo: float, hi: float, pz: np.ndarray, pw: np.ndarray, x0: np.ndarray,
                   z: np.ndarray, w: np.ndarray, ur: np.ndarray) -> int:
    """One fixed-model step without the QP solver: ``x0`` = x propagated through the delay pieces
    (:func:`.delay._nb_propagate`), then :func:`_nb_shortcut` from x0 and, if the unconstrained minimiser is
    inside the rotor bounds, Tm's products :func:`_nb_input_rates` into ``ur``. Returns 0 (bounds violated
    or non-finite: the QP solver is needed), 1 (``w`` optimal, ``ur`` finite), 2 (``w`` optimal, ``ur`` not
    finite)."""
    _nb_propagate(pieces, x, ubuf, row0, x0)
    if not _nb_shortcut(k, x0, ref, d, lo, hi, z, w):
        return 0
    _nb_input_rates(pz, pw, z, w, ur)
    s = 0.0
    for i in range(ur.shape[0]):
        s += ur[i] * ur[i]
    return 1 if math.isfinite(s) else 2


_WARM = [False]


def _warm_up_kernels() -> None:
    """Compile (or load from numba's cache) every kernel once, so no control cycle pays for it."""
    if _WARM[0]:
        return
    n, nu = N_STATES, 4 * 2
    z, w, out = np.zeros(17), np.zeros(nu), np.empty(7)
    _nb_shortcut(np.zeros((nu, 17)), np.zeros(n), np.zeros(4), np.zeros(4), 0.0, 1.0, z, w)
    _nb_input_rates(np.zeros((7, 17)), np.zeros((7, nu)), z, w, out)
    a, bw = np.eye(n), np.zeros((n, 4))
    _nb_rollout_input_rates(a, bw, np.zeros(n), np.zeros(n), np.zeros(n), w, np.eye(4), 0, out)
    _nb_condense(a, bw, np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(4), np.ones(4), np.eye(4), np.zeros(4), 2,
                 np.empty((nu, nu)), np.empty(nu))
    zoh(np.zeros((n, n)), np.zeros((n, 4)), 0.01, np.zeros(n))  # the compiled expm behind every ZOH
    _nb_fixed_step(_NO_PIECES, np.zeros(n), np.zeros((1, 4)), 0, np.zeros((nu, 17)), np.zeros(4), np.zeros(4), 0.0, 1.0,
                   np.zeros((7, 17)), np.zeros((7, nu)), np.empty(n), z, w, out)
    _WARM[0] = True


@dataclass(frozen=True)
class PredictionMatrices:
    """Condensed prediction ``X = Tbar x0 + Sbar U + Sdbar d + sbar`` (see module docstring)."""

    Tbar: np.ndarray  # (8N, 8)
    Sbar: np.ndarray  # (8N, 4N)
    Sdbar: np.ndarray  # (8N, 4)
    sbar: np.ndarray  # (8N,)


def prediction_matrices(a: np.ndarray, b: np.ndarray, dd: np.ndarray, offset: np.ndarray,
                        horizon: int) -> PredictionMatrices:
    """Build Tbar, Sbar, Sdbar, sbar for ``x+ = A x + B u + Dd d + offset`` over ``horizon`` steps."""
    n, m = b.shape
    big_n = horizon
    powers = np.empty((big_n + 1, n, n))
    powers[0] = np.eye(n)
    for k in range(1, big_n + 1):
        powers[k] = a @ powers[k - 1]
    psum = np.cumsum(powers[:big_n], axis=0)  # psum[i] = sum_{k<=i} A^k
    tbar = powers[1:].reshape(big_n * n, n)
    ab = np.concatenate([powers[:big_n] @ b, np.zeros((1, n, m))], axis=0)  # ab[k] = A^k B, ab[N] = 0
    idx = np.arange(big_n)[:, None] - np.arange(big_n)[None, :]
    idx = np.where(idx >= 0, idx, big_n)
    sbar = ab[idx].transpose(0, 2, 1, 3).reshape(big_n * n, big_n * m)
    sdbar = (psum @ dd).reshape(big_n * n, dd.shape[1])
    s_off = (psum @ offset).reshape(big_n * n)
    return PredictionMatrices(Tbar=tbar, Sbar=sbar, Sdbar=sdbar, sbar=s_off)


class MpcResult:
    """One MPC solve: the whole plan, the predicted states, status and timing.

    ``plan (N, 4)``: wrenches [thrust N, tau_x, tau_y, tau_z N m] for steps 0..N-1; ``states (N, 8)``:
    predicted x_1..x_N; ``disturbance_states (N, 8)``: the part of ``states`` due to the disturbance
    term alone (``Sdbar d``). From the fast fixed-model path these are formed on first access only.
    """

    __slots__ = ("_plan", "_states", "_dstates", "_src", "status", "ok", "solve_time_s", "iterations", "cost")

    def __init__(self, plan: np.ndarray | None, states: np.ndarray | None, status: str, ok: bool,
                 solve_time_s: float, iterations: int | None, cost: float | None = None,
                 disturbance_states: np.ndarray | None = None, source: tuple | None = None) -> None:
        self._plan, self._states, self._dstates, self._src = plan, states, disturbance_states, source
        self.status, self.ok, self.solve_time_s, self.iterations, self.cost = (status, ok, solve_time_s,
                                                                            iterations, cost)

    # Sources of the lazily formed quantities:
    #   ("fixed", mpc, w, z): fixed model, states = [T 0 Sd sc] z + S w
    #   ("rollout", mpc, w, A, Bw, offset, dvec, x0): a re-linearised model, states by rolling out
    def _rollout(self, steps: int, with_input: bool = True) -> np.ndarray:
        _, _, w, a, bw, off, dvec, x0 = self._src
        x = x0.copy() if with_input else np.zeros_like(x0)
        out = np.empty((steps, N_STATES))
        for k in range(steps):
            x = a.dot(x) + (bw.dot(w[4 * k:4 * k + 4]) + off + dvec if with_input else dvec)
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
            _nb_rollout_input_rates(a, bw, off, dvec, x0, w, mpc.M, k, out)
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
    """

    def __init__(self, params: Params, model: DiscreteModel | None = None, *, horizon: int | None = None,
                 terminal_cost: bool | None = None, angle_limit_rad: float | None = None,
                 rate_limit_rad_s: float | None = None, rotor_constraints: bool = True) -> None:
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
        self._out_rows = (np.arange(self.horizon)[:, None] * N_STATES + np.arange(N_OUTPUTS)[None, :]).ravel()
        self._w_stack = np.tile(np.diag(self.W), self.horizon)
        if self.terminal_cost:
            self._w_stack[-N_OUTPUTS:] = 0.0  # the last stage is weighted by P instead
        self._rw_blk = np.kron(np.eye(self.horizon), self.M.T @ self.R @ self.M)
        self.iter_limit = 1000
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
        """Tbar, Sbar, Sdbar (for ``Dd = E``, unit disturbance gain) and sbar of ``model`` (u-space)."""
        model = self.model if model is None else model
        return prediction_matrices(model.A, model.B, self.E, model.offset, self.horizon)

    def _qp_terms(self, model: DiscreteModel, u_ref: np.ndarray) -> dict[str, np.ndarray]:
        """Hessian and linear-term matrices in rotor-thrust space for ``model``.

        Stage costs act on the outputs only (``Q = C' W C``), so they are formed from the output rows
        ``Sy = (I_N kron C) Sbar``; the optional terminal weight P acts on the full x_N.
        """
        big_n, n, ny = self.horizon, N_STATES, N_OUTPUTS
        pm = prediction_matrices(model.A, model.B @ self.M, self.E, model.offset, big_n)
        s = pm.Sbar  # (8N, 4N) in rotor-thrust space
        nu = s.shape[1]
        rows = self._out_rows
        sy, ty, sdy, scy = s[rows], pm.Tbar[rows], pm.Sdbar[rows], pm.sbar[rows]
        wt = self._w_stack
        wsy = wt[:, None] * sy  # Qbar Sbar on the output rows
        h = sy.T @ wsy + self._rw_blk
        fx = wsy.T @ ty
        fd = wsy.T @ sdy
        fc = wsy.T @ scy
        fr = -wsy.T  # (4N, 4N): Sbar' Kbar' / 2 (Algorithm 1 line 6 and 29)
        if self.terminal_cost:
            p = self.terminal_weight(model)
            sn, tn = s[-n:], pm.Tbar[-n:]
            psn = p @ sn
            h += sn.T @ psn
            fx += psn.T @ tn
            fd += psn.T @ pm.Sdbar[-n:]
            fc += psn.T @ pm.sbar[-n:]
            fr[:, -ny:] -= psn.T @ C_OUTPUT.T
        h = h + h.T  # H = 2 (Sbar' Qbar Sbar + Rbar) (line 26), symmetrised
        ur_stack = np.tile(self.M.T @ self.R @ u_ref, big_n)
        return {
            "H": h,
            "Fx": 2.0 * fx,  # line 27
            "Fr": 2.0 * fr,  # Sbar' Kbar' rbar (line 29)
            "Fr_held": 2.0 * fr.reshape(nu, big_n, ny).sum(axis=1),
            "Fd": 2.0 * fd,  # line 28
            "f0": 2.0 * fc - 2.0 * ur_stack,
            "S": s, "T": pm.Tbar, "Sd": pm.Sdbar, "sc": pm.sbar,
        }

    def reset(self) -> None:
        """Drop the solvers' warm starts: each one's next solve starts from an empty working set. The solvers
        and their factorisations are kept (the fixed model's Hessian is factored once, not per reset)."""
        self._cold = set(self._solvers)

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
        self._lo_scalar = float(self._f_lo.min())
        self._hi_scalar = float(self._f_hi.max())
        self._rate_rows: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._mrm = np.ascontiguousarray(self.M.T @ self.R)  # u_r -> M'R u_r (each block of the f0 term)
        self._wq_diag = np.ascontiguousarray(np.diag(self.W))
        self._rw_small = np.ascontiguousarray(self.M.T @ self.R @ self.M)
        self._nu = N_INPUTS * self.horizon
        self._solvers: dict[str, daqp.Model] = {}
        self._cold: set[str] = set()  # solvers whose next solve starts from an empty working set (reset)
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
              model: DiscreteModel | None = None, u_ref: np.ndarray | None = None) -> MpcResult:
        """Solve the QP from state ``x (8,)`` for ``reference`` ((4,) held, or (N, 4): r_1..r_N).

        ``disturbance (4,)``: Algorithm 2's ``Dd d`` per prediction step on [z_dot, p, q, r] (already
        scaled by Dvalue). ``model``: a re-linearised model (else the fixed one); ``u_ref``: input
        reference (default hover thrust m g, zero torques). Never raises on solver trouble: ``ok`` is
        False and ``status`` says why.
        """
        t0 = time.perf_counter()
        if (model is None and u_ref is None and self._fast and type(x) is np.ndarray and x.shape == (N_STATES,)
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
            return self._failed("non-finite input", t0)
        relin = model is not None or (u_ref is not None and not np.array_equal(u_ref, self.u_ref))
        if (relin and held and not self.terminal_cost and self._state_rows[0].size == 0 and x.shape == (N_STATES,)
                and dist.shape == (len(DISTURBANCE_STATES),)):
            return self._solve_relin_fast(self.model if model is None else model,
                                          self.u_ref if u_ref is None else np.asarray(u_ref, float), x, ref, dist, t0)
        if relin:
            t = self._qp_terms(self.model if model is None else model,
                               self.u_ref if u_ref is None else np.asarray(u_ref, float))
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
        w, fval, flag, info = out
        plan = (w.reshape(self.horizon, N_INPUTS)) @ self.M.T
        dstates = t["Sd"] @ dist
        states = (t["T"] @ x + t["S"] @ w + dstates + t["sc"]).reshape(self.horizon, N_STATES)
        return MpcResult(plan=plan, states=states, status=_DAQP_STATUS.get(flag, str(flag)), ok=True,
                         solve_time_s=time.perf_counter() - t0, iterations=int(info["iterations"]),
                         cost=float(fval), disturbance_states=dstates.reshape(self.horizon, N_STATES))

    def _daqp(self, key: str, setup, update, t0: float, sense0: np.ndarray):
        """Solve with the persistent DAQP model ``key``: ``setup(model)`` on first use (then warm-started by
        ``update(model)`` every later cycle; after :meth:`reset` its working set is emptied once by the
        constraint types ``sense0`` it was set up with). Returns ``(x, fval, flag, info)``, or a failed
        MpcResult; a model that failed is dropped so that the next cycle starts cold."""
        solver = self._solvers.get(key)
        try:
            if solver is None:
                solver = daqp.Model()
                flag, _ = setup(solver)
                if flag < 0:
                    return self._failed(f"solver setup failed ({flag})", t0)
                solver.settings = {"iter_limit": self.iter_limit}
                self._solvers[key] = solver
            else:
                update(solver)
                if key in self._cold:
                    solver.update(sense=sense0)
                    self._cold.discard(key)
            x, fval, flag, info = solver.solve()
        except Exception as exc:  # noqa: BLE001 - any solver exception becomes a failed result
            self._solvers.pop(key, None)
            return self._failed(f"solver exception: {exc}", t0)
        x = np.asarray(x)
        if flag not in _DAQP_OK or not math.isfinite(x.dot(x)):
            self._solvers.pop(key, None)
            return self._failed(f"solver status {_DAQP_STATUS.get(flag, flag)}", t0,
                                iterations=int(info.get("iterations", 0)))
        return x, fval, flag, info

    def _solve_fast(self, x: np.ndarray, ref: np.ndarray, dist: np.ndarray | None, t0: float) -> MpcResult:
        """Fixed model, held reference, rotor bounds only: one product for f, then DAQP's update/solve."""
        z = np.empty(17)
        w = np.empty(self._nu)
        # z = [x; r; d; 1], w = K z: the exact unconstrained minimiser -H^-1 f; inside the rotor bounds it is
        # the optimum of the convex QP (the first step of any active-set method). A NaN/inf anywhere in z
        # reaches every element of w, so passing both bounds also certifies finite input.
        if (_nb_shortcut(self._k_stack, x, ref, self._zero_d if dist is None else dist, self._lo_scalar,
                         self._hi_scalar, z, w) and self.unconstrained_shortcut):
            self.counts["shortcut"] += 1
            return MpcResult(None, None, "optimal", True, time.perf_counter() - t0, 0, None, None,
                             ("fixed", self, w, z))
        return self._solve_fixed_daqp(z, t0)

    def _solve_fixed_daqp(self, z: np.ndarray, t0: float) -> MpcResult:
        """DAQP on the fixed-model QP for ``z = [x; r; d; 1]`` (f = G z), warm-started from its last solve."""
        if not math.isfinite(z.dot(z)):
            return self._failed("non-finite input", t0)
        f = self._g_stack.dot(z)
        self.counts["daqp"] += 1
        out = self._daqp("fixed",
                         lambda m: m.setup(self._fixed["H"], f, self._a_empty, self._f_hi, self._f_lo, self._sense0),
                         lambda m: m.update(f=f), t0, self._sense0)
        if isinstance(out, MpcResult):
            return out
        w, fval, flag, info = out
        return MpcResult(None, None, "optimal" if flag == 1 else "soft-optimal", True, time.perf_counter() - t0,
                         info["iterations"], fval, None, ("fixed", self, w, z))

    def fixed_step_terms(self, k: int) -> tuple[np.ndarray, float, float, np.ndarray, np.ndarray]:
        """``(K, lo, hi, P_z, P_w)``: the constant inputs of ``_nb_fixed_step`` (delay propagation, the
        unconstrained shortcut of :meth:`solve` and :meth:`MpcResult.input_and_rates` ``(k)`` in one compiled
        pass), for the controller's fused kernel."""
        pz, pw = self._input_rate_blocks(k)
        return self._k_stack, self._lo_scalar, self._hi_scalar, pz, pw

    def finish_fixed_step(self, flag: int, z: np.ndarray, w: np.ndarray, t0: float) -> MpcResult:
        """The result of a ``_nb_fixed_step`` call that returned ``flag`` for ``z = [x0; r; d; 1]``: the
        unconstrained minimiser ``w`` (flag 1 or 2 with the shortcut on), else DAQP's solve."""
        if flag == 0 or not self.unconstrained_shortcut:
            return self._solve_fixed_daqp(z, t0)
        self.counts["shortcut"] += 1
        return MpcResult(None, None, "optimal", True, time.perf_counter() - t0, 0, None, None, ("fixed", self, w, z))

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
                     self.horizon, h, f)
        src_tail = (a, bw, offset, dvec, x)
        # H = L L' (LAPACK). Unconstrained minimiser first; if it violates a bound, DAQP solves the QP in
        # v = L' w, where the Hessian is the identity (set up once, never refactored) and the rotor bounds
        # become the general constraints lo <= L^-T v <= hi: only A and f change per cycle, which saves
        # DAQP's O(n^3) refactorisation of a new H (the same QP, tested against CVXPY).
        c, info = dpotrf(h, lower=1, clean=1, overwrite_a=0)
        if info != 0:
            return self._failed(f"re-linearised Hessian not positive definite (dpotrf {info})", t0)
        if self.unconstrained_shortcut:
            w, info = dpotrs(c, f, lower=1)
            if info == 0:
                w = -w
                if w.min() >= self._lo_scalar and w.max() <= self._hi_scalar:
                    self.counts["shortcut"] += 1
                    return MpcResult(None, None, "optimal", True, time.perf_counter() - t0, 0, None, None,
                                     ("rollout", self, w, *src_tail))
        if not math.isfinite(f.dot(f)):
            return self._failed("non-finite input", t0)
        linv, info = dtrtri(c, lower=1)
        if info != 0:
            return self._failed(f"re-linearised Hessian factor singular (dtrtri {info})", t0)
        a_v = np.ascontiguousarray(linv.T)  # w = L^-T v
        f_v = linv.dot(f)
        self.counts["daqp"] += 1
        out = self._daqp("relin", lambda m: m.setup(self._eye_nu, f_v, a_v, self._f_hi, self._f_lo, self._sense0),
                         lambda m: m.update(A=a_v, f=f_v), t0, self._sense0)
        if isinstance(out, MpcResult):
            return out
        v, fval, flag, info = out
        w = a_v.dot(v)
        return MpcResult(None, None, "optimal" if flag == 1 else "soft-optimal", True, time.perf_counter() - t0,
                         info["iterations"], fval, None, ("rollout", self, w, *src_tail))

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

    def _failed(self, why: str, t0: float, iterations: int | None = None) -> MpcResult:
        nan_plan = np.full((self.horizon, N_INPUTS), np.nan)
        return MpcResult(plan=nan_plan, states=np.full((self.horizon, N_STATES), np.nan), status=why, ok=False,
                         solve_time_s=time.perf_counter() - t0, iterations=iterations)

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


def daqp_build(path: str | None = None) -> str:
    """``"x86-64-v3"`` when the DAQP extension was compiled with ``-march=x86-64-v3`` (``make`` rebuilds it so
    when the CPU has it; the flags are recorded in the binary by ``-frecord-gcc-switches``, see
    tools/build-daqp-for-host), else ``"generic"`` (PyPI's wheel); ``"unknown"`` if unreadable."""
    if path is None:
        path = daqp.__file__
    try:
        with open(path, "rb") as fh:
            return "x86-64-v3" if b"-march=x86-64-v3" in fh.read() else "generic"
    except OSError:
        return "unknown"


@functools.cache
def qp_solver_build() -> str:
    """``"daqp VERSION BUILD"``: the solver binary behind every MPC result (its build changes the last bits).
    Cached: it reads the extension's file, and a process cannot swap the extension it has loaded."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        ver = version("daqp")
    except PackageNotFoundError:
        ver = "?"
    return f"daqp {ver} {daqp_build()}"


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
