"""Input-delay compensation (paper eq. 8-11, Algorithm 1 lines 23-25).

A command sent at time ``t_j`` takes effect at ``t_j + delay`` and stays in effect until the next one takes
effect. With ``x_bar[k] = x[k + tau]`` (eq. 10) the MPC optimises from the state at the moment the new
command takes effect; that state is predicted here from the measured state by integrating the model over
the commands already sent (Algorithm 1 lines 23-25: ``x = A x + B ubar(:, index)``).

The paper assumes the delay is a whole number of steps. Here the prediction runs in continuous time on
the exact ZOH discretisation of each piece of the piecewise-constant input: a delay of
``m * period + frac`` splits into one piece of length ``frac`` (the command sent ``m + 1`` periods ago,
still in effect) and ``m`` whole periods; each piece is ``x <- e^{A_c h} x + Gamma(h) (B_c u + w_c)``.
This is exact for the linear(ised) model for any delay and any (also irregular) send times: the same
split as the fractional-delay discretisation :func:`sphere_mpc.model.linear.discretize_with_delay`
(Gamma0 / Gamma1).
"""

from __future__ import annotations

from collections import deque

import numba
import numpy as np

from ..errors import ConfigError
from ..model.linear import zoh
from .base import check_input_delay


@numba.njit(cache=True)
def _nb_propagate(pieces: np.ndarray, x: np.ndarray, ubuf: np.ndarray, row0: int, cur: np.ndarray) -> None:
    """Step ``x <- A_p x + B_p u_p + c_p`` through the pieces, ``pieces[p] = [A_p | B_p | c_p]`` (n x n+m+1),
    with ``u_p = ubuf[row0 + p]``; the final state goes to ``cur`` (n,). (The output is passed in: boxing an
    array allocated inside costs more than the arithmetic.)"""
    n = x.shape[0]
    m = ubuf.shape[1]
    cur[:] = x
    nxt = np.empty(n)
    for p in range(pieces.shape[0]):
        mat = pieces[p]
        for i in range(n):
            s = mat[i, n + m]
            for j in range(n):
                s += mat[i, j] * cur[j]
            for q in range(m):
                s += mat[i, n + q] * ubuf[row0 + p, q]
            nxt[i] = s
        cur[:] = nxt


_NO_PIECES = np.zeros((0, 8, 13))  # an empty window (no propagation)


