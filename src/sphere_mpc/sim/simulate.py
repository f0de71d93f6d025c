"""Closed-loop simulation: an outer controller (any :class:`~sphere_mpc.control.base.Controller`) over
the simulated link around :class:`~sphere_mpc.sim.vehicle.VehicleSim`, on integer base ticks."""

from __future__ import annotations

import csv
import enum
import io
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..atomic import atomic_write_text
from ..control.base import Controller, preview_offsets
from ..control.safety import safe_command
from ..model.state import X_Z
from ..params import Params
from . import kernel as K
from .backends import PlantBackend
from .contact_scenarios import check_contact_kind, commanded_thrust, ground_reference, place
from .link import LinkChannel
from .metrics import compute_metrics
from .scenarios import Scenario
from .vehicle import VehicleSim, warmup


class StopReason(enum.StrEnum):
    """Why a simulation ended (a str: JSON and messages show the value)."""

    COMPLETED = "completed"
    NON_FINITE_STATE = "non-finite state"  # the vehicle state diverged
    INTERRUPTED = "interrupted"  # Ctrl-C


@dataclass
class SimResult:
    """Time series of one run (inner-loop rate rows) plus what the run counted.

    ``log`` has columns :data:`sphere_mpc.sim.kernel.LOG_COLUMNS` (true state, filtered measurements,
    flight-controller setpoint, torques, duty); ``reference`` is (n, 4) [z, roll, pitch, yaw] at the
    same times.
    """

    scenario: Scenario
    params_name: str
    controller_name: str
    log: np.ndarray
    reference: np.ndarray
    wall_time_s: float
    stop_reason: StopReason = StopReason.COMPLETED
    link_sent: int = 0
    link_dropped: int = 0
    commands_delivered: int = 0
    unsafe_commands: int = 0
    controller_stats: dict = field(default_factory=dict)
    counters: dict = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        return self.log[:, K.LOG_COLUMNS.index(name)]

    @property
    def t_s(self) -> np.ndarray:
        return self.column("t_s")

    @property
    def euler_rad(self) -> np.ndarray:
        return self.log[:, 1:4]

    @property
    def rates_rad_s(self) -> np.ndarray:
        return self.log[:, 4:7]

    @property
    def rotor_speed_rad_s(self) -> np.ndarray:
        return self.log[:, 9:13]

    @property
    def z_m(self) -> np.ndarray:
        return self.column("z_m")

    @property
    def voltage_v(self) -> np.ndarray:
        return self.column("voltage_v")

    @property
    def sim_time_s(self) -> float:
        return float(self.scenario.duration_s)

    def metrics(self) -> dict:
        """Tracking metrics of the commanded axis plus run figures (see :mod:`sphere_mpc.sim.metrics`)."""
        ax = self.scenario.axis_index
        times, vals = self.scenario.step_schedule()
        m = compute_metrics(self.t_s, self.reference[:, 1 + ax], self.euler_rad[:, ax],
                            step_times_s=times, wrap=self.scenario.axis == "yaw")
        m.update({
            "sim_time_s": self.sim_time_s,
            "wall_time_s": self.wall_time_s,
            "realtime_factor": self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf,
            "seed": self.scenario.seed,
            "controller": self.controller_name,
            "params": self.params_name,
            "scenario": self.scenario.kind,
            "axis": self.scenario.axis,
            "latency_ms": self.scenario.latency_s * 1000.0,
            "loss": self.scenario.loss,
            "stop_reason": self.stop_reason,
            "link_sent": self.link_sent,
            "link_dropped": self.link_dropped,
            "unsafe_commands": self.unsafe_commands,
            "altitude_rmse_m": float(np.sqrt(np.mean((self.z_m - self.reference[:, 0]) ** 2))),
            "min_voltage_v": float(np.min(self.voltage_v)),
        })
        m.update(self.controller_stats)
        return m

    def write_csv(self, path: str | Path) -> Path:
        """Write the time series (log columns plus the reference) atomically."""
        header = list(K.LOG_COLUMNS) + ["ref_z_m", "ref_roll_rad", "ref_pitch_rad", "ref_yaw_rad"]
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(header)
        for row in np.hstack([self.log, self.reference]):
            w.writerow([f"{v:.9g}" for v in row])
        return atomic_write_text(path, buf.getvalue())


def _solve_time_stats(times_s: list[float]) -> dict:
    if not times_s:
        return {}
    us = np.asarray(times_s) * 1e6
    return {"solve_time_us_median": float(np.median(us)), "solve_time_us_p99": float(np.percentile(us, 99)),
            "solve_time_us_max": float(np.max(us)), "solves": int(us.size)}


