"""Algorithm 2's threshold ``Th`` from the residual's noise in undisturbed flight (docs/paper-notes.md).

The detector compares the residual acceleration of each channel (measured minus one-step prediction, per
second; :mod:`sphere_mpc.control.disturbance`) with ``Th``. Here ``Th`` is derived, not chosen: seeded
undisturbed MPC-PID flights (hover and ±15° attitude steps, sensor noise on, no wind, no disturbance) are
flown with a detector that never fires (``Th`` = 1e9, so the loop is the plain MPC-PID) and the residual
of every control cycle after the first 0.5 s is kept. ``Th`` = :data:`SIGMA_MULTIPLE` standard deviations of
it: the largest of the three body-rate channels for ``disturbance_threshold_rad_s2``, the z-rate channel for
``disturbance_threshold_z_m_s2``. Four sigma was fixed before looking at the result (a Gaussian residual
crosses it in about 6e-5 of the cycles per channel).

``python -m sphere_mpc.experiments.threshold`` prints the numbers; ``tests/experiments/test_threshold.py``
(slow) recomputes them and checks the shipped defaults in :class:`~sphere_mpc.params.MpcParams`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..control.mpc_pid import MpcPidController
from ..params import Params, paper_corrected
from ..sim.scenarios import Scenario
from ..sim.simulate import simulate

#: Th = this many standard deviations of the undisturbed residual (fixed before the measurement)
SIGMA_MULTIPLE = 4.0
#: seeds of the derivation flights (disjoint from the tuning seeds 1-99 and the evaluation seeds)
SEEDS = (40_001, 40_002, 40_003)
SETTLE_S = 0.5


class _Recorder(MpcPidController):
    """MPC-PID that keeps every cycle's residual (the detector never fires: Th = 1e9)."""

    def reset(self) -> None:
        super().reset()
        self.residuals: list[np.ndarray] = []

    def update(self, t_s, measurement, reference):
        cmd = super().update(t_s, measurement, reference)
        if t_s >= SETTLE_S:
            self.residuals.append(self.last_residual.copy())
        return cmd


def scenarios(seeds: tuple[int, ...] = SEEDS, duration_s: float = 6.0) -> list[Scenario]:
    out = []
    for s in seeds:
        out.append(Scenario(kind="hover", duration_s=duration_s, seed=s))
        out.append(Scenario(kind="tracking", angle_deg=15.0, duration_s=duration_s, seed=s, tracking_hold_s=(1.0, 2.0)))
    return out


def residual_samples(params: Params, seeds: tuple[int, ...] = SEEDS, duration_s: float = 6.0) -> np.ndarray:
    """Residual accelerations ``(n, 4)`` [z_dot m/s^2, p, q, r rad/s^2] of the undisturbed derivation flights."""
    mp = replace(params.mpc, suppression=True, disturbance_threshold_rad_s2=1e9,
                 disturbance_threshold_z_m_s2=1e9)
    p = replace(params, mpc=mp)
    rows = []
    for sc in scenarios(seeds, duration_s):
        c = _Recorder(p)
        simulate(p, c, sc)
        rows += c.residuals
    a = np.array(rows)
    return a[np.all(np.isfinite(a), axis=1)]


def derive(params: Params | None = None, seeds: tuple[int, ...] = SEEDS, duration_s: float = 6.0) -> dict:
    """``{"std": [z, p, q, r], "rate_rad_s2": Th, "z_m_s2": Th, "samples": n}`` for ``params``."""
    params = paper_corrected() if params is None else params
    a = residual_samples(params, seeds, duration_s)
    sd = a.std(axis=0)
    return {"std": sd.tolist(), "rate_rad_s2": SIGMA_MULTIPLE * float(sd[1:].max()),
            "z_m_s2": SIGMA_MULTIPLE * float(sd[0]), "samples": int(a.shape[0])}


if __name__ == "__main__":
    print(derive())
