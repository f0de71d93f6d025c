"""Parameters: the paper's Table II / Table III defaults, the values it leaves out, loading and validation.

Every value carries its unit in its name and, in the comment beside it, where it comes from.
Named sets (``NAMED_SETS``): ``paper-corrected`` (the default), ``paper-table2``, which is Table II exactly
as printed (its inertia violates the triangle inequality; see ``inertia_triangle_violation``), and
``pid-tuned``: paper-corrected with the optimiser-tuned PID baseline of ``data/pid-tuned.toml``.

A TOML file given with ``--params FILE`` overrides fields of a base set (key ``base``, default
``paper-corrected``), table by table::

    base = "paper-table2"
    [vehicle]
    mass_kg = 1.5
    [battery]
    soc_initial = 0.6

Unknown keys, wrong types and out-of-range values raise :class:`~sphere_mpc.errors.ConfigError` with one
line naming the offending key. Each numeric field declares its physical range beside it (``ranged(default,
lo, hi, unit)``, :mod:`sphere_mpc.ranges`): finite, and within what a real vehicle or a sane study has.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, get_args, get_origin, get_type_hints

from .errors import ConfigError, PhysicsWarning
from .ranges import check_ranges, ranged

GRAVITY_M_S2 = 9.80665
# The condensed QP has 4 N variables and a dense (4 N)^2 Hessian plus (8 N x 4 N) prediction matrices; 500 steps
# keep them near 100 MB and a solve within seconds (100 000 asked for 74.5 GiB).
MAX_HORIZON = 500
# Cost weights enter squared and multiplied (W^T W, Hessians): 1e8 keeps every product far from overflow and the
# QP's condition number within what double precision can solve.
MAX_WEIGHT = 1e8


@dataclass(frozen=True)
class VehicleParams:
    """Rigid body, rotors and aerodynamics (paper Table II plus what it leaves out)."""

    mass_kg: float = ranged(1.277, 0.01, 1000.0, "kg")  # Table II
    arm_length_m: float = ranged(0.110, 0.01, 10.0, "m")  # Table II, d
    # Table II C_T: F_i = C_T w_i^2 [N/(rad/s)^2]
    thrust_coeff_n_s2: float = ranged(1.5784e-6, 1e-10, 1e-2, "N/(rad/s)^2")
    # Table II C_M: Q_i = C_M w_i^2 [N m/(rad/s)^2]
    drag_torque_coeff_nm_s2: float = ranged(1.4280e-8, 0.0, 1e-3, "N m/(rad/s)^2", lo_open=True)
    rotor_thrust_min_n: float = ranged(0.0, 0.0, 1e4, "N")  # Table II (u_min, u_max), read per rotor (DESIGN.md)
    rotor_thrust_max_n: float = ranged(9.5, 0.01, 1e4, "N")
    # Table II prints J_x = 8.810e-2; the corrected set uses J_x = J_y (see module docstring).
    inertia_kg_m2: tuple[float, float, float] = ranged((2.203e-2, 2.203e-2, 4.227e-2), 1e-6, 1e3, "kg m^2")
    # Not in the paper. A 6-inch, ~6 g propeller as a slender rod (m L^2 / 12 = 1.2e-5) plus a motor bell
    # (~1e-6): J_r ~ 1.3e-5 kg m^2.
    rotor_inertia_kg_m2: float = ranged(1.3e-5, 0.0, 1.0, "kg m^2")
    # Not in the paper. First-order lag of a brushless motor with a 6-inch prop; identified values for this
    # class are 15-50 ms (e.g. Bangura & Mahony 2012; RotorPy's Crazyflie uses 50 ms for a tiny rotor).
    motor_time_constant_s: float = ranged(0.020, 1e-3, 2.0, "s")
    # Not in the paper ("+50 % drag" in Table IV scales these). A ~0.4 m lattice sphere: 0.5 rho Cd A with
    # Cd ~ 0.3, A ~ 0.126 m^2 gives 0.023 N s^2/m^2; a linear term for rotor-induced drag (blade flapping).
    drag_linear_n_s_m: float = ranged(0.10, 0.0, 100.0, "N s/m")
    drag_quadratic_n_s2_m2: float = ranged(0.023, 0.0, 100.0, "N s^2/m^2")
    # Rotational damping (rotor inflow asymmetry and cage); small, but scaled by Table IV like the above.
    rot_drag_linear_nm_s: float = ranged(2.0e-3, 0.0, 10.0, "N m s")
    rot_drag_quadratic_nm_s2: float = ranged(2.0e-4, 0.0, 10.0, "N m s^2")
    # Not in the paper. The cage's centre of pressure sits above the centre of mass (battery and FC hang
    # low); translational drag then acts through this lever arm (body +z) and couples speed into attitude.
    drag_center_offset_m: float = ranged(0.02, -1.0, 1.0, "m")
    gravity_m_s2: float = ranged(GRAVITY_M_S2, 0.1, 100.0, "m/s^2")

    def __post_init__(self) -> None:
        check_ranges(self, "vehicle")
        if self.rotor_thrust_min_n >= self.rotor_thrust_max_n:
            raise ConfigError("vehicle.rotor_thrust_min_n must be below vehicle.rotor_thrust_max_n")
        if len(self.inertia_kg_m2) != 3:
            raise ConfigError("vehicle.inertia_kg_m2 must have three entries (J_x, J_y, J_z)")
        if 4 * self.rotor_thrust_max_n <= self.mass_kg * self.gravity_m_s2:
            raise ConfigError(
                f"vehicle: four rotors at {self.rotor_thrust_max_n} N cannot lift "
                f"{self.mass_kg} kg (needs {self.mass_kg * self.gravity_m_s2:.2f} N)")

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * self.gravity_m_s2

    @property
    def rotor_speed_max_rad_s(self) -> float:
        return math.sqrt(self.rotor_thrust_max_n / self.thrust_coeff_n_s2)

    @property
    def rotor_speed_min_rad_s(self) -> float:
        return math.sqrt(self.rotor_thrust_min_n / self.thrust_coeff_n_s2)

    @property
    def hover_rotor_speed_rad_s(self) -> float:
        return math.sqrt(self.hover_thrust_n / 4 / self.thrust_coeff_n_s2)


def inertia_triangle_violation(inertia_kg_m2: tuple[float, float, float]) -> str | None:
    """Return a description of the violated triangle inequality, or None if the inertia is physical.

    A rigid body's principal moments satisfy J_i <= J_j + J_k for every permutation; Table II's
    J_x = 8.810e-2 > J_y + J_z = 6.430e-2 does not.
    """
    names = ("J_x", "J_y", "J_z")
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        if inertia_kg_m2[i] > inertia_kg_m2[j] + inertia_kg_m2[k] * (1 + 1e-12):
            return (f"inertia {names[i]}={inertia_kg_m2[i]:.4g} exceeds {names[j]}+{names[k]}="
                    f"{inertia_kg_m2[j] + inertia_kg_m2[k]:.4g} kg m^2: violates the triangle inequality, "
                    f"no rigid body has it")
    return None


@dataclass(frozen=True)
class BatteryParams:
    """A 3S LiPo as a Thevenin model (open-circuit voltage(SoC), R0, one RC pair). Not in the paper.

    3S because Table I's regression gives duties inside 0..1000 at 10-12.6 V for the hover and full rotor
    speeds; 2.2 Ah and 12 mOhm/cell are typical for a 1.3 kg quadrotor's pack.
    """

    cells: int = ranged(3, 1, 24, "cells", integer=True)
    capacity_ah: float = ranged(2.2, 0.01, 1000.0, "Ah")
    # 5 mOhm per cell: a 2.2 Ah 60C pack (max power E^2 / 4 R0 ~ 2.5 kW)
    r0_ohm: float = ranged(0.015, 0.0, 10.0, "ohm")
    r1_ohm: float = ranged(0.010, 0.0, 10.0, "ohm")
    c1_farad: float = ranged(2000.0, 1e-3, 1e7, "F")  # R1 C1 = 30 s polarisation time constant
    soc_initial: float = ranged(0.95, 0.0, 1.0)
    # Electrical -> shaft power efficiency of motor + ESC: current = shaft power / (efficiency * V).
    efficiency: float = ranged(0.70, 0.01, 1.0)
    # Per-cell open-circuit voltage against state of charge (typical LiPo discharge curve).
    ocv_soc: tuple[float, ...] = ranged((0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0), 0.0, 1.0)
    ocv_cell_v: tuple[float, ...] = ranged((3.27, 3.61, 3.69, 3.73, 3.77, 3.79, 3.82, 3.87, 3.92, 4.00, 4.08, 4.20),
                                         0.5, 5.0, "V")
    # An ideal battery holds its open-circuit voltage at soc_initial forever (for tests and ablations).
    ideal: bool = False

    def __post_init__(self) -> None:
        check_ranges(self, "battery")
        if len(self.ocv_soc) != len(self.ocv_cell_v) or len(self.ocv_soc) < 2:
            raise ConfigError("battery.ocv_soc and battery.ocv_cell_v must have the same length >= 2")
        if any(b <= a for a, b in zip(self.ocv_soc, self.ocv_soc[1:], strict=False)):
            raise ConfigError("battery.ocv_soc must be strictly increasing")

    def open_circuit_v(self, soc: float) -> float:
        import numpy as np

        return self.cells * float(np.interp(soc, self.ocv_soc, self.ocv_cell_v))


@dataclass(frozen=True)
class EscParams:
    """The paper's duty-cycle regression (eq. 12, Table I): eta = a0 + a_w * w - a_v * V.

    Duty is in per mille of the ESC's full range (0..1000); eq. 12 gives 720 at hover on a 3S pack.
    """

    intercept: float = ranged(1065.1, -1e5, 1e5, "per mille")  # Table I
    coeff_rotor_speed: float = ranged(0.098375, 1e-6, 100.0, "per mille/(rad/s)")  # Table I, per rad/s
    coeff_voltage: float = ranged(-41.317, -1e4, 1e4, "per mille/V")  # Table I, per volt
    duty_min: float = ranged(0.0, -1e4, 1e4, "per mille")
    duty_max: float = ranged(1000.0, -1e4, 1e4, "per mille")
    # Without voltage compensation the flight controller assumes this voltage (the one it was tuned at:
    # the loaded pack at hover at the start of a flight: 12.14 V with the default battery).
    calibration_voltage_v: float = ranged(12.1, 0.1, 200.0, "V")

    def __post_init__(self) -> None:
        check_ranges(self, "esc")
        if self.duty_min >= self.duty_max:
            raise ConfigError("esc.duty_min must be below esc.duty_max")


@dataclass(frozen=True)
class SensorParams:
    """IMU and the flight controller's measurements (noise as 1-sigma per sample)."""

    gyro_noise_rad_s: float = ranged(2.0e-3, 0.0, 1.0, "rad/s")  # MPU-6000 class, 400 Hz, with vibration
    # residual after start-up calibration: 1-sigma of a constant bias
    gyro_bias_rad_s: float = ranged(2.0e-3, 0.0, 1.0, "rad/s")
    attitude_noise_rad: float = ranged(1.5e-3, 0.0, 1.0, "rad")  # attitude estimate of the flight controller
    altitude_noise_m: float = ranged(0.01, 0.0, 10.0, "m")
    vertical_rate_noise_m_s: float = ranged(0.02, 0.0, 10.0, "m/s")
    voltage_noise_v: float = ranged(0.02, 0.0, 10.0, "V")
    filter_time_constant_s: float = ranged(0.010, 0.0, 1.0, "s")  # paper section III: 10 ms low-pass before the PID
    noise: bool = True

    def __post_init__(self) -> None:
        check_ranges(self, "sensors")


