"""The simulated channel between the outer (PC) controller and the flight controller.

A command sent at time t arrives exactly ``latency_s`` later (any value, not only a multiple of a loop
period: the flight controller picks it up at the first base tick at or after the arrival time) unless
it is lost (seeded Bernoulli with probability ``loss``); the flight controller then holds the last
command it received.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError


class LinkChannel:
    def __init__(self, latency_s: float = 0.0, loss: float = 0.0, rng: np.random.Generator | None = None) -> None:
        if not latency_s >= 0:
            raise ConfigError(f"latency must be >= 0, got {latency_s}")
        if not 0 <= loss < 1:
            raise ConfigError(f"loss must be in [0, 1), got {loss}")
        self.latency_s = float(latency_s)
        self.loss = float(loss)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.sent = 0
        self.dropped = 0

    def send(self, t_s: float) -> float | None:
        """Register a packet sent at ``t_s``; return its arrival time, or None if it is lost."""
        self.sent += 1
        if self.loss > 0.0 and self.rng.random() < self.loss:
            self.dropped += 1
            return None
        return t_s + self.latency_s
