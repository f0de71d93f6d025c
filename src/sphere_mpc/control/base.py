"""The one contract every outer (PC-side) controller implements: PID, MPC, MPC-PID and what comes later.

The outer controller runs at ``timing.outer_rate_hz`` (100 Hz). Each cycle it gets the flight controller's
latest (filtered) measurement and the reference (now, or over the future times it asks for: the preview
contract below), and returns a :class:`Command` for the flight
controller: desired body rates plus collective thrust (``RATES``, flown by the 200 Hz rate PID whose gains
the controller names), or torques plus thrust (``TORQUES``, straight to the mixer: variant ``mpc``).

Preview (Algorithm 2 line 14, ``rbar``): a controller names the future times it wants the reference at in
:attr:`Controller.preview_offsets_s`, offsets in seconds from the cycle's ``t_s`` (read after
``set_input_delay``, which may move them). Empty: it wants the reference now only. The caller (the simulator,
the ground station) then passes ``update`` a ``(K, 4)`` array whose row k is the reference at
``t_s + preview_offsets_s[k]`` (yaw continuous over the rows, not wrapped); a ``(4,)`` reference always stays
valid and means "this value, held over the whole future". :func:`preview_offsets` reads the attribute of any
controller (empty where it has none).

Conventions: SI units, radians; Euler angles are ZYX (yaw, pitch, roll) of the body-to-world rotation,
given as ``[roll, pitch, yaw]``; body rates ``[p, q, r]`` in the body frame; z up (altitude).
"""

from __future__ import annotations

import enum
import math
import numbers
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from ..errors import ConfigError
from ..params import PidGains

#: the largest command latency (s) a controller accepts in :meth:`Controller.set_input_delay`: ten times the
#: worst link the studies fly (100 ms), and small enough that the delay predictor's command buffer (sized from
#: it and the outer rate) always holds every command still in effect. More is refused in one line.
MAX_INPUT_DELAY_S = 1.0
#: the largest |time stamp| (s) a controller accepts (``t_s`` and ``Measurement.t_s``): 31 years of flight time;
#: beyond it differences of time stamps overflow the nanosecond keys of the delay predictor
MAX_TIME_S = 1e9
#: the measured altitude (m) and vertical rate (m/s) a controller accepts, in magnitude: far beyond any flight
#: of this vehicle; a larger value is a broken sensor (the controllers would plan from it)
MAX_ALTITUDE_M = 1e4
MAX_VERTICAL_RATE_M_S = 100.0