@dataclass(frozen=True)
class TimingParams:
    """Loop rates (paper section III). The scheduler runs on the least common multiple of all rates."""

    plant_rate_hz: int = ranged(1000, 1, 1_000_000, "Hz", integer=True)
    imu_rate_hz: int = ranged(400, 1, 1_000_000, "Hz", integer=True)
    inner_rate_hz: int = ranged(200, 1, 1_000_000, "Hz", integer=True)
    outer_rate_hz: int = ranged(100, 1, 1_000_000, "Hz", integer=True)

    def __post_init__(self) -> None:
        check_ranges(self, "timing")
        if self.base_rate_hz > 1_000_000:
            raise ConfigError("timing: the rates' least common multiple exceeds 1 MHz; choose commensurate rates")

    @property
    def base_rate_hz(self) -> int:
        return math.lcm(self.plant_rate_hz, self.imu_rate_hz, self.inner_rate_hz, self.outer_rate_hz)


@dataclass(frozen=True)
class PidGains:
    """Discrete per-sample PID gains: u = kp e + ki sum(e) + kd (e_k - e_{k-1}) (DESIGN.md reading)."""

    kp: float = ranged(lo=0.0, hi=1e6, unit="per sample")
    ki: float = ranged(lo=0.0, hi=1e6, unit="per sample")
    kd: float = ranged(lo=0.0, hi=1e6, unit="per sample")

    def __post_init__(self) -> None:
        check_ranges(self, "gain")

    @classmethod
    def from_table(cls, kp: float, ki: float, kd: float) -> PidGains:
        """Table III prints gains multiplied by 1000."""
        return cls(kp / 1000.0, ki / 1000.0, kd / 1000.0)


