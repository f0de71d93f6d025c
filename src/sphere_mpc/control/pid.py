"""The paper's baseline: dual-loop cascaded PID (Table III "PID"), angle loop on the PC side.

The angle loop runs here at the outer rate and sends desired body rates; the rate loop runs on the
flight controller at 200 Hz with :attr:`PidController.inner_rate_gains` (``sim.kernel.inner_loop``, the
same discrete law as :class:`DiscretePid`). Gains are per sample (DESIGN.md): ``u = kp e + ki sum(e) +
kd (e_k - e_{k-1})``, radians in, rad/s out, anti-windup by conditional integration plus a clamp,
derivative low-pass filtered and taken on the measurement (no kick on setpoint steps).

Altitude hold (not in the paper) gives the collective thrust: ``m g + kp e + ki int(e) - kd z_dot``,
tilt-compensated by ``1 / (cos(roll) cos(pitch))`` as DESIGN.md recommends for every controller.
Plain Python floats on purpose: at three axes numpy's per-call overhead would dominate.
"""

from __future__ import annotations

import math

import numpy as np

from ..params import Params, PidGains
from .base import Command, CommandMode, ControllerStats, Measurement


class DiscretePid:
    """One axis of a discrete per-sample PID with anti-windup, output limit and filtered derivative."""

    def __init__(self, gains: PidGains, *, output_limit: float, integral_limit: float,
                 derivative_alpha: float = 1.0, derivative_on_measurement: bool = True) -> None:
        self.gains = gains
        self.output_limit = output_limit
        self.integral_limit = integral_limit
        self.derivative_alpha = derivative_alpha
        self.derivative_on_measurement = derivative_on_measurement
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self.prev = None
        self.d_filtered = 0.0

    def update(self, setpoint: float, measured: float, error: float | None = None) -> float:
        """One sample. ``error`` overrides ``setpoint - measured`` (e.g. for a wrapped yaw error)."""
        g = self.gains
        e = setpoint - measured if error is None else error
        sig = -measured if self.derivative_on_measurement else e
        prev = sig if self.prev is None else self.prev
        self.prev = sig
        d = self.d_filtered = self.d_filtered + self.derivative_alpha * (g.kd * (sig - prev) - self.d_filtered)
        lim = self.output_limit
        p = g.kp * e
        u = p + self.integral + d
        if not ((u >= lim and e > 0.0) or (u <= -lim and e < 0.0)):
            i = self.integral + g.ki * e
            ilim = self.integral_limit
            self.integral = ilim if i > ilim else (-ilim if i < -ilim else i)
            u = p + self.integral + d
        return lim if u > lim else (-lim if u < -lim else u)


def wrap_angle(a: float) -> float:
    """Wrap an angle (rad) to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class AltitudeHold:
    """Collective thrust for altitude hold, tilt-compensated (shared by every controller)."""

    def __init__(self, params: Params) -> None:
        self.params = params
        self.dt_s = 1.0 / params.timing.outer_rate_hz
        self.reset()

    def reset(self) -> None:
        self.integral_n = 0.0

    def update(self, z_ref_m: float, m: Measurement) -> float:
        pid = self.params.pid
        e = z_ref_m - m.z_m
        lim = pid.altitude_integral_limit_n
        self.integral_n = min(max(self.integral_n + pid.altitude_ki_n_m_s * e * self.dt_s, -lim), lim)
        thrust = (self.params.vehicle.hover_thrust_n + pid.altitude_kp_n_m * e + self.integral_n
                  - pid.altitude_kd_n_s_m * m.vz_m_s)
        roll, pitch, _ = m.euler_rad.tolist()
        return tilt_compensate(self.params, thrust, roll, pitch)


def tilt_compensate(params: Params, thrust_n: float, roll_rad: float, pitch_rad: float) -> float:
    """Divide the vertical thrust by cos(roll) cos(pitch) (bounded at 60 deg tilt), clip to the rotors."""
    if params.pid.tilt_compensation:
        c = max(math.cos(roll_rad) * math.cos(pitch_rad), 0.5)
        thrust_n /= c
    v = params.vehicle
    return min(max(thrust_n, 4 * v.rotor_thrust_min_n), 4 * v.rotor_thrust_max_n)


class PidController:
    """Cascaded PID baseline. Implements :class:`~sphere_mpc.control.base.Controller`."""

    name = "pid"
    voltage_compensation = True

    def __init__(self, params: Params, *, voltage_compensation: bool = True, label: str = "pid") -> None:
        self.params = params
        self.name = label
        self.voltage_compensation = voltage_compensation
        pid = params.pid
        self.inner_rate_gains = pid.rate_gains
        fc = pid.derivative_filter_hz
        alpha = 1.0 - math.exp(-2 * math.pi * fc / params.timing.outer_rate_hz) if fc > 0 else 1.0
        self.axes = [DiscretePid(g, output_limit=pid.rate_limit_rad_s, integral_limit=pid.angle_integral_limit,
                                 derivative_alpha=alpha, derivative_on_measurement=pid.derivative_on_measurement)
                     for g in pid.angle_gains]
        self.altitude = AltitudeHold(params)
        self.stats = ControllerStats()
        self._last = Command(CommandMode.RATES, np.zeros(3), params.vehicle.hover_thrust_n)

    def reset(self) -> None:
        for a in self.axes:
            a.reset()
        self.altitude.reset()
        self.stats = ControllerStats()
        self._last = Command(CommandMode.RATES, np.zeros(3), self.params.vehicle.hover_thrust_n)

    def set_input_delay(self, delay_s: float) -> None:
        """The PID does not compensate delay (the paper's baseline); accepted for the common contract."""

    def update(self, t_s: float, measurement: Measurement, reference: np.ndarray) -> Command:
        why = measurement.problem()
        if why is not None:
            self.stats.rejected_measurements += 1
            self.stats.log(t_s, f"measurement rejected: {why}; holding last command")
            return self._last
        e0, e1, e2 = measurement.euler_rad.tolist()
        _, ref_roll, ref_pitch, ref_yaw = reference.tolist()
        r0 = self.axes[0].update(ref_roll, e0)
        r1 = self.axes[1].update(ref_pitch, e1)
        r2 = self.axes[2].update(ref_yaw, e2, error=wrap_angle(ref_yaw - e2))
        thrust = self.altitude.update(reference[0], measurement)
        self._last = Command(CommandMode.RATES, np.array([r0, r1, r2]), thrust)
        return self._last
