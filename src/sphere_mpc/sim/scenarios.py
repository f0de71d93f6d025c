"""Scenarios: plain, frozen, TOML-loadable descriptions of one simulated trial.

Kinds:

``hover``        hold level at ``z_ref_m``;
``step``         an attitude step of ``angle_deg`` on ``axis`` at ``step_time_s``;
``tracking``     a seeded random sequence of attitude steps on ``axis`` (targets uniform in
                 +-``angle_deg``, held ``tracking_hold_s`` each): the trials behind Table IV;
``disturbance``  hold level; at ``disturbance_time_s`` a collision makes the ``axis`` body rate jump by
                 ``disturbance_rate_deg_s`` (paper Figs. 6-7, 13).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from ..errors import ConfigError
from .vehicle import Disturbance, Wind

KINDS = ("hover", "step", "tracking", "disturbance")
AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class Scenario:
    kind: str = "step"
    axis: str = "roll"
    angle_deg: float = 30.0
    duration_s: float = 5.0
    latency_s: float = 0.0  # command latency outer -> flight controller (DESIGN.md default placement)
    loss: float = 0.0  # probability a command packet is lost (hold-last on the flight controller)
    seed: int = 0
    step_time_s: float = 0.5
    z_ref_m: float = 1.0
    mass_scale: float = 1.0  # plant only (Table IV)
    drag_scale: float = 1.0  # plant only (Table IV)
    tracking_hold_s: tuple[float, float] = (1.0, 2.0)
    disturbance_time_s: float = 1.0
    disturbance_rate_deg_s: float = 120.0
    battery_soc_initial: float | None = None  # None: as in the params
    wind: Wind = field(default_factory=Wind)
    disturbances: tuple[Disturbance, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"unknown scenario '{self.kind}' (known: {', '.join(KINDS)})")
        if self.axis not in AXES:
            raise ConfigError(f"unknown axis '{self.axis}' (known: {', '.join(AXES)})")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ConfigError(f"duration must be > 0 s, got {self.duration_s}")
        if self.duration_s > 24 * 3600:
            raise ConfigError("duration must be at most 24 h")
        if not (math.isfinite(self.latency_s) and self.latency_s >= 0):
            raise ConfigError(f"latency must be >= 0, got {self.latency_s * 1000:g} ms")
        if self.latency_s > 1.0:
            raise ConfigError("latency must be at most 1000 ms")
        if not (0.0 <= self.loss < 1.0):
            raise ConfigError(f"loss must be in [0, 1), got {self.loss}")
        if not (math.isfinite(self.angle_deg) and abs(self.angle_deg) <= 80.0):
            raise ConfigError(f"angle must be within +-80 deg, got {self.angle_deg}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {self.seed!r}")
        for name in ("mass_scale", "drag_scale"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be > 0, got {v}")
        lo, hi = self.tracking_hold_s
        if not 0 < lo <= hi:
            raise ConfigError("tracking_hold_s must be (min, max) with 0 < min <= max")
        if self.battery_soc_initial is not None and not 0 <= self.battery_soc_initial <= 1:
            raise ConfigError("battery_soc_initial must be in [0, 1]")

    @property
    def axis_index(self) -> int:
        return AXES.index(self.axis)

    def all_disturbances(self) -> tuple[Disturbance, ...]:
        extra = ()
        if self.kind == "disturbance":
            v = [0.0, 0.0, 0.0]
            v[self.axis_index] = math.radians(self.disturbance_rate_deg_s)
            extra = (Disturbance("rate_jump", self.disturbance_time_s, tuple(v)),)
        return (*extra, *self.disturbances)

    def step_schedule(self) -> tuple[np.ndarray, np.ndarray]:
        """(switch times s, target angles rad) of the commanded axis; before the first switch: 0."""
        a = math.radians(self.angle_deg)
        if self.kind == "step":
            return np.array([self.step_time_s]), np.array([a])
        if self.kind == "tracking":
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0x7EAC]))
            times, vals = [], []
            t = self.step_time_s
            lo, hi = self.tracking_hold_s
            while t < self.duration_s:
                times.append(t)
                vals.append(rng.uniform(-abs(a), abs(a)))
                t += rng.uniform(lo, hi)
            return np.array(times), np.array(vals)
        return np.zeros(0), np.zeros(0)

    def reference_at(self, t_s: np.ndarray | float) -> np.ndarray:
        """Reference [z_m, roll, pitch, yaw] (rad) at time(s) ``t_s``: shape (4,) or (n, 4)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        times, vals = self.step_schedule()
        ref = np.zeros((t.size, 4))
        ref[:, 0] = self.z_ref_m
        if times.size:
            idx = np.searchsorted(times, t + 1e-12, side="right") - 1
            ang = np.where(idx >= 0, vals[np.clip(idx, 0, None)], 0.0)
            ref[:, 1 + self.axis_index] = ang
        return ref[0] if np.ndim(t_s) == 0 else ref

    def to_dict(self) -> dict:
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, Wind):
                v = {"mean_m_s": list(v.mean_m_s), "gust_std_m_s": v.gust_std_m_s,
                     "gust_time_constant_s": v.gust_time_constant_s}
            elif f.name == "disturbances":
                v = [{"kind": d.kind, "t_s": d.t_s, "value": list(d.value), "duration_s": d.duration_s} for d in v]
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, data: dict) -> Scenario:
        data = dict(data)
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ConfigError(f"unknown scenario key(s): {', '.join(sorted(unknown))}")
        try:
            if "wind" in data:
                w = data["wind"]
                if not isinstance(w, dict):
                    raise ConfigError(f"scenario wind must be a table, got {w!r}")
                data["wind"] = Wind(mean_m_s=tuple(w.get("mean_m_s", (0, 0, 0))),
                                    gust_std_m_s=float(w.get("gust_std_m_s", 0.0)),
                                    gust_time_constant_s=float(w.get("gust_time_constant_s", 1.0)))
            if "disturbances" in data:
                if not isinstance(data["disturbances"], list) or not all(
                        isinstance(d, dict) for d in data["disturbances"]):
                    raise ConfigError("scenario disturbances must be an array of tables")
                data["disturbances"] = tuple(
                    Disturbance(d["kind"], float(d["t_s"]), tuple(d["value"]), float(d.get("duration_s", 0.0)))
                    for d in data["disturbances"])
            if "tracking_hold_s" in data:
                data["tracking_hold_s"] = tuple(data["tracking_hold_s"])
            for k in ("angle_deg", "duration_s", "latency_s", "loss", "step_time_s", "z_ref_m", "mass_scale",
                      "drag_scale", "disturbance_time_s", "disturbance_rate_deg_s"):
                if k in data and isinstance(data[k], int) and not isinstance(data[k], bool):
                    data[k] = float(data[k])  # TOML integers are fine where a float is expected
                elif k in data and not isinstance(data[k], float):
                    raise ConfigError(f"scenario {k} must be a number, got {data[k]!r}")
            return cls(**data)
        except (TypeError, KeyError, ValueError, AttributeError) as exc:
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError(f"malformed scenario: {exc}") from None


def scenario_to_toml(scenario: Scenario) -> str:
    """Print a scenario as TOML under ``[scenario]`` (loadable with ``--scenario-file``)."""

    def fmt(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return repr(float(v)) if isinstance(v, float) else str(v)

    d = scenario.to_dict()
    wind, dists = d.pop("wind"), d.pop("disturbances")
    lines = ["[scenario]"] + [f"{k} = {fmt(v)}" for k, v in d.items() if v is not None]
    lines += ["", "[scenario.wind]"] + [f"{k} = {fmt(v)}" for k, v in wind.items()]
    for dist in dists:
        lines += ["", "[[scenario.disturbances]]"] + [f"{k} = {fmt(v)}" for k, v in dist.items()]
    return "\n".join(lines) + "\n"