def _axis_gains(*triples: tuple[float, float, float]) -> tuple[PidGains, PidGains, PidGains]:
    return tuple(PidGains.from_table(*t) for t in triples)  # type: ignore[return-value]


@dataclass(frozen=True)
class PidParams:
    """The dual-loop cascaded PID (Table III "PID") and the MPC-PID inner loop gains (Table III "MPC-PID")."""

    # Table III, PID, attitude loop (roll, pitch, yaw): rad in, rad/s out.
    angle_gains: tuple[PidGains, PidGains, PidGains] = _axis_gains((3500, 5, 6000), (1500, 2, 100), (3000, 1, 100))
    # Table III, PID, angular velocity loop: rad/s in, N m out.
    rate_gains: tuple[PidGains, PidGains, PidGains] = _axis_gains((3000, 1, 4000), (2000, 10, 350), (3500, 5, 150))
    # Table III, MPC-PID inner rate loop.
    mpc_rate_gains: tuple[PidGains, PidGains, PidGains] = _axis_gains((2500, 1, 4000), (2000, 5, 3500),
                                                                      (3500, 3, 100))
    rate_limit_rad_s: float = ranged(4.0, 1e-3, 100.0, "rad/s")  # output limit of the angle loop (about 230 deg/s)
    angle_integral_limit: float = ranged(0.5, 0.0, 100.0, "rad/s")  # anti-windup clamp on ki * sum(e), rad/s
    # anti-windup clamp on the rate loop's integral term, N m
    rate_integral_limit_nm: float = ranged(0.2, 0.0, 1e3, "N m")
    # Rate-loop output limits (roll, pitch, yaw) N m: half the differential a hover-trimmed pair can give
    # (roll/pitch: d * F_max / 2 = 0.52 N m; yaw is ~10x weaker per rotor: C_M / C_T * 4 * F_hover / 2).
    rate_output_limit_nm: tuple[float, float, float] = ranged((0.5, 0.5, 0.05), 1e-6, 1e3, "N m")
    derivative_filter_hz: float = ranged(40.0, 0.0, 1e5, "Hz")  # first-order low-pass on the D term (0 disables)
    derivative_on_measurement: bool = True  # no derivative kick on setpoint steps
    # Altitude hold (not in the paper; SI gains): thrust = m g + kp e + ki int(e) - kd z_dot, tilt-compensated.
    altitude_kp_n_m: float = ranged(11.5, 0.0, 1e5, "N/m")
    altitude_ki_n_m_s: float = ranged(3.0, 0.0, 1e5, "N/(m s)")
    altitude_kd_n_s_m: float = ranged(7.7, 0.0, 1e5, "N s/m")
    altitude_integral_limit_n: float = ranged(4.0, 0.0, 1e4, "N")
    tilt_compensation: bool = True

    def __post_init__(self) -> None:
        check_ranges(self, "pid")
        for name in ("angle_gains", "rate_gains", "mpc_rate_gains"):
            g = getattr(self, name)
            if len(g) != 3 or not all(isinstance(x, PidGains) for x in g):
                raise ConfigError(f"pid.{name} must be three [kp, ki, kd] triples (roll, pitch, yaw)")


