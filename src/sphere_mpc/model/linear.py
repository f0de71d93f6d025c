"""Reduced nonlinear model (paper eq. 14), its linearisation (eq. 15-18) and exact discretisation.

State ``x = [z, phi, theta, psi, z_dot, p, q, r]`` (m, rad, m/s, rad/s; body rates p, q, r),
input ``u = [thrust N, tau_x, tau_y, tau_z N m]``, output ``y = C x = [z, phi, theta, psi]``
(eq. 19 read as ``C = [I4 0]``, DESIGN.md).

Eq. 14 rows 6-8 as printed carry the gyroscopic coupling with the sign flipped against eq. 1 / Euler's
equation; the model here uses ``J w' = -w x (J w) + tau`` (DESIGN.md), i.e.
``p' = (tau_x + (J_y - J_z) q r) / J_x`` and cyclic. The model has no drag and no rotor gyroscopic term,
as eq. 14.

Linearisation convention (``DiscreteModel``): around a point ``(x_lin, u_lin)`` the continuous model is
``dx/dt ~ f(x_lin, u_lin) + A_c (x - x_lin) + B_c (u - u_lin)``; its exact zero-order-hold discretisation
over ``dt_s`` is, in deviations ``dx = x - x_lin``, ``du = u - u_lin``::

    dx[k+1] = A dx[k] + B du[k] + c,       c = (int_0^dt e^{A_c s} ds) f(x_lin, u_lin)

so ``c`` is zero at any equilibrium (hover). In absolute coordinates ``x[k+1] = A x[k] + B u[k] + offset``
with ``offset = x_lin + c - A x_lin - B u_lin`` (at hover this is gravity's effect on z over one step).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy.linalg import expm

from ..errors import ConfigError
from ..params import Params, VehicleParams

N_STATES = 8
N_INPUTS = 4
N_OUTPUTS = 4

#: Output selector C = [I4 0] (eq. 19 read as selecting z, phi, theta, psi).
C_OUTPUT = np.hstack([np.eye(N_OUTPUTS), np.zeros((N_OUTPUTS, N_STATES - N_OUTPUTS))])


def _vehicle(params: Params | VehicleParams) -> VehicleParams:
    return params.vehicle if isinstance(params, Params) else params


def hover_point(params: Params | VehicleParams, z_m: float = 0.0, yaw_rad: float = 0.0) -> tuple[np.ndarray,
                                                                                                   np.ndarray]:
    """Equilibrium ``(x (8,), u (4,))``: level, at rest, thrust m g."""
    v = _vehicle(params)
    x = np.zeros(N_STATES)
    x[0], x[3] = z_m, yaw_rad
    return x, np.array([v.hover_thrust_n, 0.0, 0.0, 0.0])


def dynamics(params: Params | VehicleParams, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Continuous reduced model ``dx/dt = f(x, u)`` (eq. 14 with the physical gyroscopic sign), shape (8,)."""
    return _eq14(params, x, u)[2]