class SegmentPropagator:
    """Exact propagation of ``dx/dt = A_c x + B_c u + w_c`` over pieces of constant input.

    Discretisations are cached by piece length (rounded to 1 ns), so a fixed model pays one ``expm`` per
    distinct length once.
    """

    def __init__(self, a_c: np.ndarray, b_c: np.ndarray, w_c: np.ndarray) -> None:
        self.a_c = np.asarray(a_c, dtype=float)
        self.b_c = np.asarray(b_c, dtype=float)
        self.w_c = np.asarray(w_c, dtype=float)
        self._cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._pieces: dict[tuple[int, ...], np.ndarray] = {}
        self._packed: dict[int, np.ndarray] = {}  # [A | B | c] per piece length (ns)

    def discrete(self, h_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A_h, B_h, c_h)`` of the exact ZOH over ``h_s`` seconds."""
        key = int(round(h_s * 1e9))
        d = self._cache.get(key)
        if d is None:
            d = zoh(self.a_c, self.b_c, key * 1e-9, self.w_c)
            if len(self._cache) > 64:
                self._cache.clear()
                self._pieces.clear()
                self._packed.clear()
            self._cache[key] = d
        return d

    def seed(self, h_s: float, discrete: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        """Provide the discretisation ``(A_h, B_h, c_h)`` over ``h_s`` computed elsewhere (saves an expm).

        ``c_h`` is the absolute-form offset (``DiscreteModel.offset`` of the same linearisation).
        """
        self._cache[int(round(h_s * 1e9))] = discrete
        self._pieces.clear()
        self._packed.clear()

    def pieces(self, lengths_ns: tuple[int, ...]) -> np.ndarray:
        """``[A_p | B_p | c_p]`` of each piece, shape (k, n, n + m + 1), for these lengths (ns); cached."""
        arr = self._pieces.get(lengths_ns)
        if arr is None:
            packed = self._packed
            one = []
            for h_ns in lengths_ns:
                pk = packed.get(h_ns)
                if pk is None:
                    n, m = self.b_c.shape
                    a, b, c = self.discrete(h_ns * 1e-9)
                    pk = np.empty((n, n + m + 1))
                    pk[:, :n] = a
                    pk[:, n:n + m] = b
                    pk[:, n + m] = c
                    packed[h_ns] = pk
                one.append(pk)
            if all(pk is one[0] for pk in one):  # one length throughout (the usual case): one broadcast copy
                arr = np.empty((len(one), *one[0].shape))
                arr[:] = one[0]
            else:
                arr = np.stack(one)
            if len(self._pieces) > 256:
                self._pieces.clear()
            self._pieces[lengths_ns] = arr
        return arr

    def step(self, x: np.ndarray, u: np.ndarray, h_s: float) -> np.ndarray:
        """State after ``h_s`` seconds of constant input ``u`` from ``x``, shape (8,)."""
        if h_s <= 0.0:
            return x
        a, b, c = self.discrete(h_s)
        return a @ x + b @ u + c


class InputDelayPredictor:
    """Buffer of the commands already sent and prediction of the state when a new command takes effect.

    Parameters
    ----------
    delay_s : float
        Input delay (configuration or measured; change it with :meth:`set_delay`).
    u_default : (4,) array
        Input assumed in effect before the first buffered command (hover).
    max_entries : int
        Buffer length (commands older than needed are dropped anyway).
    """

    def __init__(self, delay_s: float, u_default: np.ndarray, max_entries: int = 256) -> None:
        self.u_default = np.asarray(u_default, dtype=float).copy()
        self._cap = int(max_entries)
        # Commands in one array, oldest first: rows head .. head + n - 1 hold the n buffered commands (send times
        # in _ts) and row head - 1 always holds u_default (the input before the first of them), so the inputs
        # of any window are consecutive rows and the prediction is one compiled product, no concatenation.
        self._ts: deque[float] = deque()
        self._ub = np.empty((2 * self._cap + 1, self.u_default.size))
        self._head = 1
        self._ub[0] = self.u_default
        _nb_propagate(np.zeros((0, 1, 1)), np.zeros(1), self._ub, 0, np.empty(1))  # compile / load once now
        self.delay_s = 0.0
        self.set_delay(delay_s)

    def set_delay(self, delay_s: float) -> None:
        """In [0, :data:`~.base.MAX_INPUT_DELAY_S`] s, else ConfigError (the delay in force unchanged); the
        buffer (``max_entries``) must hold the commands sent over it (MpcPidController sizes it so)."""
        self.delay_s = check_input_delay(delay_s)

    def reset(self) -> None:
        self._ts.clear()
        self._head = 1
        self._ub[0] = self.u_default

    def _popleft(self) -> None:
        self._ts.popleft()
        self._head += 1
        self._ub[self._head - 1] = self.u_default

    def record(self, t_sent_s: float, u: np.ndarray) -> None:
        """Remember the command (wrench, (4,)) sent at ``t_sent_s``; send times must not decrease."""
        ts = self._ts
        if ts and t_sent_s < ts[-1]:
            raise ConfigError("command send times must not decrease")
        if len(ts) >= self._cap:  # full: drop the oldest (a bounded buffer)
            self._popleft()
        n = len(ts)
        if self._head + n >= self._ub.shape[0]:  # compact: move [u_default; commands] to the top
            self._ub[:n + 1] = self._ub[self._head - 1:self._head + n]
            self._head = 1
        self._ub[self._head + n] = u
        ts.append(float(t_sent_s))

    @property
    def _buf(self) -> list[tuple[float, np.ndarray]]:
        """``[(t_sent, u), ...]`` oldest first (copies)."""
        h = self._head
        return [(t, self._ub[h + i].copy()) for i, t in enumerate(self._ts)]

    def input_at(self, t_s: float) -> np.ndarray:
        """The input in effect at time ``t_s`` (the latest command with ``t_sent + delay <= t_s``)."""
        u = self.u_default
        for ts, uj in self._buf:
            if ts + self.delay_s <= t_s + 1e-12:
                u = uj
            else:
                break
        return u

    def segments(self, t_from_s: float, t_to_s: float) -> list[tuple[float, np.ndarray]]:
        """Pieces ``(duration_s, u)`` of constant input covering ``[t_from_s, t_to_s]``."""
        out: list[tuple[float, np.ndarray]] = []
        if t_to_s <= t_from_s:
            return out
        u = self.u_default
        t = t_from_s
        for ts, uj in self._buf:
            te = ts + self.delay_s  # when uj takes effect
            if te <= t_from_s + 1e-12:
                u = uj
                continue
            if te >= t_to_s - 1e-12:
                break
            out.append((te - t, u))
            t, u = te, uj
        out.append((t_to_s - t, u))
        return out

    def prune(self, t_now_s: float, keep_s: float = 0.1) -> None:
        """Drop commands superseded (by a later one in effect) before ``t_now_s - keep_s``.

        The controller predicts from measurements at most a few cycles old, so 0.1 s of history is plenty.
        """
        horizon = t_now_s - keep_s
        ts = self._ts
        d = self.delay_s
        while len(ts) >= 2 and ts[1] + d <= horizon:
            self._popleft()

    def window(self, propagator: SegmentPropagator, t_from_s: float, t_to_s: float) -> tuple[np.ndarray, int]:
        """``(pieces, row0)`` of the window ``[t_from_s, t_to_s]``: the discretisations of its pieces (see
        :meth:`SegmentPropagator.pieces`) and the row of ``_ub`` holding the first piece's input (the others
        follow in consecutive rows). Empty pieces for an empty window."""
        if t_to_s <= t_from_s:
            return _NO_PIECES, 0
        # one backward pass over the (short) buffer: the pieces from t_to back to t_from. The commands used
        # are consecutive: the one in effect at t_from (or u_default) and those taking effect inside the window.
        d = self.delay_s
        lens: list[int] = []
        t = t_to_s
        ts = self._ts
        j = len(ts) - 1
        first = -1  # buffer index of the input in effect at t_from (-1: u_default)
        for tj in reversed(ts):
            te = tj + d
            if te < t_to_s - 1e-12:
                if te <= t_from_s + 1e-12:
                    first = j  # in effect at t_from
                    break
                lens.append(int(round((t - te) * 1e9)))
                t = te
            j -= 1
        lens.append(int(round((t - t_from_s) * 1e9)))
        lens.reverse()
        return propagator.pieces(tuple(lens)), self._head + first

    def predict(self, propagator: SegmentPropagator, x: np.ndarray, t_from_s: float, t_to_s: float
                ) -> np.ndarray:
        """State at ``t_to_s`` from ``x`` measured at ``t_from_s`` under the commands already sent.

        One compiled pass through the pieces' discretisations (cached by the pattern of piece lengths).
        """
        if t_to_s <= t_from_s:
            return x
        pieces, row0 = self.window(propagator, t_from_s, t_to_s)
        if type(x) is not np.ndarray:
            x = np.asarray(x, dtype=float)
        out = np.empty(x.shape[0])
        _nb_propagate(pieces, x, self._ub, row0, out)
        return out
