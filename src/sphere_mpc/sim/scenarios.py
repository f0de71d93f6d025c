"""Scenarios: plain, frozen, TOML-loadable descriptions of one simulated trial.

Kinds:

``hover``        hold level at ``z_ref_m``;
``step``         an attitude step of ``angle_deg`` on ``axis`` at ``step_time_s``;
``tracking``     Table IV's trajectory on ``axis``: ``tracking_profile = "fixed"`` (default) is one fixed profile
                 of 10-15 deg steps, holds and ramps (:data:`FIXED_TRACKING_PROFILE`, as the paper's Figs. 12
                 and 17), the same in every trial; ``"random-steps"`` a seeded random sequence of steps (targets
                 uniform in +-``angle_deg``, held ``tracking_hold_s`` each, the profile of issue 9);
``disturbance``  hold level; at ``disturbance_time_s`` a collision makes the ``axis`` body rate jump by
                 ``disturbance_rate_deg_s`` (paper Figs. 6-7, 13).

Contact kinds (the MuJoCo backend, ``--plant mujoco``; :mod:`.contact_scenarios` places the vehicle):

``ground-roll``  start at rest on the floor under the scene's origin; an attitude step of ``angle_deg`` on ``axis``
                 at ``step_time_s`` (or ``reference``) while the collective thrust carries ``thrust_fraction`` of
                 the weight (default :data:`GROUND_THRUST_FRACTION`): the tilted thrust pushes the cage along the
                 ground (paper section V, Figs. 12, 15-17);
``wall-hit``     fly level at ``z_ref_m`` into the wall found along the axis whose attitude the hit disturbs (roll:
                 +y, pitch and yaw: +x, from the scene's origin), arriving at ``speed_m_s`` (the launch speed
                 makes up for the drag) at ``wall_angle_deg`` from the wall's normal, after a run-up of about
                 1 s (shorter where the scene leaves less room; ``contact_scenarios._place_at_wall``).

Any kind may carry its own commanded-axis reference, ``reference`` (:class:`Reference`; TOML table
``[scenario.reference]``): ``segments`` (hold / ramp / sine pieces) or ``t_s`` + ``angle_deg`` samples
(linearly interpolated); it replaces the kind's built-in reference. ``initial_attitude_sd_deg`` and
``initial_rate_sd_deg_s`` draw a small initial attitude / body-rate offset from the seed (Table IV's trials
vary it; 0 = start level at rest).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from ..errors import ConfigError
from ..ranges import check_ranges, ranged
from .vehicle import MAX_TIME_S, Disturbance, Wind

KINDS = ("hover", "step", "tracking", "disturbance", "ground-roll", "wall-hit")
CONTACT_KINDS = ("ground-roll", "wall-hit")  # need a scene with a floor / a wall (the MuJoCo backend)
#: ground-roll's default share of the weight the thrust carries: the floor takes 20 % (a firm contact) and the
#: tilted thrust, 0.8 m g tan(10-15 deg) = 1.8-2.7 N, beats the sliding friction mu 0.2 m g (0.75-1.5 N with the
#: default surfaces) at the paper's targets on every surface, so the cage moves
GROUND_THRUST_FRACTION = 0.8
AXES = ("roll", "pitch", "yaw")
TRACKING_PROFILES = ("fixed", "random-steps")
SEGMENT_KINDS = ("hold", "ramp", "sine")
_MAX_ANGLE_DEG = 80.0


@dataclass(frozen=True)
class Segment:
    """One piece of a reference, ``duration_s`` long, starting where the previous piece ends.

    ``hold``: ``angle_deg`` (a step when it differs from the previous end); ``ramp``: linear from the previous
    end to ``angle_deg``; ``sine``: ``angle_deg + amplitude_deg sin(2 pi frequency_hz tau + phase_deg)``,
    ``tau`` the time since the piece began.
    """

    kind: str
    duration_s: float = ranged(lo=0.0, hi=MAX_TIME_S, unit="s", lo_open=True)
    angle_deg: float = ranged(0.0, -_MAX_ANGLE_DEG, _MAX_ANGLE_DEG, "deg")
    amplitude_deg: float = ranged(0.0, -_MAX_ANGLE_DEG, _MAX_ANGLE_DEG, "deg")
    frequency_hz: float = ranged(0.0, 0.0, 1000.0, "Hz")  # far above any attitude loop's bandwidth
    phase_deg: float = ranged(0.0, -3600.0, 3600.0, "deg")

    def __post_init__(self) -> None:
        if self.kind not in SEGMENT_KINDS:
            raise ConfigError(f"unknown reference segment kind '{self.kind}' (known: {', '.join(SEGMENT_KINDS)})")
        check_ranges(self, "reference segment")
        for name in ("duration_s", "angle_deg", "amplitude_deg", "frequency_hz", "phase_deg"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(f"reference segment {name} must be a finite number, got {v!r}")
        if self.duration_s <= 0:
            raise ConfigError(f"reference segment duration_s must be > 0, got {self.duration_s}")
        if self.frequency_hz < 0:
            raise ConfigError(f"reference segment frequency_hz must be >= 0, got {self.frequency_hz}")
        peak = abs(self.angle_deg) + (abs(self.amplitude_deg) if self.kind == "sine" else 0.0)
        if peak > _MAX_ANGLE_DEG:
            raise ConfigError(f"reference segment reaches {peak:g} deg, beyond +-{_MAX_ANGLE_DEG:g} deg")

    def to_dict(self) -> dict:
        out = {"kind": self.kind, "duration_s": float(self.duration_s), "angle_deg": float(self.angle_deg)}
        if self.kind == "sine":
            out.update(amplitude_deg=float(self.amplitude_deg), frequency_hz=float(self.frequency_hz),
                       phase_deg=float(self.phase_deg))
        return out


@dataclass(frozen=True)
class Reference:
    """The commanded axis's reference angle as a function of time: ``segments`` or samples (``t_s``,
    ``angle_deg``: strictly increasing times, linear interpolation, held before the first and after the last
    sample). Segments start at t = 0 from level (0 deg); after the last one the reference holds its end value,
    or the whole sequence repeats (``repeat``)."""

    segments: tuple[Segment, ...] = ()
    t_s: tuple[float, ...] = ranged((), 0.0, MAX_TIME_S, "s")
    angle_deg: tuple[float, ...] = ranged((), -_MAX_ANGLE_DEG, _MAX_ANGLE_DEG, "deg")
    repeat: bool = False

    def __post_init__(self) -> None:
        if bool(self.segments) == bool(self.t_s or self.angle_deg):
            raise ConfigError("scenario reference needs either segments or samples (t_s and angle_deg), not both")
        if not isinstance(self.repeat, bool):
            raise ConfigError(f"scenario reference repeat must be true or false, got {self.repeat!r}")
        check_ranges(self, "scenario reference")
        if self.segments:
            self._compile_segments()
            return
        t = np.asarray(self.t_s, dtype=float)
        a = np.asarray(self.angle_deg, dtype=float)
        if t.shape != a.shape or t.ndim != 1 or t.size == 0:
            raise ConfigError("scenario reference t_s and angle_deg must be arrays of the same length >= 1")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(a))):
            raise ConfigError("scenario reference samples must be finite numbers")
        if t[0] < 0 or np.any(np.diff(t) <= 0):
            raise ConfigError("scenario reference t_s must start at >= 0 s and increase strictly")
        if np.max(np.abs(a)) > _MAX_ANGLE_DEG:
            raise ConfigError(f"scenario reference angle reaches {np.max(np.abs(a)):g} deg, "
                              f"beyond +-{_MAX_ANGLE_DEG:g} deg")
        object.__setattr__(self, "_tab", (t, np.radians(a)))

    def _compile_segments(self) -> None:
        n = len(self.segments)
        start, dur, a0, a1 = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
        amp, w, ph, kind = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n, dtype=int)
        t, prev = 0.0, 0.0
        for i, sg in enumerate(self.segments):
            start[i], dur[i], a0[i], a1[i] = t, sg.duration_s, prev, math.radians(sg.angle_deg)
            amp[i], w[i], ph[i] = math.radians(sg.amplitude_deg), 2 * math.pi * sg.frequency_hz, math.radians(
                sg.phase_deg)
            kind[i] = SEGMENT_KINDS.index(sg.kind)
            t += sg.duration_s
            prev = a1[i] + (amp[i] * math.sin(w[i] * dur[i] + ph[i]) if sg.kind == "sine" else 0.0)
        object.__setattr__(self, "_seg", (start, dur, a0, a1, amp, w, ph, kind, t, prev))

    @property
    def total_s(self) -> float:
        return float(self._seg[8]) if self.segments else float(self.t_s[-1])

    def angle_rad(self, t_s: np.ndarray) -> np.ndarray:
        """Reference angle (rad) at the times ``t_s`` (any shape)."""
        t = np.asarray(t_s, dtype=float)
        if not self.segments:
            tt, aa = self._tab
            return np.interp(t, tt, aa)
        start, dur, a0, a1, amp, w, ph, kind, total, end = self._seg
        if self.repeat:
            t = np.mod(t, total)
        i = np.clip(np.searchsorted(start, t, side="right") - 1, 0, start.size - 1)
        tau = np.clip(t - start[i], 0.0, dur[i])
        k = kind[i]
        val = np.where(k == 0, a1[i], np.where(k == 1, a0[i] + (a1[i] - a0[i]) * (tau / dur[i]),
                                                a1[i] + amp[i] * np.sin(w[i] * tau + ph[i])))
        return np.where(t >= total, end, val)

    def steps(self, until_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(times s, target angles rad) of the steps (a hold that starts away from the previous end)."""
        if not self.segments:
            return np.zeros(0), np.zeros(0)
        start, _, a0, a1, *_rest = self._seg
        total = self._seg[8]
        is_step = np.array([sg.kind == "hold" for sg in self.segments]) & (np.abs(a1 - a0) > 1e-12)
        times, vals = start[is_step], a1[is_step]
        if self.repeat and times.size:
            reps = int(math.ceil(until_s / total))
            times = np.concatenate([times + r * total for r in range(reps)])
            vals = np.tile(vals, reps)
        keep = times < until_s
        return times[keep], vals[keep]

    def to_dict(self) -> dict:
        if self.segments:
            return {"repeat": self.repeat, "segments": [sg.to_dict() for sg in self.segments]}
        return {"repeat": self.repeat, "t_s": [float(v) for v in self.t_s],
                "angle_deg": [float(v) for v in self.angle_deg]}

    @classmethod
    def from_dict(cls, data) -> Reference:
        if not isinstance(data, dict):
            raise ConfigError(f"scenario reference must be a table, got {data!r}")
        unknown = set(data) - {"segments", "t_s", "angle_deg", "repeat"}
        if unknown:
            raise ConfigError(f"unknown scenario reference key(s): {', '.join(sorted(unknown))}")
        segs = data.get("segments", [])
        if not isinstance(segs, list) or not all(isinstance(d, dict) for d in segs):
            raise ConfigError("scenario reference segments must be an array of tables")
        names = {f.name for f in fields(Segment)}
        out = []
        for d in segs:
            bad = set(d) - names
            if bad:
                raise ConfigError(f"unknown reference segment key(s): {', '.join(sorted(bad))}")
            if "kind" not in d or "duration_s" not in d:
                raise ConfigError("every reference segment needs kind and duration_s")
            out.append(Segment(**d))
        for k in ("t_s", "angle_deg"):
            v = data.get(k, [])
            if not isinstance(v, list) or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
                raise ConfigError(f"scenario reference {k} must be an array of numbers")
        return cls(segments=tuple(out), t_s=tuple(float(x) for x in data.get("t_s", [])),
                   angle_deg=tuple(float(x) for x in data.get("angle_deg", [])), repeat=data.get("repeat", False))