@dataclass(frozen=True)
class MpcParams:
    """Condensed MPC (Algorithm 1, Table III "MPC-PID") and its mechanisms (Algorithm 2, eq. 8-13)."""

    horizon: int = ranged(20, 1, MAX_HORIZON, "steps", integer=True)  # Table III N
    # Table III dt: prediction step (the MPC is re-solved at the outer rate)
    step_s: float = ranged(0.020, 1e-4, 1.0, "s")
    # Table III W_q on [z, phi, theta, psi]
    wq: tuple[float, float, float, float] = ranged((90.0, 2.0, 2.0, 2.0), 0.0, MAX_WEIGHT)
    # Table III W_r on [T, tau_x, tau_y, tau_z]
    wr: tuple[float, float, float, float] = ranged((5.0, 0.5, 0.5, 0.5), 0.0, MAX_WEIGHT)
    terminal_cost: bool = False
    angle_limit_rad: float | None = ranged(None, 1e-3, math.pi / 2, "rad")
    rate_limit_rad_s: float | None = ranged(None, 1e-3, 100.0, "rad/s")
    delay_compensation: bool = True
    suppression: bool = True  # Algorithm 2 disturbance suppression
    relinearize: bool = False  # Algorithm 2 line 5 re-linearises every cycle
    voltage_compensation: bool = True  # eq. 12 with the measured voltage
    # Th (Algorithm 2): |measured - predicted| / cycle above which a channel's estimate is replaced, as an
    # unexplained acceleration. Default: 4 standard deviations of the residual in undisturbed seeded flight with
    # sensor noise on (experiments/threshold.py recomputes it; the numbers are in docs/paper-notes.md).
    disturbance_threshold_rad_s2: float = ranged(12.8, 0.0, 1e6, "rad/s^2")  # body-rate channels p, q, r
    disturbance_threshold_z_m_s2: float = ranged(3.15, 0.0, 1e6, "m/s^2")  # z-rate channel
    # Algorithm 1 line 3 / Algorithm 2 line 8: Dvalue (the suppression sweep reaches 4)
    disturbance_gain: float = ranged(0.1, 0.0, 100.0)
    disturbance_decay: float = ranged(0.8, 0.0, 1.0, hi_open=True)  # per-cycle decay of the held estimate once below Th
    # eq. 13 Tm: desired body rate = the rate the MPC plan reaches this many prediction steps ahead. Two steps
    # (40 ms) cover the lag between a rate set-point and the body rate (rate loop ~20 ms + 10 ms filter + the
    # 5 ms inner period). Chosen after one step (DESIGN.md's first reading) gave 1.5 deg overshoot on the
    # 30 deg step; the reproduce report shows both (docs/paper-notes.md).
    lookahead_steps: int = ranged(2, 1, MAX_HORIZON, "steps", integer=True)
    # Wall-clock deadline of one MPC step; slower counts as a time-out (fallback). None: no deadline, the
    # default, because computation time is not part of a simulation (results must not depend on machine
    # load); `sphere-mpc fly` sets 80 % of the outer period unless a params file gives a value.
    max_solve_time_s: float | None = ranged(None, 0.0, 60.0, "s", lo_open=True)

    def __post_init__(self) -> None:
        check_ranges(self, "mpc")
        if len(self.wq) != 4 or len(self.wr) != 4:
            raise ConfigError("mpc.wq and mpc.wr must have four entries")
        if self.lookahead_steps > self.horizon:
            raise ConfigError("mpc.lookahead_steps must be an integer in [1, horizon]")


