"""The ground station: the outer controller at 100 Hz against a live MAVLink 2 link (Alg. 2 lines 4, 18).

Each cycle ``k`` is released at the absolute time ``t_start + k / outer_rate_hz`` (never ``sleep(period)``,
which accumulates drift); while waiting, the loop reads the link (``select``), so telemetry and TIMESYNC
replies are time-stamped as they arrive. A cycle reads the latest measurement (Alg. 2 line 4), runs the
controller, and writes SET_ATTITUDE_TARGET (line 18). Cycles released more than one period late are
skipped and counted as deadline misses.

Telemetry gaps: a measurement is fed to the controller as new only once per vehicle time stamp. If no
ATTITUDE with a newer time stamp has arrived since the last cycle (a repeated frame, or the next one not yet
in), the measurement is predicted forward with its own rates (angles += rates * gap, z += vz * gap, ``gap``
= time since the newest stamp arrived): state ``stale`` while the gap is at most two periods (jitter), then
``predicted`` up to ``predict_limit_s`` (a telemetry gap); after that the station holds: it sends zero body
rates with the last thrust and does not update the controller (so integrators do not wind up on stale
data) until telemetry returns.

Delay: the link's round trip is measured with TIMESYNC (2 Hz). The loop delay has two halves, and the
MPC-PID's predictor (``control.delay``) propagates the measured state from ``Measurement.t_s`` to
``t + input_delay`` under the commands already sent, each taking effect ``input_delay`` after it was sent:

* uplink (command latency): ``controller.set_input_delay(median RTT / 2)`` - when a command acts;
* downlink (telemetry age): each measurement is stamped with the time it was taken on the vehicle,
  ``time_boot_ms`` mapped to the local clock with the TIMESYNC offset (``local = vehicle + offset``,
  ``offset = t_request + RTT / 2 - tc1``, median of the last 9), expressed on the flight's time axis. The
  prediction window then spans the measurement's whole age plus the uplink latency (the full loop delay).

Stamping the measurement (rather than passing the full RTT as the input delay) keeps the command buffer's
effect times physical (a command acts RTT/2 after it leaves, not RTT) and also covers how long the frame
waited on the vehicle and on the ground. The PID ignores both, as in the paper's baseline.

Before the flight the station sets the vehicle's rate-loop gains to ``controller.inner_rate_gains`` with
PARAM_SET and waits for every PARAM_VALUE echo: the PID's rate loop then runs on the flight controller
exactly as MPC-PID's does, and a vehicle that refuses our packets (e.g. a signing key mismatch) is
detected before anything is flown.
"""

from __future__ import annotations

import enum
import math
import select
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from ..control.base import MAX_INPUT_DELAY_S, Command, CommandMode, Controller, Measurement, preview_offsets
from ..control.safety import safe_command
from ..errors import ConfigError, LinkError
from ..params import Params
from ..sim.contact_scenarios import commanded_thrust, ground_reference
from .csvlog import CsvLog
from .liveview import Snapshot
from .security import SignatureVerifier, Verdict
from .tlog import TlogWriter
from .wire import (
    GCS_COMPID,
    GCS_SYSID,
    INJECT_COLLISION_CMD,
    RATE_GAIN_PARAM_IDS,
    VEHICLE_SYSID,
    VOLTAGE_COMP_PARAM_ID,
    Decoder,
    Encoder,
    FrameParser,
    TelemetryAssembler,
    torque_scale_nm,
)


class ConnectError(LinkError):
    """The vehicle did not answer (no telemetry) or refused our packets before the flight started."""


@dataclass
class FlyConfig:
    params: Params
    scenario: Any  # sim.scenarios.Scenario
    key: bytes | None = None
    log_dir: Path | None = None
    connect_timeout_s: float = 5.0
    predict_limit_s: float = 0.1
    timesync_rate_hz: float = 2.0
    heartbeat_rate_hz: float = 1.0
    retry_period_s: float = 0.2  # connect phase: HEARTBEAT / PARAM_SET retries
    serial_idle_flush_s: float = 0.02
    phase_lock_s: float = 1.0  # telemetry observed before the flight to phase-lock the loop to it
    phase_margin_s: float = 0.0005


