"""The real trial function: one closed-loop simulation from a :class:`~.runner.Trial`, reduced to numbers.

Runs on any worker (local process or Dask): it imports the simulator and controllers lazily, rebuilds the
parameter set from the trial's plain TOML-form dictionary and the plant backend from its name and scene
(``sim.backends.make_plant_backend``), and returns plain JSON data: the metrics of
``SimResult.metrics()``, study-specific numbers (disturbance peak deviation and recovery time) and, when
``trial.series`` is set, a downsampled time series for the figures.
"""

from __future__ import annotations

import functools
import json
import math
import tomllib
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import SphereMpcError
from ..params import Params, params_from_dict, params_to_toml
from .runner import Trial

#: time-series points kept per trial for figures (downsampled evenly)
SERIES_POINTS = 600
#: a deviation below this counts as recovered (disturbance study), degrees
RECOVERY_BAND_DEG = 1.0
#: metrics that measure this machine, not the run: kept out of the stored results (they must be identical
#: whatever executor ran the trial)
NONDETERMINISTIC = ("wall_time_s", "realtime_factor")


def params_as_dict(params: Params) -> dict[str, Any]:
    """The full parameter set as plain TOML-form data (what a Trial carries; see ``params_from_dict``)."""
    return tomllib.loads(params_to_toml(params))


@functools.lru_cache(maxsize=32)
def _params_from_json(text: str) -> Params:
    return params_from_dict(json.loads(text), "trial")


def trial_params(trial: Trial) -> Params:
    return _params_from_json(json.dumps(trial.params, sort_keys=True))


def _finite_or_nan(v: Any) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return float("nan")
    return f if math.isfinite(f) else float("nan")


def _json_number(v: float) -> float | None:
    return v if math.isfinite(v) else None


def build_scenario(spec: Mapping[str, Any], seed: int) -> Any:
    """A ``sphere_mpc.sim.Scenario`` from plain data; the trial's seed seeds it."""
    from ..sim import Scenario

    return Scenario.from_dict({**dict(spec), "seed": int(seed)})


def axis_index(axis: str) -> int:
    return {"roll": 0, "pitch": 1, "yaw": 2}[axis]


def disturbance_numbers(t_s: np.ndarray, angle_deg: np.ndarray, ref_deg: np.ndarray,
                        t_dist_s: float, band_deg: float = RECOVERY_BAND_DEG) -> dict[str, float]:
    """Peak |angle - reference| after ``t_dist_s`` and the time from the disturbance until the error
    last leaves ``band_deg`` (NaN if it never comes back inside the band)."""
    after = t_s >= t_dist_s
    if not np.any(after):
        return {"peak_deviation_deg": float("nan"), "recovery_time_s": float("nan")}
    err = np.abs(angle_deg[after] - ref_deg[after])
    ta = t_s[after]
    peak = float(np.max(err))
    outside = np.nonzero(err > band_deg)[0]
    if outside.size == 0:
        rec = 0.0
    elif outside[-1] == err.size - 1:
        rec = float("nan")
    else:
        rec = float(ta[outside[-1] + 1] - t_dist_s)
    return {"peak_deviation_deg": peak, "recovery_time_s": rec}


def _downsample(x: np.ndarray, n: int) -> np.ndarray:
    if len(x) <= n:
        return x
    idx = np.linspace(0, len(x) - 1, n).round().astype(int)
    return x[idx]


def run_sim_trial(trial: Trial) -> dict[str, Any]:
    """Simulate ``trial`` and reduce it to numbers (the shipped studies' trial function)."""
    from ..control import make_controller
    from ..sim import StopReason, simulate
    from ..sim.backends import CONTACT_BACKENDS, make_plant_backend

    params = trial_params(trial)
    scenario = build_scenario(trial.scenario, trial.seed)
    out: dict[str, Any] = {"ok": True}
    contact = trial.plant in CONTACT_BACKENDS
    try:
        controller = make_controller(trial.controller, params, **dict(trial.switches))
        if trial.plant == "rigid" and trial.scene is None:  # the default body (the call every study made before)
            res = simulate(params, controller, scenario)
        else:  # a new backend per run, built here on the worker from its name (the trial carries names only)
            res = simulate(params, controller, scenario, plant=make_plant_backend(trial.plant, params, trial.scene))
    except SphereMpcError as exc:  # a diverged or failed run is a result, not a crash
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    stop = res.stop_reason
    if stop is StopReason.INTERRUPTED:  # Ctrl-C reached the simulator: a partial run must never be stored finished
        raise KeyboardInterrupt
    if stop is not StopReason.COMPLETED:  # e.g. diverged: its metrics cover only part of the flight: they do not count
        out = {"ok": False, "error": f"run stopped: {stop}"}
    metrics = res.metrics()
    for k, v in metrics.items():
        if k in NONDETERMINISTIC or k.startswith("solve_time"):
            continue
        if isinstance(v, bool | int | float | np.floating | np.integer):
            out[k] = _json_number(_finite_or_nan(v))
    ax = axis_index(str(trial.scenario.get("axis", "roll")))
    t = np.asarray(res.t_s, dtype=float)
    ang = np.degrees(np.asarray(res.euler_rad, dtype=float)[:, ax])
    ref_arr = np.asarray(res.reference, dtype=float)
    # reference rows are [z, roll, pitch, yaw] (rad)
    ref = np.degrees(ref_arr[:, 1 + ax]) if ref_arr.ndim == 2 else np.degrees(ref_arr)
    rate = np.degrees(np.asarray(res.rates_rad_s, dtype=float)[:, ax])
    finite = bool(np.all(np.isfinite(ang)))
    out["finite"] = finite
    dists = scenario.all_disturbances()
    if dists:
        t_d = float(min(d.t_s for d in dists))
        out.update({k: _json_number(v) for k, v in disturbance_numbers(t, ang, ref, t_d).items()})
    if hasattr(res, "voltage_v"):
        v = np.asarray(res.voltage_v, dtype=float)
        if v.size:
            out["voltage_start_v"] = _json_number(float(v[0]))
            out["voltage_end_v"] = _json_number(float(v[-1]))
    if hasattr(res, "z_m"):
        z = np.asarray(res.z_m, dtype=float)
        if z.size:
            out["altitude_drift_m"] = _json_number(float(np.max(np.abs(z - z[0]))))
    if contact:
        for k in ("contact_fraction", "max_contact_force_n"):
            if k in res.counters:
                out[k] = _json_number(_finite_or_nan(res.counters[k]))
        xy = np.stack([res.column("x_m"), res.column("y_m")], axis=1) if len(t) else np.zeros((0, 2))
        if len(xy):
            out["ground_distance_m"] = _json_number(float(np.hypot(*(xy[-1] - xy[0]))))
    if trial.series:
        idx = _downsample(np.arange(len(t)), SERIES_POINTS)
        series = {"t_s": t[idx], "angle_deg": ang[idx], "ref_deg": ref[idx], "rate_deg_s": rate[idx],
                  "z_m": np.asarray(res.z_m, dtype=float)[idx]}
        if hasattr(res, "voltage_v"):
            series["voltage_v"] = np.asarray(res.voltage_v, dtype=float)[idx]
        if contact:  # where the cage went on the ground (the contact studies' skid speed)
            series["x_m"] = np.asarray(res.column("x_m"), dtype=float)[idx]
            series["y_m"] = np.asarray(res.column("y_m"), dtype=float)[idx]
        out["series"] = {k: [_json_number(float(x)) for x in v] for k, v in series.items()}
    return out
