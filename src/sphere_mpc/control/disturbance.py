"""Disturbance detector and estimate (paper Algorithm 2 lines 5-13, Algorithm 1 lines 3, 11, 21, 28-29).

The paper never writes ``Dd`` out. Reading (DESIGN.md, docs/paper-notes.md): each control cycle the residual
between the measured state and its one-step prediction (the model driven by the torques the flight
controller applied and the thrust commanded, from the previous measurement) is formed on the z-rate and
body-rate channels ``[z_dot, p, q, r]`` and divided by the cycle's length: an unexplained acceleration
(m/s^2, rad/s^2). A channel whose residual exceeds its ``Th`` in magnitude ("threshold comparator(x, Th)")
takes the residual as its estimate; a channel below lets its estimate decay by ``disturbance_decay`` per
cycle (0 gives Algorithm 2's ``Dd <- Zerosdis()``). The prediction uses the detector's own model of the
future: the estimate decays by the same factor per cycle, ``decay ** (step / period)`` per prediction step,
and enters as ``x[k+1] = A x[k] + B u[k] + Dd d_k`` with ``d_k = Dvalue * step * decay_step**k * estimate``
(the increment of the rates per step) and ``Dd = E`` (unit columns on those channels): the ``Sdbar`` /
``Fd`` term of the QP (:mod:`.condensing`). Disabled, the estimate is always zero and the QP is the plain one.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..errors import ConfigError

N_CHANNELS = 4  # z_dot, p, q, r

#: Flags returned by :func:`_nb_detect`.
DETECT_ACTIVE = 1  # some estimate is non-zero after the update
DETECT_FIRED = 2  # some channel fired this cycle


@numba.njit(cache=True)
def _nb_detect(res: np.ndarray, estimate: np.ndarray, fired: np.ndarray, threshold: np.ndarray, decay: float,
               active: bool) -> int:
    """One detector update in place (``estimate`` (4,), ``fired`` (4,) bool, ``threshold`` (4,)); returns
    DETECT_* flags.

    A channel whose residual exceeds its threshold in magnitude takes the residual as its estimate; the others
    decay by ``decay``. All quiet: the estimate decays and is zeroed below 1e-12. A non-finite residual never
    fires (its channel only decays). Compiled: the controller's fixed-model step calls it inside its one
    kernel (``mpc_pid._nb_outer_step``), :meth:`DisturbanceDetector.update` calls the same function.
    """
    quiet = True
    for i in range(4):
        if not abs(res[i]) <= threshold[i]:  # NaN: not quiet, handled below (never fires)
            quiet = False
    if quiet:
        if not active:
            return 0
        big = 0.0
        for i in range(4):
            fired[i] = False
            estimate[i] *= decay
            big = max(big, abs(estimate[i]))
        if big < 1e-12:
            for i in range(4):
                estimate[i] = 0.0
            return 0
        return DETECT_ACTIVE
    any_fire = False
    for i in range(4):
        r = res[i]
        f = math.isfinite(r) and abs(r) > threshold[i]
        fired[i] = f
        if f:
            estimate[i] = r
            any_fire = True
        else:
            estimate[i] *= decay
    return DETECT_ACTIVE | (DETECT_FIRED if any_fire else 0)


def thresholds(rate_rad_s2: float, z_m_s2: float) -> np.ndarray:
    """``Th`` per channel ``[z_dot (m/s^2), p, q, r (rad/s^2)]`` (4,)."""
    return np.array([z_m_s2, rate_rad_s2, rate_rad_s2, rate_rad_s2], dtype=float)


class DisturbanceDetector:
    """Gated disturbance estimate on ``[z_dot, p, q, r]``, in m/s^2 and rad/s^2.

    Parameters
    ----------
    threshold : float or (4,) array
        ``Th``: magnitude of the residual acceleration (m/s^2 for z_dot, rad/s^2 for the body rates) above
        which a channel's estimate is replaced by the residual; one number applies to every channel.
    gain : float
        ``Dvalue``: scale of the estimate in the prediction (Algorithm 2 line 8).
    decay : float
        Per-cycle factor of a held estimate while its residual stays below ``Th`` (0 <= decay < 1).
    enabled : bool
        Off: :meth:`update` always returns zeros.
    """

    def __init__(self, threshold: float | np.ndarray, gain: float, decay: float, enabled: bool = True) -> None:
        th = np.broadcast_to(np.asarray(threshold, dtype=float), (N_CHANNELS,)).copy()
        if not (np.all(np.isfinite(th)) and np.all(th >= 0)):
            raise ConfigError(f"disturbance threshold must be >= 0, got {threshold!r}")
        if not (np.isfinite(gain) and gain >= 0):
            raise ConfigError(f"disturbance gain must be >= 0, got {gain!r}")
        if not 0.0 <= decay < 1.0:
            raise ConfigError(f"disturbance decay must be in [0, 1), got {decay!r}")
        self.threshold = th
        self.gain = float(gain)
        self.decay = float(decay)
        self.enabled = bool(enabled)
        self.estimate = np.zeros(N_CHANNELS)
        self.fired = np.zeros(N_CHANNELS, dtype=bool)
        self.fire_count = 0
        self.active = False  # some estimate is non-zero

    def reset(self) -> None:
        self.estimate = np.zeros(N_CHANNELS)
        self.fired = np.zeros(N_CHANNELS, dtype=bool)
        self.fire_count = 0
        self.active = False

    def update(self, residual: np.ndarray) -> np.ndarray:
        """Feed this cycle's residual acceleration ``(measured - predicted) / cycle`` on [z_dot, p, q, r];
        return the estimate (m/s^2, rad/s^2). Non-finite residuals are ignored (the estimate only decays).
        """
        if not self.enabled:
            return np.zeros(N_CHANNELS)
        res = np.asarray(residual, dtype=float)
        self.note(_nb_detect(res, self.estimate, self.fired, self.threshold, self.decay, self.active))
        return self.estimate.copy()

    def note(self, flags: int) -> None:
        """Book the DETECT_* flags of an update done in place by :func:`_nb_detect` (also from a fused kernel)."""
        self.active = bool(flags & DETECT_ACTIVE)
        if flags & DETECT_FIRED:
            self.fire_count += 1

    def step_decay(self, cycles_per_step: float) -> float:
        """The estimate's decay over one prediction step, ``decay ** cycles_per_step`` (the detector's model)."""
        return self.decay ** cycles_per_step

    def prediction_term(self, step_s: float) -> np.ndarray:
        """``d_0 = Dvalue * step * estimate``: the first prediction step's rate increment (4,); step k of the
        horizon gets ``d_0 * step_decay ** k`` (built into ``Sdbar``)."""
        if not self.enabled:
            return np.zeros(N_CHANNELS)
        return self.gain * step_s * self.estimate