@dataclass(frozen=True)
class ContactParams:
    """The caged sphere's body and the surfaces it touches (MuJoCo contact backend, ``sim.mujoco_plant``).

    None of it is in the paper (section V shows the cage, Figs. 10-11, but gives no dimension and no surface
    data); each value says where it comes from. ``docs/paper-notes.md`` has a row per choice.
    """

    # A ~0.4 m lattice sphere around a 0.22 m (motor to motor) airframe: the size the drag model assumes
    # (vehicle.drag_quadratic_n_s2_m2) and the one the feasibility prototype used.
    cage_radius_m: float = ranged(0.20, 0.01, 10.0, "m")
    # The cage centre sits above the centre of mass (battery and flight controller hang low): the same lever
    # as the drag's centre of pressure (vehicle.drag_center_offset_m), which is the cage's centroid.
    cage_center_offset_m: float = ranged(0.02, -1.0, 1.0, "m")
    # Contact softness (MuJoCo solref: time constant, damping ratio). 10 ms: a carbon-fibre lattice with foam
    # bumpers deflects millimetres in a 2 m/s hit (the prototype's 2 ms cage bounced 14 mm off the ground when
    # sliding at 2 m/s, 10 ms 0.6 mm); it must stay >= 2 plant steps for MuJoCo's solver to be stable.
    cage_time_constant_s: float = ranged(0.010, 1e-4, 1.0, "s")
    cage_damping_ratio: float = ranged(1.0, 0.01, 10.0)  # critically damped: a lattice cage barely bounces
    # Sliding friction coefficients of the cage (carbon fibre, plastic joints) on each surface: textbook ranges
    # (grass 0.35-0.6, varnished wood 0.2-0.4, loose gravel 0.5-0.7, painted wall 0.3-0.5), mid values.
    lawn_friction: float = ranged(0.45, 0.0, 5.0)
    hardwood_friction: float = ranged(0.30, 0.0, 5.0)
    gravel_friction: float = ranged(0.60, 0.0, 5.0)
    wall_friction: float = ranged(0.40, 0.0, 5.0)
    # Rolling resistance F = c N (dimensionless), applied outside MuJoCo as a torque c N R against the cage's
    # rolling (MuJoCo's condim-6 rolling friction broke pure rolling into intermittent contact in the prototype).
    # Balls on turf 0.05-0.2, on wood 0.005-0.02; gravel: small, its relief (below) does the rest.
    lawn_rolling_resistance: float = ranged(0.10, 0.0, 1.0)
    hardwood_rolling_resistance: float = ranged(0.01, 0.0, 1.0)
    gravel_rolling_resistance: float = ranged(0.05, 0.0, 1.0)
    # Gravel as a heightfield of random bumps on a 5 cm grid (pebbles of 2-4 cm), 0-1 cm high: a 0.2 m sphere rests
    # on the pebbles' tops and feels ~1 cm of relief. The prototype's 0-3 cm (random 3 cm steps every 5 cm: a
    # bed of bricks rather than gravel) threw the cage off at 2-5 m/s with every controller.
    gravel_bump_height_m: float = ranged(0.01, 0.0, 0.5, "m")
    gravel_cell_m: float = ranged(0.05, 0.005, 1.0, "m")
    gravel_seed: int = ranged(0, 0, 2**31 - 1, integer=True)  # one fixed terrain: every trial rolls on the same
    # Below this rolling rate the rolling resistance fades linearly to zero (no stiction model: no chatter at rest).
    rolling_rate_deadband_rad_s: float = ranged(0.1, 1e-6, 100.0, "rad/s")

    def __post_init__(self) -> None:
        check_ranges(self, "contact")
        if abs(self.cage_center_offset_m) >= self.cage_radius_m:
            raise ConfigError("contact.cage_center_offset_m must be smaller than contact.cage_radius_m "
                              "(the centre of mass lies inside the cage)")

    def surface(self, name: str) -> tuple[float, float]:
        """(sliding friction, rolling resistance) of the surface ``name`` (lawn, hardwood, gravel)."""
        return getattr(self, f"{name}_friction"), getattr(self, f"{name}_rolling_resistance")


