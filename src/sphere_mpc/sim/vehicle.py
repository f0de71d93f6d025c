"""The flight-controller side of the loop as one object: IMU + filter + rate PID + mixer + ESC around a plant.

``VehicleSim`` is what ``simulate`` closes the outer controller around, and what the SITL flight
controller runs in real time. Time advances on integer base ticks (``timing.base_rate_hz``). The plant is a
backend (:mod:`.backends`: the compiled rigid body by default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..control.base import Command, CommandMode, Measurement
from ..errors import ConfigError
from ..model import plant as plant_mod
from ..model import state as st
from ..params import Params, PidGains
from ..ranges import check_ranges, ranged
from . import kernel as K
from .backends import PlantBackend, PlantKind, RigidBody

_X_Z, _X_P = st.X_Z, st.X_P
MAX_TIME_S = 24 * 3600.0  # the longest scenario (24 h)


@dataclass(frozen=True)
class Wind:
    """Wind in the world frame: a constant part plus first-order (Ornstein-Uhlenbeck) gusts per axis."""

    mean_m_s: tuple[float, float, float] = ranged((0.0, 0.0, 0.0), -100.0, 100.0, "m/s")  # hurricane: ~70 m/s
    gust_std_m_s: float = ranged(0.0, 0.0, 50.0, "m/s")
    gust_time_constant_s: float = ranged(1.0, 1e-3, 3600.0, "s")

    def __post_init__(self) -> None:
        if not isinstance(self.mean_m_s, tuple | list) or len(self.mean_m_s) != 3:
            raise ConfigError(f"wind.mean_m_s must be three finite numbers (m/s), got {self.mean_m_s!r}")
        check_ranges(self, "wind")


@dataclass(frozen=True)
class Disturbance:
    """A scheduled disturbance. kind: 'rate_jump' (collision: body rates jump by ``value`` rad/s at
    ``t_s``), 'torque' (body torque ``value`` N m over [t_s, t_s + duration_s)), 'force' (world force N)."""

    kind: str
    t_s: float = ranged(lo=0.0, hi=MAX_TIME_S, unit="s")
    # rad/s, N m or N by kind: bounds far beyond any collision or gust, so sums and squares stay finite
    value: tuple[float, float, float] = ranged(lo=-1e4, hi=1e4, unit="rad/s | N m | N")
    duration_s: float = ranged(0.0, 0.0, MAX_TIME_S, "s")

    KINDS = {"rate_jump": K.EV_RATE_JUMP, "torque": K.EV_TORQUE, "force": K.EV_FORCE}

    def __post_init__(self) -> None:
        if self.kind not in self.KINDS:
            raise ConfigError(f"unknown disturbance kind '{self.kind}' (known: {', '.join(self.KINDS)})")
        if not isinstance(self.value, tuple | list) or len(self.value) != 3:
            raise ConfigError("disturbance value must be three finite numbers")
        check_ranges(self, "disturbance")

    def row(self) -> np.ndarray:
        return np.array([self.KINDS[self.kind], self.t_s, self.t_s + self.duration_s, *self.value, 0.0])


def log_divider(params: Params, log_rate_hz: float | None) -> int:
    """Base ticks between log rows: ``log_rate_hz`` must put every row on a plant tick (a divisor of the plant
    rate); None: the inner loop's rate (every rate-PID output is logged)."""
    tm = params.timing
    base = tm.base_rate_hz
    plant_div, inner_div = base // tm.plant_rate_hz, base // tm.inner_rate_hz
    if log_rate_hz is None:
        return math.lcm(inner_div, plant_div)
    ok = isinstance(log_rate_hz, int | float) and math.isfinite(log_rate_hz) and log_rate_hz > 0
    div = base / log_rate_hz if ok else 0.0
    if not ok or abs(div - round(div)) > 1e-9 or round(div) % plant_div:
        pr = tm.plant_rate_hz
        raise ConfigError(f"log rate must divide the plant rate ({pr} Hz) into whole ticks, e.g. {pr}, {pr // 5}, "
                          f"{pr // 10} Hz; got {log_rate_hz!r}")
    return int(round(div))