class FlyStopReason(enum.StrEnum):
    """Why ``fly`` ended (a str: the JSON result and the event log show the value)."""

    COMPLETED = "completed"
    INTERRUPTED = "interrupted"  # Ctrl-C / SIGTERM
    LINK_CLOSED = "link closed"  # the port closed mid-flight
    STOPPED = "stopped"  # stop() from another thread


class TelemetryState(enum.StrEnum):
    """How fresh the measurement of a control cycle is (:meth:`GroundStation.estimate`); a str: the time series
    log and the events show the value."""

    FRESH = "fresh"  # a newer sample arrived since the last cycle
    STALE = "stale"  # none newer, within two periods (jitter): predicted forward, not re-fed
    PREDICTED = "predicted"  # a gap up to predict_limit_s: predicted forward
    HOLD = "hold"  # no telemetry, or too old to predict from: hold the last command


@dataclass
class FlyStats:
    msgs_sent: int = 0
    msgs_received: int = 0
    msgs_dropped: int = 0  # vehicle frames missing from its sequence numbers (lost or corrupted)
    msgs_rejected: int = 0  # telemetry failing the signature check (with a key)
    send_errors: int = 0
    cycles: int = 0
    deadline_misses: int = 0
    predicted_cycles: int = 0
    hold_cycles: int = 0
    stale_cycles: int = 0  # no newer ATTITUDE time stamp since the last cycle (jitter): predicted, not re-fed
    telemetry_gaps: int = 0
    vehicle_failsafe_events: int = 0
    unsafe_commands: int = 0  # non-finite commands replaced by hover (control.safety.safe_command)
    voltages_v: list[float] = field(default_factory=list)
    rtts_s: list[float] = field(default_factory=list)
    clock_offsets_s: list[float] = field(default_factory=list)  # TIMESYNC: local clock - vehicle clock
    measurement_ages_s: list[float] = field(default_factory=list)  # vehicle sample -> controller, fresh cycles
    lateness_s: list[float] = field(default_factory=list)
    solve_times_s: list[float] = field(default_factory=list)
    events: list[str] = field(default_factory=list)