def finite_real(x) -> float | None:
    """``x`` as a float if it is a finite real number (bool excluded), else None; never raises."""
    if type(x) is float:  # the usual case, every cycle
        return x if math.isfinite(x) else None
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        return None
    try:
        f = float(x)
    except (OverflowError, TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def time_problem(t_s) -> str | None:
    """Why ``t_s`` is not a usable time stamp (not a finite real within +-:data:`MAX_TIME_S`), or None."""
    f = finite_real(t_s)
    if f is None or abs(f) > MAX_TIME_S:
        return f"time stamp not a finite number within +-{MAX_TIME_S:g} s ({t_s!r:.40})"
    return None


def check_input_delay(delay_s) -> float:
    """``delay_s`` as a float if it is a latency a controller accepts, else ConfigError (one line). Every
    controller's ``set_input_delay`` calls it before it changes anything, so a refused delay changes nothing."""
    f = finite_real(delay_s)
    if f is None or not 0.0 <= f <= MAX_INPUT_DELAY_S:
        raise ConfigError(f"input delay must be a number in [0, {MAX_INPUT_DELAY_S:g}] s, got {delay_s!r:.40}")
    return f


def measurement_problem(measurement) -> str | None:
    """:meth:`Measurement.problem`, also for an object that is not a Measurement (never raises)."""
    if not isinstance(measurement, Measurement):
        return f"not a Measurement ({type(measurement).__name__})"
    return measurement.problem()


def applied_torque(measurement) -> np.ndarray | None:
    """The measurement's applied torques as a finite (3,) float array, or None when not reported or not usable
    (wrong shape or type, non-finite): the controllers then use the torques they planned."""
    tau = measurement.applied_torque_nm
    if tau is None:
        return None
    if type(tau) is not np.ndarray or tau.dtype != np.float64:
        try:
            tau = np.asarray(tau, dtype=float)
        except (TypeError, ValueError, OverflowError):
            return None
    if tau.shape != (3,) or not math.isfinite(tau.dot(tau)):
        return None
    return tau


def as_reference(reference, n_preview: int) -> tuple[np.ndarray | None, str | None]:
    """``(reference as a float array, None)`` if it is a finite ``(4,)`` or (``n_preview`` > 0) ``(n_preview, 4)``
    array, else ``(None, why)``; never raises."""
    ref = reference
    if type(ref) is not np.ndarray or ref.dtype != np.float64:
        try:
            ref = np.asarray(reference, dtype=float)
        except (TypeError, ValueError, OverflowError):
            return None, f"reference not numeric ({type(reference).__name__})"
    if not (ref.shape == (4,) or (n_preview and ref.shape == (n_preview, 4))):
        return None, f"reference not a [z, roll, pitch, yaw] now or over the preview (shape {ref.shape})"
    if not math.isfinite(ref.sum()):
        return None, "reference not finite (or too large)"
    return ref, None


class CommandMode(enum.IntEnum):
    RATES = 0  # setpoint = desired body rates (rad/s), flown by the flight controller's rate PID
    TORQUES = 1  # setpoint = body torques (N m), straight to the mixer


class Measurement(NamedTuple):
    """What the flight controller reports to the outer loop (after its 10 ms low-pass).

    Immutable (a NamedTuple: built every outer cycle, so it must be cheap).
    """

    t_s: float
    euler_rad: np.ndarray  # (3,) roll, pitch, yaw
    rates_rad_s: np.ndarray  # (3,) body rates p, q, r
    z_m: float  # altitude, up
    vz_m_s: float  # vertical rate, up
    voltage_v: float  # battery voltage
    #: (3,) body torques the flight controller's rate loop (or the torque pass-through) applied last, N m; None when
    #: not reported (Algorithm 2's residual then falls back to the MPC's planned torques)
    applied_torque_nm: np.ndarray | None = None

    def problem(self, max_angle_rad: float = math.pi, max_rate_rad_s: float = 50.0) -> str | None:
        """Why this measurement must not be used (malformed, non-finite or out of range, its time stamp
        included: :func:`time_problem`), or None if it is fine. Never raises."""
        # plain floats: this runs every outer cycle and numpy's per-call overhead would dominate
        try:
            e0, e1, e2 = self.euler_rad.tolist()
            p, q, r = self.rates_rad_s.tolist()
            s = e0 + e1 + e2 + p + q + r + self.z_m + self.vz_m_s + self.voltage_v
            finite = math.isfinite(s)
        except (AttributeError, TypeError, ValueError, OverflowError):
            return "malformed measurement (each field a real number, angles and rates float arrays of shape (3,))"
        if not finite:
            vals = (e0, e1, e2, p, q, r, self.z_m, self.vz_m_s, self.voltage_v)
            if any(finite_real(v) is None for v in vals):
                return "non-finite sensor value"
            return "sensor values too large"
        why = time_problem(self.t_s)
        if why is not None:
            return f"measurement {why}"
        if abs(e0) > max_angle_rad or abs(e1) > max_angle_rad:
            return "attitude out of range"
        if abs(p) > max_rate_rad_s or abs(q) > max_rate_rad_s or abs(r) > max_rate_rad_s:
            return f"body rate above {max_rate_rad_s} rad/s"
        if abs(self.z_m) > MAX_ALTITUDE_M or abs(self.vz_m_s) > MAX_VERTICAL_RATE_M_S:
            return f"altitude or vertical rate beyond {MAX_ALTITUDE_M:g} m, {MAX_VERTICAL_RATE_M_S:g} m/s"
        if not 0.0 < self.voltage_v < 100.0:
            return "battery voltage out of range"
        return None


class Command(NamedTuple):
    """Setpoint for the flight controller (immutable; ``cmd._replace(thrust_n=...)`` for a copy)."""

    mode: CommandMode
    setpoint: np.ndarray  # (3,) desired body rates rad/s (RATES) or torques N m (TORQUES)
    thrust_n: float  # collective thrust, N

    def as_array(self) -> np.ndarray:
        """[mode, s0, s1, s2, thrust_n] as float64 (the simulator's and the link's packet payload)."""
        return np.array([float(self.mode), *self.setpoint, self.thrust_n], dtype=float)


@dataclass
class ControllerStats:
    """Counters every controller keeps (reported in the CLI JSON)."""

    solve_times_s: list[float] = field(default_factory=list)
    fallbacks: int = 0
    rejected_measurements: int = 0
    events: list[str] = field(default_factory=list)

    def log(self, t_s: float, what: str) -> None:
        if len(self.events) < 1000:  # bounded: a long run with a bad sensor must not grow without limit
            f = finite_real(t_s)  # a refused call logs its time stamp too, whatever it is
            self.events.append(f"t={f:.3f}s {what}" if f is not None else f"t={t_s!r:.40} {what}")


@runtime_checkable
class Controller(Protocol):
    """Outer-loop controller contract. See the module docstring."""

    name: str
    #: gains of the flight controller's 200 Hz rate loop (roll, pitch, yaw) when mode is RATES, else None
    inner_rate_gains: tuple[PidGains, PidGains, PidGains] | None
    #: whether the flight controller scales its commands by the battery voltage (eq. 12); the simulator and the
    #: ground station (a vehicle parameter set before the flight) read it
    voltage_compensation: bool
    stats: ControllerStats
    #: offsets (s, shape (K,)) from ``t_s`` of the reference rows ``update`` wants; empty: the reference now only
    preview_offsets_s: np.ndarray

    def reset(self) -> None:
        """Forget all internal state (integrators, buffers, warm starts)."""

    def set_input_delay(self, delay_s: float) -> None:
        """Tell the controller the command latency to the flight controller (configured or measured): a number
        in [0, :data:`MAX_INPUT_DELAY_S`] s (:func:`check_input_delay`), else ConfigError and nothing changes."""

    def update(self, t_s: float, measurement: Measurement, reference: np.ndarray) -> Command:
        """One outer-loop cycle. ``reference`` is ``[z_m, roll, pitch, yaw]`` (rad): (4,) now and held, or
        (K, 4) with row k at ``t_s + preview_offsets_s[k]``.

        Never raises on its inputs: a call it cannot use (``t_s`` refused by :func:`time_problem`, a measurement
        :meth:`Measurement.problem` refuses, a malformed reference) is counted in
        ``stats.rejected_measurements``, logged, changes no other state and returns the last command (the hover
        command before the first); the next good call is served as if the refused one had not happened."""


NO_PREVIEW = np.zeros(0)
NO_PREVIEW.flags.writeable = False


def preview_offsets(controller) -> np.ndarray:
    """The controller's :attr:`Controller.preview_offsets_s` as a float array (empty when it has none)."""
    off = getattr(controller, "preview_offsets_s", None)
    return NO_PREVIEW if off is None else np.asarray(off, dtype=float).reshape(-1)