#: Table IV's default trajectory (``tracking_profile = "fixed"``): 10-15 deg steps, holds and ramps over 12 s,
#: repeated; the same in every trial (the paper's Figs. 12 and 17 show 10-15 deg targets)
FIXED_TRACKING_PROFILE = Reference(segments=(
    Segment("hold", 0.5, 0.0),
    Segment("hold", 2.5, 15.0),
    Segment("ramp", 1.0, -10.0),
    Segment("hold", 2.0, -10.0),
    Segment("hold", 2.5, 10.0),
    Segment("ramp", 1.5, -15.0),
    Segment("hold", 1.5, -15.0),
    Segment("ramp", 0.5, 0.0),
), repeat=True)


@dataclass(frozen=True)
class Scenario:
    kind: str = "step"
    axis: str = "roll"
    angle_deg: float = ranged(30.0, -_MAX_ANGLE_DEG, _MAX_ANGLE_DEG, "deg")
    duration_s: float = ranged(5.0, 0.0, MAX_TIME_S, "s", lo_open=True)
    # command latency outer -> flight controller (DESIGN.md default placement)
    latency_s: float = ranged(0.0, 0.0, 1.0, "s")
    # probability a command packet is lost (hold-last on the flight controller)
    loss: float = ranged(0.0, 0.0, 1.0, hi_open=True)
    seed: int = ranged(0, 0, 2**63 - 1, integer=True)
    step_time_s: float = ranged(0.5, 0.0, MAX_TIME_S, "s")
    z_ref_m: float = ranged(1.0, -1000.0, 1000.0, "m")
    mass_scale: float = ranged(1.0, 0.1, 10.0)  # plant only (Table IV)
    drag_scale: float = ranged(1.0, 0.0, 100.0, lo_open=True)  # plant only (Table IV)
    tracking_hold_s: tuple[float, float] = ranged((1.0, 2.0), 0.0, MAX_TIME_S, "s", lo_open=True)
    tracking_profile: str = "fixed"
    reference: Reference | None = None  # the commanded axis's own reference (replaces the kind's)
    # seeded initial roll / pitch / yaw offset, SD per axis
    initial_attitude_sd_deg: float = ranged(0.0, 0.0, 10.0, "deg")
    initial_rate_sd_deg_s: float = ranged(0.0, 0.0, 60.0, "deg/s")  # seeded initial body-rate offset, SD per axis
    disturbance_time_s: float = ranged(1.0, 0.0, MAX_TIME_S, "s")
    disturbance_rate_deg_s: float = ranged(120.0, -3600.0, 3600.0, "deg/s")  # 10 turns a second
    battery_soc_initial: float | None = ranged(None, 0.0, 1.0)  # None: as in the params
    # collective thrust as a share of the hover thrust (tilt-compensated), replacing the altitude hold;
    # None: altitude hold (ground-roll: GROUND_THRUST_FRACTION)
    thrust_fraction: float | None = ranged(None, 0.0, 2.0)
    speed_m_s: float = ranged(2.0, 0.01, 20.0, "m/s")  # wall-hit impact speed (20 m/s: a racer)
    wall_angle_deg: float = ranged(0.0, -80.0, 80.0, "deg")  # wall-hit approach, from head-on
    wind: Wind = field(default_factory=Wind)
    disturbances: tuple[Disturbance, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"unknown scenario '{self.kind}' (known: {', '.join(KINDS)})")
        if self.axis not in AXES:
            raise ConfigError(f"unknown axis '{self.axis}' (known: {', '.join(AXES)})")
        if not isinstance(self.tracking_hold_s, tuple | list) or len(self.tracking_hold_s) != 2:
            raise ConfigError("tracking_hold_s must be (min, max) with 0 < min <= max")
        check_ranges(self, "scenario")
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
        if self.tracking_profile not in TRACKING_PROFILES:
            raise ConfigError(f"unknown tracking_profile '{self.tracking_profile}' "
                              f"(known: {', '.join(TRACKING_PROFILES)})")
        if self.kind == "wall-hit" and self.thrust_fraction is not None:
            raise ConfigError("wall-hit flies level on the altitude hold: thrust_fraction does not apply to it")
        if self.reference is not None and not isinstance(self.reference, Reference):
            raise ConfigError("scenario reference must be a sim.scenarios.Reference")
        for name, cap in (("initial_attitude_sd_deg", 10.0), ("initial_rate_sd_deg_s", 60.0)):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v <= cap):
                raise ConfigError(f"{name} must be in [0, {cap:g}], got {v}")

    @property
    def effective_thrust_fraction(self) -> float | None:
        """The thrust share the run commands (None: the controller's altitude hold)."""
        if self.thrust_fraction is not None:
            return self.thrust_fraction
        return GROUND_THRUST_FRACTION if self.kind == "ground-roll" else None

    def angle_reference(self) -> Reference | None:
        """The commanded axis's reference as a :class:`Reference`, or None where it is the held step schedule."""
        if self.reference is not None:
            return self.reference
        if self.kind == "tracking" and self.tracking_profile == "fixed":
            return FIXED_TRACKING_PROFILE
        return None

    def initial_offsets(self) -> tuple[np.ndarray, np.ndarray]:
        """(attitude rad (3,), body rates rad/s (3,)): the seeded initial-state offset (zeros when the SDs are 0)."""
        if self.initial_attitude_sd_deg == 0 and self.initial_rate_sd_deg_s == 0:
            return np.zeros(3), np.zeros(3)
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0x1D17]))
        z = rng.standard_normal(6)
        return (np.radians(self.initial_attitude_sd_deg) * z[:3], np.radians(self.initial_rate_sd_deg_s) * z[3:])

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
        ref = self.angle_reference()
        if ref is not None:
            return ref.steps(self.duration_s)
        if self.kind in ("step", "ground-roll"):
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
        ref = np.zeros((t.size, 4))
        ref[:, 0] = self.z_ref_m
        traj = self.angle_reference()
        if traj is not None:
            ref[:, 1 + self.axis_index] = traj.angle_rad(t)
            return ref[0] if np.ndim(t_s) == 0 else ref
        times, vals = self.step_schedule()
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
            elif isinstance(v, Reference):
                v = v.to_dict()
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
            if "reference" in data and data["reference"] is not None:
                data["reference"] = Reference.from_dict(data["reference"])
            if "tracking_hold_s" in data:
                data["tracking_hold_s"] = tuple(data["tracking_hold_s"])
            for k in ("angle_deg", "duration_s", "latency_s", "loss", "step_time_s", "z_ref_m", "mass_scale",
                      "drag_scale", "disturbance_time_s", "disturbance_rate_deg_s", "initial_attitude_sd_deg",
                      "initial_rate_sd_deg_s", "thrust_fraction", "speed_m_s", "wall_angle_deg"):
                if k in data and isinstance(data[k], int) and not isinstance(data[k], bool):
                    data[k] = float(data[k])  # TOML integers are fine where a float is expected
                elif k in data and not isinstance(data[k], float) and not (k == "thrust_fraction" and data[k] is None):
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
    wind, dists, ref = d.pop("wind"), d.pop("disturbances"), d.pop("reference")
    lines = ["[scenario]"] + [f"{k} = {fmt(v)}" for k, v in d.items() if v is not None]
    lines += ["", "[scenario.wind]"] + [f"{k} = {fmt(v)}" for k, v in wind.items()]
    for dist in dists:
        lines += ["", "[[scenario.disturbances]]"] + [f"{k} = {fmt(v)}" for k, v in dist.items()]
    if ref is not None:
        segs = ref.pop("segments", [])
        lines += ["", "[scenario.reference]"] + [f"{k} = {fmt(v)}" for k, v in ref.items()]
        for seg in segs:
            lines += ["", "[[scenario.reference.segments]]"] + [f"{k} = {fmt(v)}" for k, v in seg.items()]
    return "\n".join(lines) + "\n"
