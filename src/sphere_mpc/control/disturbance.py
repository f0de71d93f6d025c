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

import numpy as np

from ..errors import ConfigError

N_CHANNELS = 4  # z_dot, p, q, r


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
        th = self.threshold
        r0, r1, r2, r3 = res.tolist()  # plain floats: this runs every control cycle
        if abs(r0) <= th and abs(r1) <= th and abs(r2) <= th and abs(r3) <= th:  # quiet (NaN: handled below)
            if self.active:
                self.fired = np.zeros(N_CHANNELS, dtype=bool)
                self.estimate *= self.decay
                if float(np.abs(self.estimate).max()) < 1e-12:
                    self.estimate[:] = 0.0
                    self.active = False
            return self.estimate.copy()
        dec = self.decay
        fire = [math.isfinite(r) and abs(r) > th for r in (r0, r1, r2, r3)]
        self.fired = np.array(fire)
        if any(fire):
            self.fire_count += 1
        self.estimate = np.array([r if f else e * dec for r, f, e in zip((r0, r1, r2, r3), fire,
                                                                          self.estimate.tolist(), strict=True)])
        self.active = True
        return self.estimate.copy()

    def prediction_term(self, cycles_per_step: float) -> np.ndarray:
        """``Dvalue * d`` per prediction step (the estimate scaled from control cycles to steps), (4,).

        ``cycles_per_step`` = prediction step / control period (2 for 20 ms / 10 ms).
        """
        if not self.enabled:
            return np.zeros(N_CHANNELS)
        return self.gain * cycles_per_step * self.estimate
