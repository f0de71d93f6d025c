"""Condensing of the MPC's prediction (paper Algorithm 1 lines 7-29): dense and block-Toeplitz.

Over ``N`` steps of the absolute affine model ``x[k+1] = A x[k] + B u[k] + Dd d + o``::

    X = [x_1; ...; x_N] = Tbar x_0 + Sbar U + Sdbar d + sbar
    Tbar = [A; A^2; ...; A^N]        (8N x 8)
    Sbar[i, j] = A^(i-j) B, i >= j   (8N x 4N, block lower triangular)
    Sdbar[i]  = sum_{k<=i} A^(i-k) Dd rho^k   (8N x 4: step k's disturbance is d rho^k)
    sbar[i]   = sum_{k<i} A^k o      (8N)

``rho`` (``d_decay``) is the disturbance estimate's decay per prediction step (Algorithm 2's detector decays
it per control cycle, :mod:`.disturbance`); ``rho = 1`` holds it over the horizon.

:func:`dense_qp_terms` forms the QP's Hessian and linear-term matrices from these (any reference, optional
terminal weight); :func:`_nb_condense` forms ``H`` and ``f`` for one held reference directly from the
block-Toeplitz structure of the output rows (compiled, O(N^2) 4x4 products; the re-linearised fast path).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ..model.linear import C_OUTPUT, N_OUTPUTS, N_STATES

#: States the disturbance term acts on (Algorithm 2: z-rate and body rates): z_dot, p, q, r.
DISTURBANCE_STATES = (4, 5, 6, 7)
def disturbance_matrix() -> np.ndarray:
    """``E (8x4)``: unit columns on z_dot, p, q, r; Algorithm 2's ``Dd = Dvalue * E``."""
    e = np.zeros((N_STATES, len(DISTURBANCE_STATES)))
    for j, i in enumerate(DISTURBANCE_STATES):
        e[i, j] = 1.0
    return e


@dataclass(frozen=True)
class PredictionMatrices:
    """Condensed prediction ``X = Tbar x0 + Sbar U + Sdbar d + sbar`` (see module docstring)."""

    Tbar: np.ndarray  # (8N, 8)
    Sbar: np.ndarray  # (8N, 4N)
    Sdbar: np.ndarray  # (8N, 4)
    sbar: np.ndarray  # (8N,)


def prediction_matrices(a: np.ndarray, b: np.ndarray, dd: np.ndarray, offset: np.ndarray,
                        horizon: int, d_decay: float = 1.0) -> PredictionMatrices:
    """Build Tbar, Sbar, Sdbar, sbar for ``x[k+1] = A x[k] + B u[k] + Dd d d_decay**k + offset`` over ``horizon``
    steps."""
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
    sd = np.empty((big_n, n, dd.shape[1]))
    sd[0] = dd
    for k in range(1, big_n):  # Sd_k = A Sd_(k-1) + rho^k Dd
        sd[k] = a @ sd[k - 1] + d_decay ** k * dd
    sdbar = sd.reshape(big_n * n, dd.shape[1])
    s_off = (psum @ offset).reshape(big_n * n)
    return PredictionMatrices(Tbar=tbar, Sbar=sbar, Sdbar=sdbar, sbar=s_off)