class ReferenceFeed:
    """The reference each outer cycle ``i`` (at ``i / rate``) gives the controller: (4,) now, or (K, 4) at
    ``t + offsets``; sampled from the scenario in chunks of cycles (one vectorised evaluation per chunk)."""

    CHUNK = 1024

    def __init__(self, scenario: Scenario, rate_hz: float, offsets_s: np.ndarray) -> None:
        self.scenario = scenario
        self.rate_hz = float(rate_hz)
        self.offsets_s = np.asarray(offsets_s, dtype=float).reshape(-1)
        self._i0 = -self.CHUNK
        self._block = np.zeros((0, 4))

    def at(self, i: int) -> np.ndarray:
        j = i - self._i0
        if not 0 <= j < self.CHUNK:
            self._i0, j = i, 0
            t = (i + np.arange(self.CHUNK)) / self.rate_hz
            k = self.offsets_s.size
            if k == 0:
                self._block = self.scenario.reference_at(t)
            else:
                self._block = self.scenario.reference_at((t[:, None] + self.offsets_s[None, :]).ravel()).reshape(
                    self.CHUNK, k, 4)
        return self._block[j]


def simulate(params: Params, controller: Controller, scenario: Scenario, *, plant: PlantBackend | None = None,
             log_rate_hz: float | None = None) -> SimResult:
    """Run ``scenario`` with ``controller`` on the simulated vehicle and link; returns a SimResult.

    The outer controller runs at ``timing.outer_rate_hz`` and sees the flight controller's filtered
    measurement; its command crosses a :class:`LinkChannel` (latency, loss) to the flight controller.
    ``plant`` is the plant backend (:mod:`.backends`; default the compiled rigid body, a new one per run);
    ``log_rate_hz`` the rate of the logged time series (a divisor of the plant rate; default the inner loop's
    rate), on which the metrics are computed. Same params, controller, scenario (seed included) and backend ->
    identical output.
    """
    if scenario.battery_soc_initial is not None:
        params = replace(params, battery=replace(params.battery, soc_initial=scenario.battery_soc_initial))
    tm = params.timing
    check_contact_kind(scenario, plant)
    warmup()
    wall0 = time.perf_counter()
    seeds = np.random.SeedSequence(scenario.seed).spawn(2)
    veh = VehicleSim(params, seed=int(seeds[0].generate_state(1)[0]), rate_gains=controller.inner_rate_gains,
                     voltage_compensation=controller.voltage_compensation,
                     mass_scale=scenario.mass_scale, drag_scale=scenario.drag_scale, initial_z_m=scenario.z_ref_m,
                     wind=scenario.wind, disturbances=scenario.all_disturbances(),
                     log_capacity=int(scenario.duration_s * (log_rate_hz or tm.inner_rate_hz)) + 8,
                     duration_hint_s=scenario.duration_s, backend=plant, log_rate_hz=log_rate_hz,
                     initial_offsets=scenario.initial_offsets(),
                     placement=lambda backend, x: place(backend, x, scenario))
    scenario = ground_reference(scenario, veh.x[X_Z])  # placed on the floor: hold the altitude it rests at
    link = LinkChannel(scenario.latency_s, scenario.loss, np.random.default_rng(seeds[1]))
    controller.reset()
    controller.set_input_delay(scenario.latency_s)
    outer_div = veh.base_hz // tm.outer_rate_hz
    n_outer = int(round(scenario.duration_s * tm.outer_rate_hz))
    # sampled every cycle as it is (ramps and sines too), over the future times the controller asks for
    feed = ReferenceFeed(scenario, tm.outer_rate_hz, preview_offsets(controller))
    unsafe = 0
    thrust_override = scenario.effective_thrust_fraction is not None
    stop = StopReason.COMPLETED
    try:
        for i in range(n_outer):
            t = i / tm.outer_rate_hz
            cmd = controller.update(t, veh.measurement(), feed.at(i))
            if thrust_override:
                cmd = commanded_thrust(params, scenario, cmd, veh.S[K.S_MEAS:K.S_MEAS + 3])
            cmd, replaced = safe_command(params, cmd)
            unsafe += replaced
            arrival = link.send(t)
            if arrival is not None:
                veh.push_command(cmd, arrival)
            veh.advance_ticks(outer_div)
            if not veh.state_is_finite():
                stop = StopReason.NON_FINITE_STATE
                break
    except KeyboardInterrupt:
        stop = StopReason.INTERRUPTED
    log = veh.log_rows()
    reference = scenario.reference_at(log[:, 0]) if len(log) else np.zeros((0, 4))
    stats = controller.stats
    cstats = {"fallbacks": stats.fallbacks, "rejected_measurements": stats.rejected_measurements}
    cstats.update(_solve_time_stats(stats.solve_times_s))
    return SimResult(scenario=scenario, params_name=params.name, controller_name=controller.name, log=log,
                     reference=reference, wall_time_s=time.perf_counter() - wall0, stop_reason=stop,
                     link_sent=link.sent, link_dropped=link.dropped, commands_delivered=veh.commands_delivered,
                     unsafe_commands=unsafe, controller_stats=cstats, counters=veh.counters())