class GroundStation:
    def __init__(self, config: FlyConfig, transport, controller: Controller, clock=time.monotonic) -> None:
        self.cfg = config
        self.params = config.params
        self.transport = transport
        self.controller = controller
        self.clock = clock
        self.encoder = Encoder(GCS_SYSID, GCS_COMPID, config.key, link_id=1)
        self.decoder = Decoder()
        self.parser = FrameParser()
        self.verifier = SignatureVerifier(config.key) if config.key is not None else None
        self.telemetry = TelemetryAssembler(torque_scale_nm=torque_scale_nm(self.params.vehicle))
        self.stats = FlyStats()
        self.param_acks: dict[str, float] = {}
        self.vehicle_status: int | None = None
        self.vehicle_texts: list[str] = []
        self._last_seq: int | None = None
        self._timesync_pending: dict[int, float] = {}
        self._input_delay_s: float | None = None
        self._clock_offset_s: float | None = None  # local clock = vehicle clock + offset (TIMESYNC)
        self._last_fed_vehicle_t_s = -math.inf  # vehicle time stamp of the last measurement fed as new
        self._flight_s = 0.0
        self._flight_wall_s = 0.0
        self._attitude_arrivals: list[float] = []
        self.injection_result: int | None = None  # COMMAND_ACK of the SITL's collision injection
        self._stop = False
        self._t0 = clock()
        self.snapshot: Snapshot | None = None  # the latest cycle, for the live view (read from another thread)
        self._ts_log: CsvLog | None = None
        self._ev_log: CsvLog | None = None
        self._tlog: TlogWriter | None = None
        if config.log_dir is not None:
            d = Path(config.log_dir)
            self._ts_log = CsvLog(d / "fly-timeseries.csv", [
                "t_s", "ref_z_m", "ref_roll_rad", "ref_pitch_rad", "ref_yaw_rad", "roll_rad", "pitch_rad",
                "yaw_rad", "p_rad_s", "q_rad_s", "r_rad_s", "z_m", "vz_m_s", "voltage_v", "telemetry_age_ms",
                "estimate", "cmd_p_rad_s", "cmd_q_rad_s", "cmd_r_rad_s", "cmd_thrust_n", "lateness_ms",
                "solve_time_us", "rtt_ms"])
            try:
                self._ev_log = CsvLog(d / "fly-events.csv", ["t_s", "event", "detail"])
                self._tlog = TlogWriter(d / "fly.tlog")
            except ConfigError:
                self.close_logs()
                raise

    def stop(self) -> None:
        self._stop = True

    def now_s(self) -> float:
        return self.clock() - self._t0

    def event(self, what: str, detail: str = "") -> None:
        t = self.now_s()
        if len(self.stats.events) < 1000:
            self.stats.events.append(f"t={t:.3f}s {what} {detail}".rstrip())
        if self._ev_log is not None:
            self._ev_log.row([t, what, detail])

    # ---- link ------------------------------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        if self.transport.send_to(data):
            self.stats.msgs_sent += 1
            if self._tlog is not None:
                self._tlog.write(data)
        else:
            self.stats.send_errors += 1

    def _pump(self, until_s: float) -> None:
        """Read the link until the clock reaches ``until_s`` (absolute, our clock)."""
        fd = self.transport.fileno()
        while True:
            rem = until_s - self.clock()
            if rem <= 0:
                break
            try:
                r, _, _ = select.select([fd], [], [], rem)
            except InterruptedError:
                r = []
            if r:
                self._receive()
        self._receive()

    def _receive(self) -> None:
        now = self.clock()
        for data, _peer, datagram in self.transport.receive():
            self.parser.last_rx_s = now
            frames = self.parser.feed(data)
            if datagram:
                frames += self.parser.flush()
            for f in frames:
                self._handle(f, now)
        if self.parser.pending_bytes and now - self.parser.last_rx_s > self.cfg.serial_idle_flush_s:
            for f in self.parser.flush():
                self._handle(f, now)

    def _handle(self, frame, now: float) -> None:
        if frame.sysid != VEHICLE_SYSID:
            return
        if self.verifier is not None and self.verifier.check(frame) is not Verdict.ACCEPTED:
            self.stats.msgs_rejected += 1
            return
        msg = self.decoder.decode(frame)
        if msg is None:
            return
        self.stats.msgs_received += 1
        if self._tlog is not None:
            self._tlog.write(frame.raw)
        if self._last_seq is not None:
            self.stats.msgs_dropped += (frame.seq - self._last_seq - 1) % 256
        self._last_seq = frame.seq
        kind = msg.get_type()
        if kind in ("ATTITUDE", "LOCAL_POSITION_NED", "SYS_STATUS", "ACTUATOR_CONTROL_TARGET"):
            if self.telemetry.update(msg, now) and len(self._attitude_arrivals) < 4096:
                self._attitude_arrivals.append(now)
        elif kind == "TIMESYNC" and msg.tc1 != 0:
            sent = self._timesync_pending.pop(msg.ts1, None)
            if sent is not None:
                rtt = now - sent
                self.stats.rtts_s.append(rtt)
                # the vehicle read its clock (tc1) half a round trip after we sent the request
                if len(self.stats.clock_offsets_s) < 100_000:
                    self.stats.clock_offsets_s.append(sent + rtt / 2.0 - msg.tc1 / 1e9)
                self._clock_offset_s = statistics.median(self.stats.clock_offsets_s[-9:])
                self._update_input_delay()
        elif kind == "COMMAND_ACK" and msg.command == INJECT_COLLISION_CMD:
            self.injection_result = int(msg.result)
        elif kind == "PARAM_VALUE":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
            self.param_acks[name] = float(msg.param_value)
        elif kind == "HEARTBEAT":
            if msg.system_status != self.vehicle_status:
                if self.vehicle_status is not None:
                    states = mavlink2.enums["MAV_STATE"]
                    st = msg.system_status
                    self.event("vehicle status", states[st].name if st in states else str(st))
                self.vehicle_status = msg.system_status
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
            if len(self.vehicle_texts) < 1000:
                self.vehicle_texts.append(text)
            if text.startswith("FAILSAFE entry"):
                self.stats.vehicle_failsafe_events += 1
            self.event("vehicle", text)

    def _update_input_delay(self) -> None:
        recent = self.stats.rtts_s[-9:]
        # a link slower than the controllers accept (2 s round trip) is flown at the largest accepted delay
        delay = min(statistics.median(recent) / 2.0, MAX_INPUT_DELAY_S)
        if self._input_delay_s is None or abs(delay - self._input_delay_s) > 0.5e-3:
            self._input_delay_s = delay
            self.controller.set_input_delay(delay)

    def _timesync(self) -> None:
        now = self.clock()
        ts1 = int(now * 1e9)
        self._timesync_pending[ts1] = now
        if len(self._timesync_pending) > 32:  # unanswered requests: forget the oldest
            del self._timesync_pending[min(self._timesync_pending)]
        self._send(self.encoder.timesync(0, ts1))

    # ---- connect ---------------------------------------------------------------------------------------
    def wanted_params(self) -> dict[str, float]:
        gains = self.controller.inner_rate_gains
        if gains is None:
            raise LinkError(f"controller '{self.controller.name}' sends torques: the link carries body rates")
        want = {}
        for axis, g in enumerate(gains):
            for k, v in enumerate((g.kp, g.ki, g.kd)):
                want[RATE_GAIN_PARAM_IDS[3 * axis + k]] = float(v)
        want[VOLTAGE_COMP_PARAM_ID] = 1.0 if self.controller.voltage_compensation else 0.0
        return want

    def connect(self) -> None:
        want = self.wanted_params()
        deadline = self.clock() + self.cfg.connect_timeout_s
        while True:
            now = self.clock()
            pending = [k for k, v in want.items()
                       if k not in self.param_acks or not math.isclose(self.param_acks[k], v, rel_tol=1e-5,
                                                                       abs_tol=1e-9)]
            if not pending and self.telemetry.measurement() is not None:
                break
            if now >= deadline:
                if self.telemetry.attitude_count == 0:
                    extra = (f" ({self.stats.msgs_rejected} rejected: wrong or missing --key?)"
                             if self.stats.msgs_rejected else "")
                    raise ConnectError(
                        f"no telemetry from the vehicle within {self.cfg.connect_timeout_s:g} s{extra}")
                refused = [t for t in self.vehicle_texts if t.startswith("REJECTED")]
                why = f": vehicle says '{refused[-1]}'" if refused else ""
                raise ConnectError(f"vehicle did not acknowledge {len(pending)} rate-loop parameter(s) "
                                   f"within {self.cfg.connect_timeout_s:g} s{why} (signing key mismatch?)")
            self._send(self.encoder.heartbeat(False, mavlink2.MAV_STATE_ACTIVE))
            for k in pending:
                self._send(self.encoder.param_set(k, want[k]))
            self._timesync()
            self._pump(min(deadline, now + self.cfg.retry_period_s))
        self.event("connected", f"rate gains set ({len(want)} parameters acknowledged)")
        # a second of telemetry: its arrival phase (for phase-locking the loop) and a controller warm-up
        t_end = self.clock() + self.cfg.phase_lock_s
        while self.clock() < t_end:
            self._send(self.encoder.heartbeat(False, mavlink2.MAV_STATE_ACTIVE))
            self._timesync()
            self._pump(min(t_end, self.clock() + self.cfg.retry_period_s))
        self._warm_up()

    def _warm_up(self) -> None:
        """Run the controller on the live measurement without sending anything: first-call costs (JIT
        compilation, solver set-up) are paid here, not in the first real cycles. Reset afterwards."""
        m = self.telemetry.measurement()
        if m is None:
            return
        ref = np.array([m.z_m, 0.0, 0.0, 0.0])
        for k in range(20):
            self.controller.update(k * 0.01, m, ref)
        self.controller.reset()

    def phase_locked_start(self, period_s: float) -> float:
        """First release time >= now + one period, placed ``phase_margin_s`` after telemetry usually arrives.

        Sensor and loop run at the same rate on different clocks; releasing just after the telemetry
        arrives keeps the measurement the controller sees about ``phase_margin_s`` old instead of a
        random 0..period (the phase drifts only with the clocks' rate difference)."""
        base = self.clock() + period_s
        arr = np.asarray(self._attitude_arrivals[-200:])
        if arr.size < 10:
            return base
        phases = np.mod(arr - base, period_s)
        # circular median: unwrap around the circular mean so a phase near 0/period does not split
        ang = phases / period_s * 2 * np.pi
        mean = np.angle(np.mean(np.exp(1j * ang)))
        rel = np.angle(np.exp(1j * (ang - mean)))
        phase = (mean + float(np.median(rel))) / (2 * np.pi) * period_s
        return base + (phase + self.cfg.phase_margin_s) % period_s

    # ---- estimate --------------------------------------------------------------------------------------
    def measurement_time_local(self) -> float:
        """Local-clock time at which the latest ATTITUDE was sampled on the vehicle.

        ``time_boot_ms + offset`` (TIMESYNC), never later than its arrival; before the first TIMESYNC
        answer: the arrival time minus the uplink estimate (symmetric link), or the arrival time."""
        tel = self.telemetry
        if self._clock_offset_s is not None:
            return min(tel.vehicle_t_s + self._clock_offset_s, tel.received_at_s)
        return tel.received_at_s - (self._input_delay_s or 0.0)

    def estimate(self, now: float, t_flight_s: float,
                 period_s: float) -> tuple[Measurement | None, TelemetryState, float]:
        """The measurement for the cycle at flight time ``t_flight_s`` (local clock ``now``), its state
        (fresh | stale | predicted | hold) and the telemetry gap (s since the newest time stamp arrived).

        The measurement is stamped on the flight's time axis with the time it was taken on the vehicle
        (``t_flight_s - (now - measurement_time_local())``), so the MPC-PID's delay predictor covers its age."""
        m = self.telemetry.measurement()
        if m is None:
            return None, TelemetryState.HOLD, math.inf
        gap = now - self.telemetry.advanced_at_s
        t_meas = t_flight_s - (now - self.measurement_time_local())
        last = self._last_fed_vehicle_t_s
        if gap <= 2.0 * period_s and (m.t_s > last or m.t_s < last - 1.0):  # (> 1 s back: the vehicle rebooted)
            self._last_fed_vehicle_t_s = m.t_s
            if len(self.stats.measurement_ages_s) < 100_000:
                self.stats.measurement_ages_s.append(t_flight_s - t_meas)
            fresh = Measurement(t_meas, m.euler_rad, m.rates_rad_s, m.z_m, m.vz_m_s, m.voltage_v, m.applied_torque_nm)
            return fresh, TelemetryState.FRESH, gap
        if gap <= self.cfg.predict_limit_s:
            # already fed (or late): predict forward instead of feeding the same frame as new
            eul = m.euler_rad + m.rates_rad_s * gap  # small-angle: Euler rates ~ body rates near level
            pred = Measurement(t_meas + gap, eul, m.rates_rad_s, m.z_m + m.vz_m_s * gap, m.vz_m_s, m.voltage_v,
                               m.applied_torque_nm)
            return pred, (TelemetryState.STALE if gap <= 2.0 * period_s else TelemetryState.PREDICTED), gap
        return None, TelemetryState.HOLD, gap

    # ---- flight ----------------------------------------------------------------------------------------
    def fly(self) -> dict:
        sc = self.cfg.scenario
        rate_hz = self.params.timing.outer_rate_hz
        period = 1.0 / rate_hz
        n_cycles = int(round(sc.duration_s * rate_hz))
        ts_period = 1.0 / self.cfg.timesync_rate_hz
        hb_period = 1.0 / self.cfg.heartbeat_rate_hz
        self.controller.reset()
        if self._input_delay_s is not None:
            self.controller.set_input_delay(self._input_delay_s)
        hover = self.params.vehicle.hover_thrust_n
        rotor_max_n = self.params.vehicle.rotor_thrust_max_n
        thrust_share = sc.effective_thrust_fraction is not None
        ground_pending = sc.kind == "ground-roll"  # hold the altitude of the first measurement (the floor's)
        last_cmd = Command(CommandMode.RATES, np.zeros(3), hover)
        t_rec: list[float] = []
        ref_rec: list[np.ndarray] = []
        meas_rec: list[np.ndarray] = []
        z_rec: list[float] = []
        last_state = TelemetryState.FRESH
        stop_reason = FlyStopReason.COMPLETED
        t_start = self.phase_locked_start(period)
        next_ts = next_hb = t_start
        k = 0
        inject_sends = 0
        self.event("flight start", f"{self.controller.name} {sc.kind} {sc.angle_deg:g} deg {sc.axis}")
        try:
            while k < n_cycles and not self._stop:
                release = t_start + k * period
                self._pump(release)
                now = self.clock()
                late = now - release
                if late > period:  # released more than a period late: skip the missed cycles
                    skipped = int(late // period)
                    self.stats.deadline_misses += skipped
                    k += skipped
                    if k >= n_cycles:
                        break
                    release = t_start + k * period
                    late = now - release
                t_flight = k * period
                ref = sc.reference_at(t_flight)
                offsets = preview_offsets(self.controller)  # read every cycle: a measured delay moves them
                ctrl_ref = sc.reference_at(t_flight + offsets) if offsets.size else ref
                meas, state, age = self.estimate(now, t_flight, period)
                self.stats.stale_cycles += state is TelemetryState.STALE
                # jitter is not a telemetry gap
                link_state = TelemetryState.FRESH if state is TelemetryState.STALE else state
                if link_state is not last_state:
                    if link_state is not TelemetryState.FRESH:
                        self.stats.telemetry_gaps += (link_state is TelemetryState.PREDICTED
                                                      or last_state is TelemetryState.FRESH)
                    self.event(f"telemetry {link_state}", f"age {age * 1000:.0f} ms")
                    last_state = link_state
                solve_s = math.nan
                if meas is None:
                    self.stats.hold_cycles += 1
                    cmd = Command(CommandMode.RATES, np.zeros(3), last_cmd.thrust_n)
                else:
                    self.stats.predicted_cycles += state is TelemetryState.PREDICTED
                    if ground_pending:
                        sc, ground_pending = ground_reference(sc, meas.z_m), False
                        c = self.params.contact
                        if meas.z_m > c.cage_radius_m + abs(c.cage_center_offset_m) + 0.1:  # not on a z = 0 floor
                            self.event("ground-roll off the floor", f"the vehicle is at {meas.z_m:.2f} m: the altitude "
                                       "reference holds it there (start the SITL with --start ground)")
                        ref = sc.reference_at(t_flight)
                        ctrl_ref = sc.reference_at(t_flight + offsets) if offsets.size else ref
                    c0 = time.perf_counter()
                    cmd = self.controller.update(t_flight, meas, ctrl_ref)
                    solve_s = time.perf_counter() - c0
                    self.stats.solve_times_s.append(solve_s)
                    if thrust_share:  # ground-roll: the scenario's share of the weight, not the altitude hold's
                        cmd = commanded_thrust(self.params, sc, cmd, meas.euler_rad)
                    cmd, replaced = safe_command(self.params, cmd)
                    self.stats.unsafe_commands += replaced
                    if cmd.mode != CommandMode.RATES:
                        raise LinkError("controller returned a torque command: the link carries body rates")
                self._send(self.encoder.set_attitude_target(t_flight, cmd, rotor_max_n))
                if sc.kind == "disturbance" and t_flight + 1e-9 >= sc.disturbance_time_s and inject_sends < 3:
                    # SITL hook: the collision happens in the vehicle's plant; sent thrice (lossy links), one id
                    inject_sends += 1
                    self._send(self.encoder.inject_collision(sc.axis_index, math.radians(sc.disturbance_rate_deg_s),
                                                             injection_id=1))
                last_cmd = cmd
                done = self.clock()
                if done - release > period:
                    self.stats.deadline_misses += 1
                self.stats.lateness_s.append(late)
                self.stats.cycles += 1
                if now >= next_ts:
                    self._timesync()
                    next_ts += ts_period
                if now >= next_hb:
                    self._send(self.encoder.heartbeat(False, mavlink2.MAV_STATE_ACTIVE))
                    next_hb += hb_period
                raw = self.telemetry.measurement()
                if raw is not None:
                    t_rec.append(t_flight)
                    ref_rec.append(ref)
                    meas_rec.append(raw.euler_rad)
                    z_rec.append(raw.z_m)
                    self.stats.voltages_v.append(raw.voltage_v)
                    self._publish(t_flight, ref, raw, link_state)
                if self._ts_log is not None:
                    r = raw
                    vals = ([*r.euler_rad, *r.rates_rad_s, r.z_m, r.vz_m_s, r.voltage_v] if r is not None
                            else [math.nan] * 9)
                    rtt = self.stats.rtts_s[-1] * 1000.0 if self.stats.rtts_s else math.nan
                    self._ts_log.row([t_flight, *map(float, ref), *map(float, vals), age * 1000.0, state,
                                      *map(float, cmd.setpoint), float(cmd.thrust_n), late * 1000.0,
                                      solve_s * 1e6, rtt])
                k += 1
        except KeyboardInterrupt:
            stop_reason = FlyStopReason.INTERRUPTED
        except LinkError as exc:
            if isinstance(exc, ConnectError) or "closed" not in str(exc):
                raise
            stop_reason = FlyStopReason.LINK_CLOSED
            self.event("link closed", str(exc))
        if self._stop:
            stop_reason = FlyStopReason.STOPPED
        self.event("flight end", stop_reason)
        self.close_logs()
        self._flight_s = min(k, n_cycles) * period  # flight time covered (skipped cycles included)
        self._flight_wall_s = max(self.clock() - t_start, 0.0)
        return self._result(np.array(t_rec), np.array(ref_rec).reshape(-1, 4),
                            np.array(meas_rec).reshape(-1, 3), np.array(z_rec), stop_reason)

    def _publish(self, t_flight: float, ref: np.ndarray, raw: Measurement, state: TelemetryState) -> None:
        s = self.stats
        expected = s.msgs_received + s.msgs_dropped
        self.snapshot = Snapshot(
            t_flight, self.cfg.scenario.duration_s, tuple(math.degrees(float(v)) for v in ref[1:4]),
            tuple(math.degrees(float(v)) for v in raw.euler_rad), s.rtts_s[-1] * 1000.0 if s.rtts_s else math.nan,
            s.msgs_dropped / expected if expected else 0.0, s.deadline_misses, s.cycles, state, self.vehicle_status)

    def close_logs(self) -> None:
        for log in (self._ts_log, self._ev_log, self._tlog):
            if log is not None:
                log.close()
        self._ts_log = self._ev_log = self._tlog = None

    # ---- result ----------------------------------------------------------------------------------------
    def _result(self, t: np.ndarray, ref: np.ndarray, meas: np.ndarray, z: np.ndarray,
                stop_reason: FlyStopReason) -> dict:
        sc = self.cfg.scenario
        ax = sc.axis_index
        out: dict[str, Any] = {}
        if t.size:
            from ..sim.metrics import compute_metrics

            times, _ = sc.step_schedule()
            out.update(compute_metrics(t, ref[:, 1 + ax], meas[:, ax], step_times_s=times,
                                       wrap=sc.axis == "yaw"))
            out["altitude_rmse_m"] = float(np.sqrt(np.mean((z - ref[:, 0]) ** 2)))
        # the ground station only knows what the vehicle told it: the metrics above are computed on the
        # telemetry (the flight controller's 10 ms low-passed estimate, as received), where `simulate` uses the
        # plant's true angle (see docs/link.md)
        out["metrics_source"] = "telemetry"
        s = self.stats
        lat_ms = np.asarray(s.lateness_s) * 1000.0
        sol_us = np.asarray(s.solve_times_s) * 1e6
        out.update({
            "controller": self.controller.name,
            "params": self.params.name,
            "scenario": sc.kind,
            "axis": sc.axis,
            "angle_deg": sc.angle_deg,
            "duration_s": sc.duration_s,
            "stop_reason": stop_reason,
            "cycles": s.cycles,
            "period_jitter_ms_p50": float(np.percentile(lat_ms, 50)) if lat_ms.size else None,
            "period_jitter_ms_p99": float(np.percentile(lat_ms, 99)) if lat_ms.size else None,
            "period_jitter_ms_max": float(np.max(lat_ms)) if lat_ms.size else None,
            "deadline_misses": s.deadline_misses,
            "solve_time_us_median": float(np.median(sol_us)) if sol_us.size else None,
            "solve_time_us_p99": float(np.percentile(sol_us, 99)) if sol_us.size else None,
            "link_rtt_ms_median": float(np.median(s.rtts_s) * 1000.0) if s.rtts_s else None,
            "link_rtt_ms_max": float(np.max(s.rtts_s) * 1000.0) if s.rtts_s else None,
            "input_delay_ms": self._input_delay_s * 1000.0 if self._input_delay_s is not None else None,
            # vehicle sample -> controller (downlink latency + waiting), the part the time stamps compensate
            "measurement_age_ms_median": (float(np.median(s.measurement_ages_s)) * 1000.0
                                          if s.measurement_ages_s else None),
            "clock_offset_ms": self._clock_offset_s * 1000.0 if self._clock_offset_s is not None else None,
            "msgs_sent": s.msgs_sent,
            "msgs_received": s.msgs_received,
            "msgs_dropped": s.msgs_dropped,
            "msgs_rejected": s.msgs_rejected,
            "crc_errors": self.parser.stats.errors,
            "send_errors": s.send_errors,
            "telemetry_gaps": s.telemetry_gaps,
            "predicted_cycles": s.predicted_cycles,
            "hold_cycles": s.hold_cycles,
            "stale_cycles": s.stale_cycles,
            "vehicle_failsafe_events": s.vehicle_failsafe_events,
            "signing": self.verifier is not None,
            "seed": sc.seed,
            "disturbance_injected": (self.injection_result == mavlink2.MAV_RESULT_ACCEPTED
                                     if sc.kind == "disturbance" else None),
            "wall_time_s": self.now_s(),
            "sim_time_s": self._flight_s,  # flight seconds flown (the cycles' time axis)
            # as in `simulate`: flight seconds per wall second of the flight loop (~1: real time)
            "realtime_factor": (self._flight_s / self._flight_wall_s if self._flight_wall_s > 0 else None),
            "unsafe_commands": s.unsafe_commands,
            "min_voltage_v": min(s.voltages_v) if s.voltages_v else None,
        })
        cs = self.controller.stats
        out["fallbacks"] = cs.fallbacks
        out["rejected_measurements"] = cs.rejected_measurements
        return out
