"""The package's one latency/loss channel model.

A packet sent at time t arrives exactly ``latency_s`` later (any value, not only a multiple of a loop
period) unless it is lost (seeded Bernoulli with probability ``loss_probability``). The simulator's command
path PC -> flight controller uses it directly (the flight controller picks a command up at the first base
tick at or after its arrival and otherwise holds the last one it received); the SITL's MAVLink queues in
both directions use it through :class:`sphere_mpc.link.transport.Impairment`.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError


class LinkChannel:
    """Latency ``latency_s`` (finite, >= 0) and seeded loss with probability ``loss_probability`` in [0, 1)."""

    def __init__(self, latency_s: float = 0.0, loss_probability: float = 0.0,
                 rng: np.random.Generator | None = None) -> None:
        if not (math.isfinite(latency_s) and latency_s >= 0):
            raise ConfigError(f"latency must be a finite number >= 0 s, got {latency_s!r}")
        if not 0 <= loss_probability < 1:
            raise ConfigError(f"loss probability must be in [0, 1), got {loss_probability!r}")
        self.latency_s = float(latency_s)
        self.loss_probability = float(loss_probability)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.sent = 0
        self.dropped = 0

    def send(self, t_s: float) -> float | None:
        """Register a packet sent at ``t_s``; return its arrival time, or None if it is lost."""
        self.sent += 1
        if self.loss_probability > 0.0 and self.rng.random() < self.loss_probability:
            self.dropped += 1
            return None
        return t_s + self.latency_s