@dataclass(frozen=True)
class Params:
    """Everything a simulation or a flight needs."""

    name: str = "paper-corrected"
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    esc: EscParams = field(default_factory=EscParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    timing: TimingParams = field(default_factory=TimingParams)
    pid: PidParams = field(default_factory=PidParams)
    mpc: MpcParams = field(default_factory=MpcParams)
    contact: ContactParams = field(default_factory=ContactParams)

    def warnings(self) -> list[str]:
        """Physically doubtful but accepted values, as one-line messages."""
        out = []
        v = inertia_triangle_violation(self.vehicle.inertia_kg_m2)
        if v:
            out.append(f"params '{self.name}': {v}")
        return out

    def to_dict(self) -> dict[str, Any]:
        return _to_plain(self)


def _to_plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, tuple | list):
        return [_to_plain(x) for x in obj]
    return obj


def paper_corrected() -> Params:
    """Default: Table II with J_x = J_y = 2.203e-2 (symmetric, satisfies the triangle inequality)."""
    return Params()


def paper_table2() -> Params:
    """Table II exactly as printed, J_x = 8.810e-2 included."""
    return Params(name="paper-table2", vehicle=VehicleParams(inertia_kg_m2=(8.810e-2, 2.203e-2, 4.227e-2)))


def pid_tuned() -> Params:
    """paper-corrected with the optimiser-tuned PID gains shipped in ``data/pid-tuned.toml`` (see its header)."""
    from importlib.resources import files

    text = files("sphere_mpc").joinpath("data/pid-tuned.toml").read_text(encoding="utf-8")
    return params_from_dict(tomllib.loads(text), "pid-tuned.toml")


