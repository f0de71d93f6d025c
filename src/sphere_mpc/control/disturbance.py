"""Disturbance detector and estimate (paper Algorithm 2 lines 5-13, Algorithm 1 lines 3, 11, 21, 28-29).

The paper never writes ``Dd`` out. Reading (DESIGN.md): each control cycle the residual between the
measured state and its one-step prediction (the model driven by the commands in effect, from the previous
measurement) is formed on the z-rate and body-rate channels ``[z_dot, p, q, r]``. A channel whose residual
exceeds ``Th`` in magnitude ("threshold comparator(x, Th)") takes the residual as its estimate; a channel
below ``Th`` lets its estimate decay by ``disturbance_decay`` per cycle (0 gives Algorithm 2's
``Dd <- Zerosdis()``). The estimate is the unexplained change of the channel per control period; the
controller converts it to a per-prediction-step increment and it enters the prediction as
``x[k+1] = A x[k] + B u[k] + Dd d`` with ``Dd = Dvalue * E`` (``E`` the unit columns on those channels),
i.e. the ``Fd d`` term of the QP's linear part. Disabled, the estimate is always zero and the QP is the
plain one.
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
def _nb_detect(res: np.ndarray, estimate: np.ndarray, fired: np.ndarray, threshold: float, decay: float,
               active: bool) -> int:
    """One detector update in place (``estimate`` (4,), ``fired`` (4,) bool); returns DETECT_* flags.

    A channel whose residual exceeds ``threshold`` in magnitude takes the residual as its estimate; the others
    decay by ``decay``. All quiet: the estimate decays and is zeroed below 1e-12. A non-finite residual never
    fires (its channel only decays). Compiled: the controller's fixed-model step calls it inside its one
    kernel (``mpc_pid._nb_outer_step``), :meth:`DisturbanceDetector.update` calls the same function.
    """
    quiet = True
    for i in range(4):
        if not abs(res[i]) <= threshold:  # NaN: not quiet, handled below (never fires)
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
        f = math.isfinite(r) and abs(r) > threshold
        fired[i] = f
        if f:
            estimate[i] = r
            any_fire = True
        else:
            estimate[i] *= decay
    return DETECT_ACTIVE | (DETECT_FIRED if any_fire else 0)


class DisturbanceDetector:
    """Gated disturbance estimate on ``[z_dot, p, q, r]``.

    Parameters
    ----------
    threshold : float
        ``Th``: residual magnitude per control cycle (m/s for z_dot, rad/s for the body rates) above which
        a channel's estimate is replaced by the residual.
    gain : float
        ``Dvalue``: scale of the estimate in the prediction (Algorithm 2 line 8).
    decay : float
        Per-cycle factor of a held estimate while its residual stays below ``Th`` (0 <= decay < 1).
    enabled : bool
        Off: :meth:`update` always returns zeros.
    """

    def __init__(self, threshold: float, gain: float, decay: float, enabled: bool = True) -> None:
        if not (np.isfinite(threshold) and threshold >= 0):
            raise ConfigError(f"disturbance threshold must be >= 0, got {threshold!r}")
        if not (np.isfinite(gain) and gain >= 0):
            raise ConfigError(f"disturbance gain must be >= 0, got {gain!r}")
        if not 0.0 <= decay < 1.0:
            raise ConfigError(f"disturbance decay must be in [0, 1), got {decay!r}")
        self.threshold = float(threshold)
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
        """Feed this cycle's residual ``measured - predicted`` on [z_dot, p, q, r]; return the estimate.

        Non-finite residuals are ignored (the estimate only decays).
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

    def prediction_term(self, cycles_per_step: float) -> np.ndarray:
        """``Dvalue * d`` per prediction step (the estimate scaled from control cycles to steps), (4,).

        ``cycles_per_step`` = prediction step / control period (2 for 20 ms / 10 ms).
        """
        if not self.enabled:
            return np.zeros(N_CHANNELS)
        return self.gain * cycles_per_step * self.estimate
