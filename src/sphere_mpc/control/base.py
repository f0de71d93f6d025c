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
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from ..params import PidGains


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
        """Why this measurement must not be used (non-finite or out of range), or None if it is fine."""
        # plain floats: this runs every outer cycle and numpy's per-call overhead would dominate
        e0, e1, e2 = self.euler_rad.tolist()
        p, q, r = self.rates_rad_s.tolist()
        s = e0 + e1 + e2 + p + q + r + self.z_m + self.vz_m_s + self.voltage_v
        if not math.isfinite(s):
            return "non-finite sensor value"
        if abs(e0) > max_angle_rad or abs(e1) > max_angle_rad:
            return "attitude out of range"
        if abs(p) > max_rate_rad_s or abs(q) > max_rate_rad_s or abs(r) > max_rate_rad_s:
            return f"body rate above {max_rate_rad_s} rad/s"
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
            self.events.append(f"t={t_s:.3f}s {what}")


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
        """Tell the controller the command latency to the flight controller (configured or measured)."""

    def update(self, t_s: float, measurement: Measurement, reference: np.ndarray) -> Command:
        """One outer-loop cycle. ``reference`` is ``[z_m, roll, pitch, yaw]`` (rad): (4,) now and held, or
        (K, 4) with row k at ``t_s + preview_offsets_s[k]``."""


NO_PREVIEW = np.zeros(0)
NO_PREVIEW.flags.writeable = False


def preview_offsets(controller) -> np.ndarray:
    """The controller's :attr:`Controller.preview_offsets_s` as a float array (empty when it has none)."""
    off = getattr(controller, "preview_offsets_s", None)
    return NO_PREVIEW if off is None else np.asarray(off, dtype=float).reshape(-1)