NAMED_SETS = {"paper-corrected": paper_corrected, "paper-table2": paper_table2, "pid-tuned": pid_tuned}
DEFAULT_SET = "paper-corrected"


def _coerce(key: str, hint: Any, value: Any, current: Any) -> Any:
    """Convert a TOML value to the dataclass field's type, or raise ConfigError naming ``key``."""
    origin = get_origin(hint)
    args = get_args(hint)
    if dataclasses.is_dataclass(current) and not isinstance(current, type):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key} must be a table")
        return _override(current, value, key)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {value!r}")
        return value
    if hint is int:
        if not isinstance(value, int) or isinstance(value, bool):
            raise ConfigError(f"{key} must be an integer, got {value!r}")
        return value
    if hint is float:
        if not isinstance(value, int | float) or isinstance(value, bool):
            raise ConfigError(f"{key} must be a number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, list):
            raise ConfigError(f"{key} must be an array, got {value!r}")
        if args and args[-1] is Ellipsis:
            return tuple(_coerce(key, args[0], v, None) for v in value)
        if len(value) != len(args):
            raise ConfigError(f"{key} must have {len(args)} entries, got {len(value)}")
        out = []
        for a, v, c in zip(args, value, current, strict=True):
            if a is PidGains:
                if not (isinstance(v, list) and len(v) == 3):
                    raise ConfigError(f"{key} entries must be [kp, ki, kd] (Table III scale, x1000)")
                kp, ki, kd = (_coerce(key, float, x, None) for x in v)
                try:
                    out.append(PidGains.from_table(kp, ki, kd))
                except ConfigError as exc:  # name the table entry, not the bare gain
                    raise ConfigError(f"{key}[{len(out)}] (Table III scale, x1000): {exc}") from None
            else:
                out.append(_coerce(key, a, v, c))
        return tuple(out)
    if args and type(None) in args:  # Optional[X]
        if value is None:
            return None
        inner = [a for a in args if a is not type(None)][0]
        return _coerce(key, inner, value, current)
    raise ConfigError(f"{key}: unsupported value {value!r}")  # pragma: no cover


def _override(obj: Any, table: Mapping[str, Any], prefix: str) -> Any:
    hints = get_type_hints(type(obj))
    names = {f.name for f in fields(obj)}
    changes = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else k
        if k not in names:
            raise ConfigError(f"unknown parameter '{key}' (known: {', '.join(sorted(names))})")
        changes[k] = _coerce(key, hints[k], v, getattr(obj, k))
    try:
        return replace(obj, **changes)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{prefix or 'params'}: {exc}") from None


def params_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Params:
    """Build Params from a plain mapping (a parsed TOML document) on top of its ``base`` set."""
    data = dict(data)
    base = data.pop("base", DEFAULT_SET)
    if base not in NAMED_SETS:
        raise ConfigError(f"{source}: unknown base parameter set '{base}' (known: {', '.join(NAMED_SETS)})")
    params = NAMED_SETS[base]()
    name = data.pop("name", f"{base}+{Path(source).name}")
    if not isinstance(name, str):
        raise ConfigError(f"{source}: name must be a string")
    try:
        params = _override(params, data, "")
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    return replace(params, name=name)


def load_params(spec: str | Path | None = None) -> Params:
    """Load a named set (``paper-corrected``, ``paper-table2``) or a TOML file; None gives the default.

    Raises ConfigError (one line) on a missing, unreadable, malformed or out-of-range file.
    Physically doubtful values are accepted and reported as :class:`PhysicsWarning`.
    """
    if spec is None:
        spec = DEFAULT_SET
    if isinstance(spec, str) and spec in NAMED_SETS:
        params = NAMED_SETS[spec]()
    else:
        path = Path(spec)
        if not path.exists():
            raise ConfigError(f"parameter file '{path}' does not exist (named sets: {', '.join(NAMED_SETS)})")
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"cannot read parameter file '{path}': {exc}") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"malformed TOML in '{path}': {exc}") from None
        params = params_from_dict(data, str(path))
    for msg in params.warnings():
        warnings.warn(msg, PhysicsWarning, stacklevel=2)
    return params


