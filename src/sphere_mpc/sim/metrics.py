"""Tracking metrics in degrees and seconds (issue: RMSE, max/final error, overshoot, rise and settling time,
IAE, ITAE, ARPI).

Definitions (error e = reference - angle, wrapped for yaw):

* ``rmse_deg``: sqrt(mean(e^2)) over the whole run (uniform samples).
* ``max_error_deg``: max |e|; ``final_error_deg``: e at the last sample (signed).
* step metrics, on the first reference step (amplitude A = reference after - before, window up to the next
  step or the end): ``overshoot_deg`` = max(0, max sign(A) (angle - target)); ``rise_time_s`` from the
  10 % to the 90 % crossing of A; ``settling_time_s`` from the step until |angle - target| stays inside the
  band ``max(2 % |A|, 0.1 deg)`` (None if it never does); ``settling_band_deg`` reports the band.
* ``iae_deg_s`` = integral |e| dt, ``itae_deg_s2`` = integral (t - t0) |e| dt (trapezoidal).
* ``arpi`` (1/s) = sum of |step amplitudes| / IAE: the paper's Fig. 18 index is never defined; this is
  DESIGN.md's reading (faster, more precise response -> smaller IAE -> larger ARPI). None without steps.
"""

from __future__ import annotations

import math

import numpy as np

SETTLING_FRACTION = 0.02
SETTLING_FLOOR_DEG = 0.1


def _trapz(y: np.ndarray, t: np.ndarray) -> float:
    if y.size < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def step_metrics(t_s: np.ndarray, angle_deg: np.ndarray, t_step_s: float, before_deg: float,
                 target_deg: float, t_end_s: float | None = None) -> dict:
    """Overshoot, rise and settling time of one step from ``before_deg`` to ``target_deg`` at ``t_step_s``."""
    amp = target_deg - before_deg
    sel = (t_s >= t_step_s - 1e-12) & (t_s <= (t_end_s if t_end_s is not None else np.inf) + 1e-12)
    tw, yw = t_s[sel], angle_deg[sel]
    out = {"step_amplitude_deg": float(amp), "overshoot_deg": None, "rise_time_s": None,
           "settling_time_s": None, "settling_band_deg": None}
    if tw.size < 2 or amp == 0.0:
        return out
    s = math.copysign(1.0, amp)
    out["overshoot_deg"] = float(max(0.0, np.max(s * (yw - target_deg))))
    progress = s * (yw - before_deg) / abs(amp)  # 0 -> 1
    i10 = np.flatnonzero(progress >= 0.1)
    i90 = np.flatnonzero(progress >= 0.9)
    if i10.size and i90.size:
        out["rise_time_s"] = float(tw[i90[0]] - tw[i10[0]])
    band = max(SETTLING_FRACTION * abs(amp), SETTLING_FLOOR_DEG)
    out["settling_band_deg"] = band
    outside = np.flatnonzero(np.abs(yw - target_deg) > band)
    if outside.size == 0:
        out["settling_time_s"] = 0.0
    elif outside[-1] < tw.size - 1:
        out["settling_time_s"] = float(tw[outside[-1] + 1] - t_step_s)
    return out


def compute_metrics(t_s: np.ndarray, reference_rad: np.ndarray, angle_rad: np.ndarray, *,
                    step_times_s: np.ndarray | None = None, wrap: bool = False) -> dict:
    """All metrics of one axis. Inputs in seconds and radians, shape (n,); outputs in degrees/seconds."""
    t = np.asarray(t_s, dtype=float)
    ref = np.degrees(np.asarray(reference_rad, dtype=float))
    y = np.degrees(np.asarray(angle_rad, dtype=float))
    e = ref - y
    if wrap:
        e = (e + 180.0) % 360.0 - 180.0
        y = ref - e  # unwrapped angle consistent with the reference
    abs_e = np.abs(e)
    iae = _trapz(abs_e, t)
    m = {
        "rmse_deg": float(np.sqrt(np.mean(e ** 2))) if e.size else math.nan,
        "max_error_deg": float(np.max(abs_e)) if e.size else math.nan,
        "final_error_deg": float(e[-1]) if e.size else math.nan,
        "iae_deg_s": iae,
        "itae_deg_s2": _trapz((t - t[0]) * abs_e, t) if t.size else 0.0,
    }
    steps = np.asarray(step_times_s if step_times_s is not None else [], dtype=float)
    amps = []
    first = None
    for i, ts in enumerate(steps):
        k = int(np.searchsorted(t, ts - 1e-12))
        if k >= t.size:
            break
        before = float(ref[k - 1]) if k > 0 else 0.0
        after = float(ref[k])
        amps.append(abs(after - before))
        if first is None:
            t_end = steps[i + 1] if i + 1 < steps.size else None
            first = step_metrics(t, y, float(t[k]), before, after, t_end)
    if first is None:
        first = {"step_amplitude_deg": 0.0, "overshoot_deg": None, "rise_time_s": None,
                 "settling_time_s": None, "settling_band_deg": None}
    m.update(first)
    m["arpi"] = float(sum(amps) / iae) if amps and iae > 0 else None
    return m