def dense_qp_terms(a: np.ndarray, b_w: np.ndarray, e: np.ndarray, offset: np.ndarray, horizon: int,
                   w_stack: np.ndarray, rw_blk: np.ndarray, ur_term: np.ndarray,
                   p_terminal: np.ndarray | None = None, d_decay: float = 1.0) -> dict[str, np.ndarray]:
    """Hessian and linear-term matrices of the condensed QP in rotor-thrust space.

    ``b_w = B M`` (rotor thrusts in), ``e`` the disturbance input matrix, ``w_stack (4N,)`` the output weights
    of every stage (the last stage zero when ``p_terminal`` weights x_N instead), ``rw_blk = I kron M'RM``,
    ``ur_term = M'R u_r``. Stage costs act on the outputs only (``Q = C' W C``), so they are formed from the
    output rows ``Sy = (I_N kron C) Sbar``; the optional terminal weight P acts on the full x_N.
    ``f = Fx x + Fr r (or Fr_held r) + Fd d + f0``; ``S, T, Sd, sc`` the prediction matrices (``d_decay`` as in
    :func:`prediction_matrices`); ``P`` as given.
    """
    big_n, n, ny = horizon, N_STATES, N_OUTPUTS
    pm = prediction_matrices(a, b_w, e, offset, big_n, d_decay)
    s = pm.Sbar  # (8N, 4N) in rotor-thrust space
    nu = s.shape[1]
    rows = (np.arange(big_n)[:, None] * N_STATES + np.arange(N_OUTPUTS)[None, :]).ravel()
    sy, ty, sdy, scy = s[rows], pm.Tbar[rows], pm.Sdbar[rows], pm.sbar[rows]
    wt = w_stack
    wsy = wt[:, None] * sy  # Qbar Sbar on the output rows
    h = sy.T @ wsy + rw_blk
    fx = wsy.T @ ty
    fd = wsy.T @ sdy
    fc = wsy.T @ scy
    fr = -wsy.T  # (4N, 4N): Sbar' Kbar' / 2 (Algorithm 1 line 6 and 29)
    if p_terminal is not None:
        p = p_terminal
        sn, tn = s[-n:], pm.Tbar[-n:]
        psn = p @ sn
        h += sn.T @ psn
        fx += psn.T @ tn
        fd += psn.T @ pm.Sdbar[-n:]
        fc += psn.T @ pm.sbar[-n:]
        fr[:, -ny:] -= psn.T @ C_OUTPUT.T
    h = h + h.T  # H = 2 (Sbar' Qbar Sbar + Rbar) (line 26), symmetrised
    ur_stack = np.tile(ur_term, big_n)
    return {
        "H": h,
        "Fx": 2.0 * fx,  # line 27
        "Fr": 2.0 * fr,  # Sbar' Kbar' rbar (line 29)
        "Fr_held": 2.0 * fr.reshape(nu, big_n, ny).sum(axis=1),
        "Fd": 2.0 * fd,  # line 28
        "f0": 2.0 * fc - 2.0 * ur_stack,
        "S": s, "T": pm.Tbar, "Sd": pm.Sdbar, "sc": pm.sbar, "P": p_terminal,
    }


@numba.njit(cache=True)
def _nb_condense(a: np.ndarray, bw: np.ndarray, offset: np.ndarray, dvec: np.ndarray, x: np.ndarray,
                 ref: np.ndarray, wq: np.ndarray, rw: np.ndarray, ur_term: np.ndarray, horizon: int,
                 h: np.ndarray, f: np.ndarray, d_decay: float) -> None:
    """Re-linearised QP data for a held reference, stage costs on the outputs only (no terminal cost).

    With ``G_k = C A^k Bw`` (4x4, C = [I4 0]) the output rows of Sbar are block Toeplitz,
    ``Sy[k, j] = G_(k-j)`` (k >= j), so ``H = 2 (Sy' W Sy + Rw)`` has blocks (i >= j)
    ``H_ij = 2 sum_{l=0}^{N-1-i} G_l' W G_(l+i-j) (+ 2 Rw on the diagonal)``: cumulative sums over l, O(N^2)
    4x4 products instead of the O(N^3) dense product. ``f = 2 Sy' W (y_free - r) - 2 (I kron M'R) u_r``
    with ``y_free`` the outputs of the free response ``x[k+1] = A x[k] + dvec d_decay**k + offset`` from x.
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
    dk = 1.0
    for k in range(big_n):
        for i in range(n):
            s = offset[i] + dvec[i] * dk
            for l in range(n):
                s += a[i, l] * xf[l]
            xn[i] = s
        xf[:] = xn
        dk *= d_decay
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
