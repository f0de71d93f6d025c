"""The paper's baseline: dual-loop cascaded PID (Table III "PID"), angle loop on the PC side.

The angle loop runs here at the outer rate and sends desired body rates; the rate loop runs on the
flight controller at 200 Hz with :attr:`PidController.inner_rate_gains` (``sim.kernel.inner_loop``, the
same compiled :func:`pid_law`). Gains are per sample (DESIGN.md): ``u = kp e + ki sum(e) +
kd (e_k - e_{k-1})``, radians in, rad/s out, anti-windup by conditional integration plus a clamp,
derivative low-pass filtered and taken on the measurement (no kick on setpoint steps).

Altitude hold (not in the paper) gives the collective thrust: ``m g + kp e + ki int(e) - kd z_dot``,
tilt-compensated by ``1 / (cos(roll) cos(pitch))`` as DESIGN.md recommends for every controller.
Plain Python floats on purpose: at three axes numpy's per-call overhead would dominate.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..params import Params, PidGains
from .base import (
    NO_PREVIEW,
    Command,
    CommandMode,
    ControllerStats,
    Measurement,
    as_reference,
    check_input_delay,
    measurement_problem,
    time_problem,
)


@numba.njit(cache=True, error_model="numpy")
def pid_law(state, e, y, kp, ki, kd, lim, ilim, dalpha, dmeas):
    """One sample of the discrete per-sample PID; mutates ``state`` = [integral, prev, d_filtered, started].

    ``u = kp e + I + D`` with ``I += ki e`` only while the output is not saturated in the error's
    direction (conditional integration) and clamped to +-``ilim``; ``D`` is ``kd`` times the change of
    ``-y`` (derivative on measurement, ``dmeas`` true) or of ``e``, through a first-order filter with
    gain ``dalpha``; the output is clamped to +-``lim``. The flight controller's 200 Hz rate loop
    (``sim.kernel.inner_loop``) and the PC-side angle loop both call this one function.
    """
    sig = -y if dmeas else e
    if state[3] < 0.5:
        state[1] = sig
        state[3] = 1.0
    state[2] += dalpha * (kd * (sig - state[1]) - state[2])
    state[1] = sig
    p = kp * e
    u = p + state[0] + state[2]
    if not ((u >= lim and e > 0.0) or (u <= -lim and e < 0.0)):
        state[0] = min(max(state[0] + ki * e, -ilim), ilim)
        u = p + state[0] + state[2]
    return min(max(u, -lim), lim)


@numba.njit(cache=True, error_model="numpy")
def pid3(states, gains, lim, ilim, dalpha, dmeas, e0, e1, e2, y0, y1, y2):
    """:func:`pid_law` on three axes at once (one compiled call per cycle instead of three)."""
    u0 = pid_law(states[0], e0, y0, gains[0, 0], gains[0, 1], gains[0, 2], lim, ilim, dalpha, dmeas)
    u1 = pid_law(states[1], e1, y1, gains[1, 0], gains[1, 1], gains[1, 2], lim, ilim, dalpha, dmeas)
    u2 = pid_law(states[2], e2, y2, gains[2, 0], gains[2, 1], gains[2, 2], lim, ilim, dalpha, dmeas)
    return u0, u1, u2


class DiscretePid:
    """One axis of :func:`pid_law` with its state (for scripts and tests)."""

    def __init__(self, gains: PidGains, *, output_limit: float, integral_limit: float,
                 derivative_alpha: float = 1.0, derivative_on_measurement: bool = True) -> None:
        self.gains = gains
        self.output_limit = output_limit
        self.integral_limit = integral_limit
        self.derivative_alpha = derivative_alpha
        self.derivative_on_measurement = derivative_on_measurement
        self.state = np.zeros(4)

    def reset(self) -> None:
        self.state[:] = 0.0

    @property
    def integral(self) -> float:
        return float(self.state[0])

    def update(self, setpoint: float, measured: float, error: float | None = None) -> float:
        """One sample. ``error`` overrides ``setpoint - measured`` (e.g. for a wrapped yaw error)."""
        e = setpoint - measured if error is None else error
        g = self.gains
        return pid_law(self.state, e, measured, g.kp, g.ki, g.kd, self.output_limit, self.integral_limit,
                       self.derivative_alpha, self.derivative_on_measurement)


def wrap_angle(a: float) -> float:
    """Wrap an angle (rad) to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class AltitudeHold:
    """Collective thrust for altitude hold, tilt-compensated (shared by every controller)."""

    def __init__(self, params: Params) -> None:
        self.params = params
        self.dt_s = 1.0 / params.timing.outer_rate_hz
        pid, v = params.pid, params.vehicle
        # constants looked up once: this runs every outer cycle
        self._k = (v.hover_thrust_n, pid.altitude_kp_n_m, pid.altitude_ki_n_m_s * self.dt_s, pid.altitude_kd_n_s_m,
                   pid.altitude_integral_limit_n, pid.tilt_compensation, 4 * v.rotor_thrust_min_n,
                   4 * v.rotor_thrust_max_n)
        self.reset()

    def reset(self) -> None:
        self.integral_n = 0.0

    def thrust(self, z_ref_m: float, z_m: float, vz_m_s: float, roll_rad: float, pitch_rad: float) -> float:
        """Thrust (N) from plain floats: altitude error, vertical rate, tilt."""
        hover, kp, ki_dt, kd, lim, tilt, lo, hi = self._k
        e = z_ref_m - z_m
        i = self.integral_n + ki_dt * e
        self.integral_n = i = lim if i > lim else (-lim if i < -lim else i)
        thrust = hover + kp * e + i - kd * vz_m_s
        if tilt:
            c = math.cos(roll_rad) * math.cos(pitch_rad)
            thrust /= c if c > 0.5 else 0.5
        return lo if thrust < lo else (hi if thrust > hi else thrust)

    def update(self, z_ref_m: float, m: Measurement) -> float:
        roll, pitch, _ = m.euler_rad.tolist()
        return self.thrust(z_ref_m, m.z_m, m.vz_m_s, roll, pitch)