def flight_controller_vector(params: Params, rate_gains, voltage_compensation: bool,
                             log_rate_hz: float | None = None) -> np.ndarray:
    """Pack the flight controller's parameters (see ``kernel.F_*``)."""
    tm = params.timing
    base = tm.base_rate_hz
    f = np.zeros(K.F_LEN)
    set_rate_gains(f, rate_gains)
    pid = params.pid
    f[K.F_TORQUE_LIM:K.F_TORQUE_LIM + 3] = pid.rate_output_limit_nm
    f[K.F_ILIM] = pid.rate_integral_limit_nm
    inner_dt = 1.0 / tm.inner_rate_hz
    fc = pid.derivative_filter_hz
    f[K.F_DALPHA] = 1.0 - math.exp(-2 * math.pi * fc * inner_dt) if fc > 0 else 1.0
    f[K.F_DMEAS] = 1.0 if pid.derivative_on_measurement else 0.0
    f[K.F_VCOMP] = 1.0 if voltage_compensation else 0.0
    f[K.F_VCAL] = params.esc.calibration_voltage_v
    s = params.sensors
    tau = s.filter_time_constant_s
    f[K.F_SALPHA] = 1.0 - math.exp(-1.0 / (tm.imu_rate_hz * tau)) if tau > 0 else 1.0
    # channel order of kernel.measure_true: angles x3, rates x3, z, vz, voltage
    f[K.F_NOISE_STD:K.F_NOISE_STD + 9] = [
        s.attitude_noise_rad, s.attitude_noise_rad, s.attitude_noise_rad,
        s.gyro_noise_rad_s, s.gyro_noise_rad_s, s.gyro_noise_rad_s,
        s.altitude_noise_m, s.vertical_rate_noise_m_s, s.voltage_noise_v,
    ]
    f[K.F_NOISE_ON] = 1.0 if s.noise else 0.0
    f[K.F_DT_PLANT] = 1.0 / tm.plant_rate_hz
    f[K.F_BASE_HZ] = base
    plant_div = base // tm.plant_rate_hz
    inner_div = base // tm.inner_rate_hz
    f[K.F_PLANT_DIV] = plant_div
    f[K.F_IMU_DIV] = base // tm.imu_rate_hz
    f[K.F_INNER_DIV] = inner_div
    f[K.F_LOG_DIV] = log_divider(params, log_rate_hz)
    return f


def set_rate_gains(f: np.ndarray, rate_gains) -> None:
    gains = rate_gains if rate_gains is not None else (PidGains(0, 0, 0),) * 3
    for i, g in enumerate(gains):
        f[K.F_GAINS + 3 * i:K.F_GAINS + 3 * i + 3] = (g.kp, g.ki, g.kd)


def _apply_initial_offsets(x: np.ndarray, euler_rad: np.ndarray, rates_rad_s: np.ndarray) -> None:
    """Rotate the (level) state ``x`` to ZYX Euler ``[roll, pitch, yaw]`` and add body rates, in place."""
    x[st.X_QUAT:st.X_QUAT + 4] = plant_mod.quat_from_euler(*(float(v) for v in euler_rad))
    x[st.X_RATE:st.X_RATE + 3] += np.asarray(rates_rad_s, dtype=float)