def load_params_reporting_warnings(spec: str | Path | None = None, stream=None) -> Params:
    """:func:`load_params` for the commands: each PhysicsWarning becomes one ``warning: ...`` line on ``stream``
    (default stderr) instead of Python's two-line warning with a source location."""
    import sys

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PhysicsWarning)
        params = load_params(spec)
    for w in caught:
        print(f"warning: {w.message}", file=stream if stream is not None else sys.stderr)
    return params


def params_to_toml(params: Params) -> str:
    """Print a Params back as TOML (loadable with ``load_params``); gains at Table III scale."""

    def fmt(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace('"', '\\"') + '"'
        if isinstance(v, PidGains):
            return f"[{v.kp * 1000:.12g}, {v.ki * 1000:.12g}, {v.kd * 1000:.12g}]"
        if isinstance(v, tuple | list):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return repr(float(v)) if isinstance(v, float) else str(v)

    lines = [f"name = {fmt(params.name)}", ""]
    for f in fields(params):
        sub = getattr(params, f.name)
        if not dataclasses.is_dataclass(sub):
            continue
        lines.append(f"[{f.name}]")
        for g in fields(sub):
            val = getattr(sub, g.name)
            if val is None:
                continue  # None means "not set": omit
            lines.append(f"{g.name} = {fmt(val)}")
        lines.append("")
    return "\n".join(lines)