def tilt_compensate(params: Params, thrust_n: float, roll_rad: float, pitch_rad: float) -> float:
    """Divide the vertical thrust by cos(roll) cos(pitch) (bounded at 60 deg tilt), clip to the rotors."""
    if params.pid.tilt_compensation:
        c = max(math.cos(roll_rad) * math.cos(pitch_rad), 0.5)
        thrust_n /= c
    v = params.vehicle
    return min(max(thrust_n, 4 * v.rotor_thrust_min_n), 4 * v.rotor_thrust_max_n)


class PidController:
    """Cascaded PID baseline. Implements :class:`~sphere_mpc.control.base.Controller`.

    ``feedforward`` (registry entry ``pid-ff``; off for the paper's ``pid``): reference feedforward, the form
    of the MPC's preview a PID can use. It asks for the reference at ``t + delay`` and one outer period
    later (:attr:`preview_offsets_s`; ``delay`` from :meth:`set_input_delay`): the angle loop tracks the
    reference the command will meet when it arrives (a setpoint advanced by the known latency), and the
    reference's rate over that period is added to the desired body rates (Euler-angle rates taken as body
    rates: exact for one axis at a time near level; the sum clamped to the rate limit). On a held step the
    rate term is one period's impulse, clamped.
    """

    def __init__(self, params: Params, *, voltage_compensation: bool = True, label: str = "pid",
                 feedforward: bool = False) -> None:
        self.params = params
        self.name = label
        self.voltage_compensation = voltage_compensation
        self.feedforward = bool(feedforward)
        self._period_s = 1.0 / params.timing.outer_rate_hz
        self.preview_offsets_s = np.array([0.0, self._period_s]) if self.feedforward else NO_PREVIEW
        pid = params.pid
        self.inner_rate_gains = pid.rate_gains
        fc = pid.derivative_filter_hz
        alpha = 1.0 - math.exp(-2 * math.pi * fc / params.timing.outer_rate_hz) if fc > 0 else 1.0
        self._gains = np.array([[g.kp, g.ki, g.kd] for g in pid.angle_gains])
        self._law = (pid.rate_limit_rad_s, pid.angle_integral_limit, alpha, pid.derivative_on_measurement)
        self._states = np.zeros((3, 4))
        self._yaw_raw: float | None = None  # last measured yaw (wrapped)
        self._yaw_cont = 0.0  # the same yaw, unwrapped: the D term on -yaw must not kick at +-pi
        self.altitude = AltitudeHold(params)
        self.stats = ControllerStats()
        self._last = Command(CommandMode.RATES, np.zeros(3), params.vehicle.hover_thrust_n)

    def reset(self) -> None:
        self._states[:] = 0.0
        self._yaw_raw = None
        self._yaw_cont = 0.0
        self.altitude.reset()
        self.stats = ControllerStats()
        self._last = Command(CommandMode.RATES, np.zeros(3), self.params.vehicle.hover_thrust_n)

    def set_input_delay(self, delay_s: float) -> None:
        """The plain PID does not compensate delay (the paper's baseline); with ``feedforward`` the latency
        advances the reference it asks for. Checked (:func:`~.base.check_input_delay`) either way."""
        delay_s = check_input_delay(delay_s)
        if self.feedforward:
            self.preview_offsets_s = np.array([delay_s, delay_s + self._period_s])

    def update(self, t_s: float, measurement: Measurement, reference: np.ndarray) -> Command:
        why = time_problem(t_s) or measurement_problem(measurement)
        if why is None:
            reference, why = as_reference(reference, self.preview_offsets_s.size)
        if why is not None:
            self.stats.rejected_measurements += 1
            self.stats.log(t_s, f"measurement rejected: {why}; holding last command")
            return self._last
        ff = None
        if reference.ndim == 2:  # the preview this controller asked for: [r(t + delay), r(t + delay + period)]
            ff = (reference[1, 1:] - reference[0, 1:]) / self._period_s
            ff[2] = wrap_angle(float(reference[1, 3] - reference[0, 3])) / self._period_s
            reference = reference[0]
        e0, e1, e2 = measurement.euler_rad.tolist()
        z_ref, ref_roll, ref_pitch, ref_yaw = reference.tolist()
        self._yaw_cont = e2 if self._yaw_raw is None else self._yaw_cont + wrap_angle(e2 - self._yaw_raw)
        self._yaw_raw = e2
        rates = pid3(self._states, self._gains, *self._law, ref_roll - e0, ref_pitch - e1,
                     wrap_angle(ref_yaw - e2), e0, e1, self._yaw_cont)
        thrust = self.altitude.thrust(z_ref, measurement.z_m, measurement.vz_m_s, e0, e1)
        rates = np.array(rates)
        if ff is not None:
            lim = self._law[0]
            rates = np.clip(rates + ff, -lim, lim)
        self._last = Command(CommandMode.RATES, rates, thrust)
        return self._last