class VehicleSim:
    """Plant and flight controller on integer base ticks.

    Parameters
    ----------
    params : the parameter set (plant truth and flight-controller settings).
    seed : seeds sensor noise, gyro bias and wind gusts (independent streams).
    rate_gains : the rate PID's (roll, pitch, yaw) gains; None for torque passthrough only.
    voltage_compensation : eq. 12 with the measured voltage (True) or the calibration voltage (False).
    mass_scale, drag_scale : perturb the plant only (Table IV).
    initial_z_m : start hovering level at this altitude.
    wind, disturbances : see :class:`Wind`, :class:`Disturbance`.
    log_capacity : rows of the log kept before :meth:`drain_log` (it grows when needed).
    backend : the plant (:mod:`.backends`); default the compiled rigid body. One backend object per vehicle.
    log_rate_hz : rate of the log rows (a divisor of the plant rate); default the inner loop's rate.
    placement : ``placement(backend, x)`` may move the initial state ``x`` after the backend is bound (the scene
        is known then) and before it is reset.
    """

    QUEUE_ROWS = 512
    NOISE_CHUNK = 8192

    def __init__(self, params: Params, *, seed: int = 0, rate_gains=None, voltage_compensation: bool = True,
                 mass_scale: float = 1.0, drag_scale: float = 1.0, initial_z_m: float = 1.0,
                 wind: Wind | None = None, disturbances: tuple[Disturbance, ...] = (),
                 log_capacity: int = 4096, duration_hint_s: float | None = None,
                 backend: PlantBackend | None = None, log_rate_hz: float | None = None,
                 initial_offsets: tuple[np.ndarray, np.ndarray] | None = None, placement=None) -> None:
        self.params = params
        tm = params.timing
        self.base_hz = tm.base_rate_hz
        self.P = plant_mod.pack_params(params, mass_scale=mass_scale, drag_scale=drag_scale)
        self.F = flight_controller_vector(params, rate_gains, voltage_compensation, log_rate_hz)
        self.x = plant_mod.initial_state(params, z_m=initial_z_m)
        if initial_offsets is not None:  # (attitude rad, body rates rad/s): a seeded initial perturbation
            _apply_initial_offsets(self.x, *initial_offsets)
        self.x_prev = self.x.copy()
        self.backend = backend if backend is not None else RigidBody()
        if not isinstance(self.backend, PlantBackend):
            raise ConfigError(f"plant backend must be a sim.backends.PlantBackend, got {type(self.backend).__name__}")
        self.backend.bind(self.P)
        if placement is not None:  # e.g. a contact scenario: on the floor, or flying at a wall
            placement(self.backend, self.x)
            self.x_prev[:] = self.x
        self.backend.reset(self.x)
        self._plant_kind = int(self.backend.kind)
        self._native = self.backend.native_step() if self.backend.kind is PlantKind.NATIVE else (0, 0)
        self.io = np.zeros(K.IO_LEN)
        self.S = np.zeros(K.S_LEN)
        self.C = np.zeros(K.C_LEN, dtype=np.int64)
        ss = np.random.SeedSequence(seed)
        noise_ss, bias_ss, wind_ss = ss.spawn(3)
        self._noise_rng = np.random.default_rng(noise_ss)
        self._wind_rng = np.random.default_rng(wind_ss)
        bias = np.random.default_rng(bias_ss).standard_normal(3) * params.sensors.gyro_bias_rad_s
        self.S[K.S_BIAS:K.S_BIAS + 3] = bias
        hover = params.vehicle.hover_thrust_n
        self.S[K.S_SETPOINT:K.S_SETPOINT + 5] = (float(CommandMode.RATES), 0.0, 0.0, 0.0, hover)
        # the ESC starts at the duty that holds the initial rotor speeds
        K.init_filter(self.P, self.x, self.S)
        for i in range(4):
            self.S[K.S_DUTY + i] = plant_mod.duty_from_rotor_speed(
                self.P, st.rotor_speeds_rad_s(self.x)[i], self.S[K.S_MEAS + 8]
                if voltage_compensation else params.esc.calibration_voltage_v)
        self.queue = np.zeros((self.QUEUE_ROWS, K.Q_LEN))
        self.events = np.array([d.row() for d in disturbances]).reshape(-1, K.E_LEN)
        self.wind = wind or Wind()
        imu_div = int(self.F[K.F_IMU_DIV])
        plant_div = int(self.F[K.F_PLANT_DIV])
        if duration_hint_s is not None:
            n_imu = int(duration_hint_s * self.base_hz) // imu_div + 4
            n_plant = int(duration_hint_s * self.base_hz) // plant_div + 4
        else:
            n_imu, n_plant = self.NOISE_CHUNK, self.NOISE_CHUNK
        self.noise = self._noise_rng.standard_normal((n_imu, 9))
        self._gust_state = np.zeros(3)
        self.wind_series = self._make_wind(n_plant)
        self.log = np.zeros((log_capacity, K.LOG_LEN))
        self.k = 0  # current base tick
        self._ticks_ok = 0

    # ---- time -------------------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self.k / self.base_hz

    def ticks_for(self, t_s: float) -> int:
        """Base tick at or after time ``t_s`` (no float drift: rounded to the tick grid)."""
        return int(math.ceil(t_s * self.base_hz - 1e-9))

    def _make_wind(self, n: int) -> np.ndarray:
        w = np.empty((n, 3))
        w[:] = self.wind.mean_m_s
        sd = self.wind.gust_std_m_s
        if sd > 0:
            import scipy.signal  # imported on demand: scipy.signal alone costs ~0.8 s of start-up

            dt = 1.0 / self.params.timing.plant_rate_hz
            a = math.exp(-dt / self.wind.gust_time_constant_s)
            drive = self._wind_rng.standard_normal((n, 3)) * sd * math.sqrt(1 - a * a)
            gust, zf = scipy.signal.lfilter([1.0], [1.0, -a], drive, axis=0, zi=(a * self._gust_state)[None, :])
            self._gust_state = gust[-1].copy()
            w += gust
        return w

    def _ensure_buffers(self, n_ticks: int) -> None:
        if n_ticks <= self._ticks_ok:
            self._ticks_ok -= n_ticks
            return
        imu_need = n_ticks // int(self.F[K.F_IMU_DIV]) + 2
        if self.C[K.C_NOISE_I] + imu_need > self.noise.shape[0]:
            self.noise = self._noise_rng.standard_normal((max(self.NOISE_CHUNK, imu_need), 9))
            self.C[K.C_NOISE_I] = 0
        plant_need = n_ticks // int(self.F[K.F_PLANT_DIV]) + 2
        if self.C[K.C_WIND_I] + plant_need > self.wind_series.shape[0]:
            self.wind_series = self._make_wind(max(self.NOISE_CHUNK, plant_need))
            self.C[K.C_WIND_I] = 0
        log_need = n_ticks // int(self.F[K.F_LOG_DIV]) + 2
        if self.C[K.C_LOG_N] + log_need > self.log.shape[0]:
            grown = np.zeros((max(2 * self.log.shape[0], self.C[K.C_LOG_N] + log_need), K.LOG_LEN))
            grown[:self.C[K.C_LOG_N]] = self.log[:self.C[K.C_LOG_N]]
            self.log = grown
        # how many further ticks are certainly covered by all three buffers (skip the checks until then)
        spare = min((self.noise.shape[0] - self.C[K.C_NOISE_I] - 2) * int(self.F[K.F_IMU_DIV]),
                    (self.wind_series.shape[0] - self.C[K.C_WIND_I] - 2) * int(self.F[K.F_PLANT_DIV]),
                    (self.log.shape[0] - self.C[K.C_LOG_N] - 2) * int(self.F[K.F_LOG_DIV]))
        self._ticks_ok = max(int(spare) - n_ticks, 0)

    def advance_ticks(self, n_ticks: int) -> int:
        """Advance ``n_ticks`` base ticks; returns the number of commands delivered meanwhile."""
        if n_ticks <= 0:
            return 0
        self._ensure_buffers(n_ticks)
        fn, ctx = self._native
        k_end = self.k + n_ticks
        n = K.advance(self.P, self.F, self.x, self.x_prev, self.S, self.C, self.k, k_end, self.queue, self.events,
                      self.noise, self.wind_series, self.log, self._plant_kind, fn, ctx, self.io)
        while self.C[K.C_PENDING]:  # a Python backend: step it here, then the loop goes on
            k_next = int(self.C[K.C_PENDING])
            self.C[K.C_PENDING] = 0
            io, dt = self.io, self.F[K.F_DT_PLANT]
            self.backend.step(self.x, self.S[K.S_DUTY:K.S_DUTY + 4], io[K.IO_FORCE:K.IO_FORCE + 3],
                              io[K.IO_TORQUE:K.IO_TORQUE + 3], io[K.IO_WIND:K.IO_WIND + 3], dt)
            K.after_plant_step(self.x, self.C, self.events, (k_next - 1) / self.base_hz + dt)
            n += K.advance(self.P, self.F, self.x, self.x_prev, self.S, self.C, k_next, k_end, self.queue,
                           self.events, self.noise, self.wind_series, self.log, self._plant_kind, fn, ctx, self.io)
        self.k = k_end
        return n

    def advance_to(self, t_s: float) -> int:
        """Advance to the first base tick at or after ``t_s``."""
        return self.advance_ticks(self.ticks_for(t_s) - self.k)

    # ---- commands -----------------------------------------------------------------------------------
    def push_command(self, command: Command | np.ndarray, arrival_t_s: float) -> None:
        """Queue a command that reaches the flight controller at ``arrival_t_s`` (non-decreasing)."""
        head, tail = self.C[K.C_Q_HEAD], self.C[K.C_Q_TAIL]
        if tail - head >= self.QUEUE_ROWS:
            raise RuntimeError("command queue overflow: latency too long for the queue")  # pragma: no cover
        if isinstance(command, Command):
            s0, s1, s2 = command.setpoint.tolist()
            self.queue[tail % self.QUEUE_ROWS] = (arrival_t_s, float(command.mode), s0, s1, s2, command.thrust_n)
        else:
            row = self.queue[tail % self.QUEUE_ROWS]
            row[0] = arrival_t_s
            row[1:6] = command
        self.C[K.C_Q_TAIL] = tail + 1

    def apply_command(self, command: Command) -> None:
        """Make ``command`` the setpoint now (it takes effect at the next inner tick)."""
        self.push_command(command, self.t_s)

    def inject_disturbance(self, disturbance: Disturbance) -> None:
        """Schedule a disturbance at run time (e.g. a collision commanded over the link)."""
        self.events = np.vstack([self.events, disturbance.row()[None, :]])

    def set_rate_gains(self, rate_gains) -> None:
        set_rate_gains(self.F, rate_gains)

    def set_voltage_compensation(self, on: bool) -> None:
        self.F[K.F_VCOMP] = 1.0 if on else 0.0

    @property
    def commands_delivered(self) -> int:
        return int(self.S[K.S_N_CMDS])

    # ---- measurements ---------------------------------------------------------------------------------
    def measurement(self) -> Measurement:
        """The flight controller's latest filtered measurement."""
        m = self.S[K.S_MEAS:K.S_MEAS + 9].copy()  # one private copy; the two views below share it
        z, vz, volt = m[6:9].tolist()
        return Measurement(self.k / self.base_hz, m[0:3], m[3:6], z, vz, volt,
                           self.S[K.S_TORQUE:K.S_TORQUE + 3].copy())

    def true_state(self) -> np.ndarray:
        return self.x.copy()

    def true_euler(self) -> np.ndarray:
        return plant_mod.euler_from_state(self.x)

    def state_is_finite(self) -> bool:
        """False once NaN/inf entered the plant (it spreads through the coupled state at once)."""
        x = self.x  # indexed directly: this runs every outer cycle, and the accessors' views cost microseconds
        return math.isfinite(x[_X_Z] + x[_X_P])

    def counters(self) -> dict[str, int]:
        out = {"imu_ticks": int(self.C[K.C_IMU_TICKS]), "plant_ticks": int(self.C[K.C_PLANT_TICKS]),
               "inner_ticks": int(self.C[K.C_INNER_TICKS]), "base_ticks": int(self.k)}
        out.update(self.backend.stats())
        return out

    def log_rows(self) -> np.ndarray:
        """The inner-rate log so far (rows, ``kernel.LOG_COLUMNS``)."""
        return self.log[:self.C[K.C_LOG_N]].copy()

    def drain_log(self) -> np.ndarray:
        rows = self.log_rows()
        self.C[K.C_LOG_N] = 0
        return rows


_WARM = [False]


def warmup() -> None:
    """Load (or compile) the flight-controller and plant kernels once per process, so run timings do not
    include the JIT."""
    if _WARM[0]:
        return
    from ..control.pid import pid3

    VehicleSim(Params(), duration_hint_s=0.01).advance_ticks(2 * 20)
    pid3(np.zeros((3, 4)), np.zeros((3, 3)), 1.0, 1.0, 1.0, True, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    _WARM[0] = True