def jacobians(params: Params | VehicleParams, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Analytic Jacobians ``(A_c = df/dx (8x8), B_c = df/du (8x4))`` of :func:`dynamics` (eq. 17-18)."""
    a_c, b_c, _ = _eq14(params, x, u)
    return a_c, b_c


def _eq14(params: Params | VehicleParams, x: np.ndarray, u: np.ndarray, lift_coupling: bool = True
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A_c, B_c, f)`` at ``(x, u)`` from the one compiled implementation :func:`_nb_eq14`."""
    v = _vehicle(params)
    jx, jy, jz = v.inertia_kg_m2
    x = np.ascontiguousarray(x, dtype=float).reshape(N_STATES)
    u = np.ascontiguousarray(u, dtype=float).reshape(N_INPUTS)
    a_c, b_c, f0 = np.empty((N_STATES, N_STATES)), np.empty((N_STATES, N_INPUTS)), np.empty(N_STATES)
    _nb_eq14(x, u, float(v.mass_kg), float(v.gravity_m_s2), float(jx), float(jy), float(jz), a_c, b_c, f0,
             bool(lift_coupling))
    return a_c, b_c, f0


@numba.njit(cache=True)
def _nb_eq14(x: np.ndarray, u: np.ndarray, mass: float, gravity: float, jx: float, jy: float, jz: float,
             a_c: np.ndarray, b_c: np.ndarray, f0: np.ndarray, lift_coupling: bool) -> None:
    """Eq. 14 ``f(x, u)`` into ``f0`` and its analytic Jacobians (eq. 17-18) into ``a_c``, ``b_c``: the one
    implementation behind :func:`dynamics`, :func:`jacobians` and :func:`linearize`.
    ``lift_coupling=False`` zeroes ``dz''/dphi`` and ``dz''/dtheta`` (see :func:`linearize`)."""
    phi, th = x[1], x[2]
    p, q, r = x[5], x[6], x[7]
    sp, cp = math.sin(phi), math.cos(phi)
    st, ct = math.sin(th), math.cos(th)
    tt = st / ct
    sec2 = 1.0 / (ct * ct)
    f0[0] = x[4]
    f0[1] = p + q * sp * tt + r * cp * tt
    f0[2] = q * cp - r * sp
    f0[3] = (q * sp + r * cp) / ct
    f0[4] = u[0] / mass * ct * cp - gravity
    f0[5] = (u[1] + (jy - jz) * q * r) / jx
    f0[6] = (u[2] + (jz - jx) * p * r) / jy
    f0[7] = (u[3] + (jx - jy) * p * q) / jz
    a_c[:, :] = 0.0
    a_c[0, 4] = 1.0
    # phi_dot = p + (q sp + r cp) tan(th)
    a_c[1, 1] = (q * cp - r * sp) * tt
    a_c[1, 2] = (q * sp + r * cp) * sec2
    a_c[1, 5] = 1.0
    a_c[1, 6] = sp * tt
    a_c[1, 7] = cp * tt
    # theta_dot = q cp - r sp
    a_c[2, 1] = -q * sp - r * cp
    a_c[2, 6] = cp
    a_c[2, 7] = -sp
    # psi_dot = (q sp + r cp) / ct
    a_c[3, 1] = (q * cp - r * sp) / ct
    a_c[3, 2] = (q * sp + r * cp) * st * sec2
    a_c[3, 6] = sp / ct
    a_c[3, 7] = cp / ct
    # z_ddot = u0/m ct cp - g
    if lift_coupling:
        a_c[4, 1] = -u[0] / mass * ct * sp
        a_c[4, 2] = -u[0] / mass * st * cp
    # Euler's equations
    a_c[5, 6] = (jy - jz) * r / jx
    a_c[5, 7] = (jy - jz) * q / jx
    a_c[6, 5] = (jz - jx) * r / jy
    a_c[6, 7] = (jz - jx) * p / jy
    a_c[7, 5] = (jx - jy) * q / jz
    a_c[7, 6] = (jx - jy) * p / jz
    b_c[:, :] = 0.0
    b_c[4, 0] = ct * cp / mass
    b_c[5, 1] = 1.0 / jx
    b_c[6, 2] = 1.0 / jy
    b_c[7, 3] = 1.0 / jz


_PADE13 = np.array([64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
                    129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
                    40840800.0, 960960.0, 16380.0, 182.0, 1.0])
#: [m/m] Pade coefficients b_0..b_m (rows, zero-padded) and the 1-norm bounds theta_m up to which each
#: degree has a backward error below the unit roundoff (Higham 2005, Table 2.3): m = 3, 5, 7, 9.
_PADE_LOW = np.zeros((4, 10))
_PADE_LOW[0, :4] = [120.0, 60.0, 12.0, 1.0]
_PADE_LOW[1, :6] = [30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0]
_PADE_LOW[2, :8] = [17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0]
_PADE_LOW[3, :10] = [17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0, 110880.0,
                     3960.0, 90.0, 1.0]
_THETA_LOW = np.array([1.495585217958292e-2, 2.539398330063230e-1, 9.504178996162932e-1, 2.097847961257068e0])


@numba.njit(cache=True)
def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Small dense product (loops: BLAS call overhead dominates at 13 x 13)."""
    n, k = a.shape
    m = b.shape[1]
    out = np.zeros((n, m))
    for i in range(n):
        for p in range(k):
            aip = a[i, p]
            if aip != 0.0:
                for j in range(m):
                    out[i, j] += aip * b[p, j]
    return out


@numba.njit(cache=True)
def _solve_small(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^-1 b`` by Gaussian elimination with partial pivoting (LAPACK's call overhead dominates at 13 x 13)."""
    n = a.shape[0]
    m = b.shape[1]
    lu = a.copy()
    x = b.copy()
    for k in range(n):
        piv = k
        big = abs(lu[k, k])
        for i in range(k + 1, n):
            if abs(lu[i, k]) > big:
                big = abs(lu[i, k])
                piv = i
        if piv != k:
            for j in range(n):
                t = lu[k, j]
                lu[k, j] = lu[piv, j]
                lu[piv, j] = t
            for j in range(m):
                t = x[k, j]
                x[k, j] = x[piv, j]
                x[piv, j] = t
        inv = 1.0 / lu[k, k]
        for i in range(k + 1, n):
            f = lu[i, k] * inv
            if f != 0.0:
                for j in range(k + 1, n):
                    lu[i, j] -= f * lu[k, j]
                for j in range(m):
                    x[i, j] -= f * x[k, j]
    for k in range(n - 1, -1, -1):
        inv = 1.0 / lu[k, k]
        for j in range(m):
            t = x[k, j]
            for i in range(k + 1, n):
                t -= lu[k, i] * x[i, j]
            x[k, j] = t * inv
    return x


@numba.njit(cache=True)
def _nb_expm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``e^A`` by Higham's (2005) scaling and squaring with [m/m] Pade approximants, the algorithm behind
    ``scipy.linalg.expm``: the lowest degree m in 3, 5, 7, 9 whose bound covers ``|A|_1``, else m = 13 after
    scaling by 2^-s (backward error below the unit roundoff in every case); ``b`` the m = 13 coefficients.
    Compiled: for the 13 x 13 augmented ZOH matrices scipy's per-call overhead dominates."""
    n = a.shape[0]
    norm1 = 0.0
    for j in range(n):
        c = 0.0
        for i in range(n):
            c += abs(a[i, j])
        norm1 = max(norm1, c)
    ident = np.eye(n)
    for d in range(4):
        if norm1 <= _THETA_LOW[d]:
            m = 3 + 2 * d
            c = _PADE_LOW[d]
            a2 = _mm(a, a)
            pw = ident.copy()  # A^(2i)
            uu = c[1] * ident
            v = c[0] * ident
            for i in range(1, m // 2 + 1):
                pw = _mm(pw, a2)
                uu += c[2 * i + 1] * pw
                v += c[2 * i] * pw
            u = _mm(a, uu)
            return _solve_small(v - u, v + u)
    s = 0
    if norm1 > 5.371920351148152:
        s = int(math.ceil(math.log2(norm1 / 5.371920351148152)))
    sa = a * (0.5 ** s)
    a2 = _mm(sa, sa)
    a4 = _mm(a2, a2)
    a6 = _mm(a4, a2)
    u = _mm(sa, _mm(a6, b[13] * a6 + b[11] * a4 + b[9] * a2) + b[7] * a6 + b[5] * a4 + b[3] * a2 + b[1] * ident)
    v = _mm(a6, b[12] * a6 + b[10] * a4 + b[8] * a2) + b[6] * a6 + b[4] * a4 + b[2] * a2 + b[0] * ident
    r = _solve_small(v - u, v + u)
    for _ in range(s):
        r = _mm(r, r)
    return r


def _expm(a: np.ndarray) -> np.ndarray:
    """``e^A``: compiled Pade scaling and squaring for finite input, ``scipy.linalg.expm`` otherwise."""
    if np.isfinite(a).all():
        return _nb_expm(a, _PADE13)
    return expm(a)


@numba.njit(cache=True)
def _nb_linearize(x: np.ndarray, u: np.ndarray, mass: float, gravity: float, jx: float, jy: float, jz: float,
                  dt_s: float, pade: np.ndarray, a_c: np.ndarray, b_c: np.ndarray, f0: np.ndarray,
                  lift_coupling: bool) -> np.ndarray:
    """:func:`_nb_eq14` into ``a_c``, ``b_c``, ``f0`` and the augmented ZOH exponential
    ``e^([A_c B_c f0; 0] dt)`` (13 x 13) returned, in one compiled call."""
    _nb_eq14(x, u, mass, gravity, jx, jy, jz, a_c, b_c, f0, lift_coupling)
    n, m = 8, 4
    aug = np.zeros((n + m + 1, n + m + 1))
    for i in range(n):
        for j in range(n):
            aug[i, j] = a_c[i, j] * dt_s
        for j in range(m):
            aug[i, n + j] = b_c[i, j] * dt_s
        aug[i, n + m] = f0[i] * dt_s
    return _nb_expm(aug, pade)


def zoh(a_c: np.ndarray, b_c: np.ndarray, dt_s: float, w_c: np.ndarray | None = None
        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact zero-order hold of ``dx/dt = A_c x + B_c u + w_c`` over ``dt_s`` (one augmented expm).

    Returns ``(A = e^{A_c dt} (n x n), B = Gamma B_c (n x m), c = Gamma w_c (n,))`` with
    ``Gamma = int_0^dt e^{A_c s} ds``; ``c`` is zeros when ``w_c`` is None.
    """
    if not (math.isfinite(dt_s) and dt_s >= 0.0):
        raise ConfigError(f"discretisation step must be a finite number >= 0, got {dt_s!r}")
    n, m = b_c.shape
    aug = np.zeros((n + m + 1, n + m + 1))
    aug[:n, :n] = a_c
    aug[:n, n:n + m] = b_c
    if w_c is not None:
        aug[:n, n + m] = w_c
    e = _expm(aug * dt_s)
    return e[:n, :n], e[:n, n:n + m], e[:n, n + m].copy()


@dataclass(frozen=True)
class DiscreteModel:
    """Exact ZOH discretisation of the model linearised at ``(x_lin, u_lin)``; see the module docstring.

    Attributes: ``A (8x8)``, ``B (8x4)``, ``C (4x8)``, ``c (8,)`` (deviation-form affine term, zero at an
    equilibrium), ``dt_s``, ``x_lin (8,)``, ``u_lin (4,)``, and the continuous ``A_c``, ``B_c``, ``f_lin``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    c: np.ndarray
    dt_s: float
    x_lin: np.ndarray
    u_lin: np.ndarray
    A_c: np.ndarray
    B_c: np.ndarray
    f_lin: np.ndarray

    @functools.cached_property
    def offset(self) -> np.ndarray:
        """Absolute-coordinate affine term: ``x[k+1] = A x[k] + B u[k] + offset``, shape (8,) (formed once)."""
        return self.x_lin + self.c - self.A @ self.x_lin - self.B @ self.u_lin

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One discrete step in absolute coordinates, shape (8,)."""
        return self.A @ x + self.B @ u + self.offset

    def continuous_offset(self) -> np.ndarray:
        """``w_c`` of the absolute continuous affine model ``dx/dt = A_c x + B_c u + w_c``, shape (8,)."""
        return self.f_lin - self.A_c @ self.x_lin - self.B_c @ self.u_lin


def linearize(params: Params | VehicleParams, x: np.ndarray, u: np.ndarray, dt_s: float, *,
              lift_coupling: bool = True) -> DiscreteModel:
    """Linearise eq. 14 at ``(x (8,), u (4,))`` and discretise it exactly (ZOH) over ``dt_s`` seconds.

    ``lift_coupling=False``: the z-acceleration row keeps the thrust's vertical effectiveness
    ``cos(phi) cos(theta) / m`` of the linearisation point but drops its attitude derivatives
    ``dz''/dphi = -(T/m) sin(phi) cos(theta)``, ``dz''/dtheta = -(T/m) sin(theta) cos(phi)`` ("frozen
    tilt": the approximation the fixed hover model makes, whose coupling is zero at level). ``A_c``
    and the discretisation are then those of this modified model; ``f_lin`` is unchanged (exact at
    the point). Used by the re-linearised MPC (docs/paper-notes.md, Alg. 2 line 5).
    """
    x = np.asarray(x, dtype=float).reshape(N_STATES)
    u = np.asarray(u, dtype=float).reshape(N_INPUTS)
    if not (np.isfinite(x).all() and np.isfinite(u).all()):
        raise ConfigError("linearize: non-finite state or input")
    if abs(math.cos(x[2])) < 1e-6:
        raise ConfigError("linearize: pitch at +-90 deg (Euler singularity)")
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ConfigError(f"linearize: dt_s must be > 0, got {dt_s!r}")
    v = _vehicle(params)
    jx, jy, jz = v.inertia_kg_m2
    a_c, b_c, f0 = np.empty((N_STATES, N_STATES)), np.empty((N_STATES, N_INPUTS)), np.empty(N_STATES)
    # eq. 14, its Jacobians and the ZOH in one compiled call (the ZOH tested against scipy's expm)
    e = _nb_linearize(x, u, float(v.mass_kg), float(v.gravity_m_s2), float(jx), float(jy), float(jz), float(dt_s),
                      _PADE13, a_c, b_c, f0, bool(lift_coupling))
    n, m = N_STATES, N_INPUTS
    a, b, c = e[:n, :n], e[:n, n:n + m], e[:n, n + m].copy()
    return DiscreteModel(A=a, B=b, C=C_OUTPUT.copy(), c=c, dt_s=float(dt_s), x_lin=x.copy(), u_lin=u.copy(),
                         A_c=a_c, B_c=b_c, f_lin=f0)


@numba.njit(cache=True)
def _nb_compose(a: np.ndarray, b: np.ndarray, c: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A^n, sum_{i<n} A^i B, sum_{i<n} A^i c)`` by ``X <- A X + Y`` (n - 1 times)."""
    a_n = a.copy()
    b_n = b.copy()
    c_n = c.copy()
    for _ in range(n - 1):
        b_n = _mm(a, b_n) + b
        c_n = _mm(a, c_n.reshape(-1, 1)).reshape(-1) + c
        a_n = _mm(a, a_n)
    return a_n, b_n, c_n


def compose(model: DiscreteModel, n: int) -> DiscreteModel:
    """The same ZOH model over ``n`` consecutive steps with a constant input: exact, no ``expm``.

    ``A_n = A^n``, ``B_n = sum_{i<n} A^i B``, ``c_n = sum_{i<n} A^i c`` (a constant input held for
    ``n dt`` is ``n`` ZOH steps of ``dt``).
    """
    if not isinstance(n, int) or n < 1:
        raise ConfigError(f"compose: n must be an integer >= 1, got {n!r}")
    a_n, b_n, c_n = _nb_compose(model.A, model.B, model.c, n)
    return DiscreteModel(A=a_n, B=b_n, C=model.C, c=c_n, dt_s=model.dt_s * n, x_lin=model.x_lin,
                         u_lin=model.u_lin, A_c=model.A_c, B_c=model.B_c, f_lin=model.f_lin)


def hover_model(params: Params | VehicleParams, dt_s: float) -> DiscreteModel:
    """The fixed hover model (level, at rest, thrust m g): ``c`` is zero."""
    x, u = hover_point(params)
    return linearize(params, x, u, dt_s)


def discretize_with_delay(a_c: np.ndarray, b_c: np.ndarray, h_s: float, delay_s: float
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """ZOH of ``dx/dt = A_c x + B_c u(t - delay)`` with sample period ``h_s`` and a fractional delay.

    With ``delay = (d - 1) h + tau'``, ``0 < tau' <= h`` (Astrom & Wittenmark, Computer-Controlled Systems,
    sec. 2.3)::

        x[k+1] = Phi x[k] + Gamma0 u[k-d+1] + Gamma1 u[k-d]
        Gamma0 = int_0^{h-tau'} e^{A_c s} ds B_c,   Gamma1 = e^{A_c (h-tau')} int_0^{tau'} e^{A_c s} ds B_c

    For ``delay = 0``: ``d = 0``, ``tau' = h``, ``Gamma0 = 0`` and ``Gamma1 = B`` (plain ZOH on ``u[k]``).
    Returns ``(Phi, Gamma0, Gamma1, d)``.
    """
    if not (math.isfinite(h_s) and h_s > 0):
        raise ConfigError(f"sample period must be > 0, got {h_s!r}")
    if not (math.isfinite(delay_s) and delay_s >= 0):
        raise ConfigError(f"delay must be a finite number >= 0, got {delay_s!r}")
    d = int(math.ceil(delay_s / h_s - 1e-12))
    tau_p = delay_s - (d - 1) * h_s
    phi, _, _ = zoh(a_c, b_c, h_s)
    a_rem, g0, _ = zoh(a_c, b_c, h_s - tau_p)
    _, g_tau, _ = zoh(a_c, b_c, tau_p)
    return phi, g0, a_rem @ g_tau, d
