"""The software-in-the-loop flight controller: the foundation's vehicle in real time behind a MAVLink 2 link.

One loop, one thread: wait (``select``) for bytes or the next deadline, advance the vehicle to the wall
clock (plant 1 kHz, IMU 400 Hz, 200 Hz rate PID, voltage compensation: ``sim.vehicle.VehicleSim`` on
integer ticks, so catching up after a late wake-up integrates the missed ticks without drifting), act on
the frames that have arrived, stream telemetry to every peer that has sent a packet.

Modes (HEARTBEAT ``system_status``): ``standby`` (no command yet: level hover at the initial altitude,
STANDBY), ``active`` (flying the ground station's SET_ATTITUDE_TARGET, ACTIVE), ``failsafe`` (no valid
command for longer than ``failsafe_timeout_s``: level attitude and hold - or descend gently - CRITICAL;
left as soon as a valid command arrives). Standby and failsafe fly the same on-board hold law: body
rates from a P loop on the measured attitude, thrust from the shared altitude hold.

Security: with a key, every frame must carry a valid signature (``security.SignatureVerifier``); unsigned,
badly signed and replayed frames are counted and never acted on. A sender that has not authenticated
only gets telemetry (signing authenticates, it does not encrypt), from a separate bounded peer table,
so forged traffic cannot push an authenticated ground station out of the telemetry stream.

Latency (one way, applied to both directions) and seeded loss are injected here, per frame.

Plant: the compiled rigid body (free air), or the caged vehicle on the contact backend (``plant="mujoco"``) in a
scene (``sim.scenes``: a shipped name or an MJCF file). It starts hovering level at ``initial_z_m`` (``start="air"``)
or at rest on the floor under the scene's origin (``start="ground"``, the ``ground-roll`` placement); on the ground
standby holds level with ``ground_thrust_fraction`` of the hover thrust (the floor carries the rest: the vehicle
stays put) until the ground station takes control and its altitude hold lifts it to its own reference.
"""

from __future__ import annotations

import enum
import math
import select
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from ..control.base import Command, CommandMode, Measurement
from ..errors import ConfigError
from ..params import Params, PidGains
from .csvlog import CsvLog
from .security import LEASE, SignatureVerifier, Verdict, load_signing_state, save_signing_state
from .tlog import TlogWriter
from .transport import Impairment
from .wire import (
    INJECT_COLLISION_CMD,
    MAX_RATE_GAINS,
    RATE_GAIN_PARAM_IDS,
    VEHICLE_COMPID,
    VEHICLE_SYSID,
    VOLTAGE_COMP_PARAM_ID,
    Decoder,
    Encoder,
    FrameParser,
    ParserStats,
    command_from_message,
    torque_scale_nm,
)

COMMAND_TYPES = {"SET_ATTITUDE_TARGET", "PARAM_SET", "COMMAND_LONG"}


class SitlMode(enum.StrEnum):
    """The flight controller's mode (module docstring); a str: logs and the report show the value."""

    STANDBY = "standby"
    ACTIVE = "active"
    FAILSAFE = "failsafe"


MODE_STATUS = {SitlMode.STANDBY: mavlink2.MAV_STATE_STANDBY, SitlMode.ACTIVE: mavlink2.MAV_STATE_ACTIVE,
               SitlMode.FAILSAFE: mavlink2.MAV_STATE_CRITICAL}


@dataclass
class SitlConfig:
    params: Params
    key: bytes | None = None
    latency_s: float = 0.0  # one way, both directions
    loss_probability: float = 0.0  # per frame, both directions
    seed: int = 0
    failsafe_timeout_s: float = 0.5
    failsafe_descent_m_s: float = 0.0  # 0: hold altitude; > 0: descend gently to failsafe_floor_m
    failsafe_floor_m: float = 0.3
    telemetry_rate_hz: float = 100.0  # ATTITUDE + LOCAL_POSITION_NED
    battery_rate_hz: float = 10.0  # SYS_STATUS
    heartbeat_rate_hz: float = 1.0
    hold_rate_hz: float = 100.0  # on-board hold law (standby, failsafe)
    level_gain_per_s: float = 3.0  # hold law: body rate = -gain * angle
    level_rate_limit_rad_s: float = 1.0
    initial_z_m: float = 1.0
    plant: str = "rigid"  # sim.backends name: "rigid" (free air) or "mujoco" (the cage in ``scene``)
    scene: str | None = None  # sim.scenes name or MJCF file (the contact backend only); None: air
    start: str = "air"  # "air": hover at initial_z_m; "ground": at rest on the floor under the scene's origin
    ground_thrust_fraction: float = 0.5  # standby on the ground: share of the hover thrust (floor takes the rest)
    max_peers: int = 8  # authenticated (or, without a key, all) peers
    max_monitor_peers: int = 4  # unauthenticated peers when a key is set
    peer_timeout_s: float = 5.0
    serial_idle_flush_s: float = 0.02  # an incomplete frame older than this on a quiet line is dropped
    log_dir: Path | None = None
    signing_state_path: Path | None = None  # with a key: replay protection kept across restarts


@dataclass
class SitlStats:
    commands_accepted: int = 0
    commands_rejected_unsigned: int = 0
    commands_rejected_bad_signature: int = 0
    commands_rejected_replay: int = 0
    commands_rejected_invalid: int = 0
    commands_rejected_wrong_target: int = 0
    messages_rejected: int = 0  # every frame refused by the signature check, commands included
    params_set: int = 0
    params_rejected: int = 0  # PARAM_SET refused: unknown, out of range, or while ACTIVE
    injections: int = 0  # SITL-only collisions injected on the ground station's request
    timesync_replies: int = 0
    failsafe_entries: int = 0
    failsafe_exits: int = 0
    msgs_received: int = 0
    msgs_sent: int = 0
    injected_losses: int = 0
    send_errors: int = 0
    max_loop_lag_ms: float = 0.0
    telemetry_overruns: int = 0  # telemetry released a whole period or more late (the loop fell behind)
    plant_wall_s: float = 0.0  # wall time spent advancing the vehicle (plant + flight controller)
    max_advance_ms: float = 0.0  # the longest single catch-up of the vehicle to the wall clock
    events: list[str] = field(default_factory=list)

    @property
    def commands_rejected(self) -> int:
        return (self.commands_rejected_unsigned + self.commands_rejected_bad_signature
                + self.commands_rejected_replay + self.commands_rejected_invalid
                + self.commands_rejected_wrong_target)


class _Peer:
    def __init__(self, now_s: float) -> None:
        self.last_seen_s = now_s
        self.authenticated = False


START_MODES = ("air", "ground")


def make_vehicle(config: SitlConfig):
    """The SITL's vehicle (``sim.vehicle.VehicleSim``) on the configured plant, compiled and warmed up; raises
    ConfigError in one line for a bad plant, scene or start (before any socket or log is opened)."""
    from ..sim.backends import make_plant_backend
    from ..sim.contact_scenarios import place
    from ..sim.scenarios import Scenario
    from ..sim.vehicle import VehicleSim

    if config.start not in START_MODES:
        raise ConfigError(f"unknown start '{config.start}' (known: {', '.join(START_MODES)})")
    if config.plant not in ("rigid", "mujoco"):
        raise ConfigError(f"plant '{config.plant}' cannot run in real time here (known: rigid, mujoco)")
    if config.start == "ground" and config.plant != "mujoco":
        raise ConfigError("--start ground needs the contact backend (--plant mujoco --scene NAME|FILE)")
    if not 0.0 <= config.ground_thrust_fraction < 1.0:
        raise ConfigError(f"ground thrust fraction must be in [0, 1), got {config.ground_thrust_fraction:g}")
    params = config.params

    def vehicle(seed: int, **kw):
        backend = make_plant_backend(config.plant, params, config.scene)  # rigid + a non-air scene: refused
        placement = None
        if config.plant == "mujoco":  # on the floor, or hovering; either way not inside the scene's geometry
            start = Scenario(kind="ground-roll" if config.start == "ground" else "hover", z_ref_m=config.initial_z_m)
            placement = lambda b, x: place(b, x, start)  # noqa: E731 - no floor under the origin: one line
        return VehicleSim(params, seed=seed, initial_z_m=config.initial_z_m, backend=backend, placement=placement,
                          **kw)

    # compile (numba; the scene) and warm up on a throwaway vehicle, so the real-time clock starts on a warm loop
    vehicle(config.seed, rate_gains=tuple(params.pid.rate_gains)).advance_to(0.05)
    return vehicle(config.seed, rate_gains=tuple(params.pid.rate_gains), voltage_compensation=True)


MAX_PARSERS = 64  # one framing state per sender address; least recently heard evicted beyond this


class SitlFlightController:
    """See the module docstring. ``run()`` until ``stop()`` / Ctrl-C / a closed port; ``report()`` after."""

    def __init__(self, config: SitlConfig, transport, clock=time.monotonic, vehicle=None) -> None:
        """``vehicle``: from :func:`make_vehicle` (the command line builds it before opening the port); None:
        built here."""
        from ..control.pid import AltitudeHold, tilt_compensate

        self.cfg = config
        self.params = config.params
        self.transport = transport
        self.clock = clock
        self._tilt_compensate = tilt_compensate
        self.rate_gains: list[PidGains] = list(self.params.pid.rate_gains)
        self.voltage_compensation = True
        self.sim = vehicle if vehicle is not None else make_vehicle(config)
        self.on_ground = config.start == "ground"  # standby sits on the floor instead of hovering
        self.hold = AltitudeHold(self.params)
        self.encoder = Encoder(VEHICLE_SYSID, VEHICLE_COMPID, config.key, link_id=0)
        self._torque_scale = torque_scale_nm(self.params.vehicle)
        self.decoder = Decoder()
        self.verifier = SignatureVerifier(config.key) if config.key is not None else None
        self._state_path = config.signing_state_path if self.verifier is not None else None
        if self._state_path is not None:
            state = load_signing_state(self._state_path)
            if state is not None:
                self.verifier.restore(state)
            save_signing_state(self._state_path, self.verifier, LEASE)  # unwritable: refused before the flight
        self.rx = Impairment(config.latency_s, config.loss_probability, seed=config.seed * 2 + 1)
        self.tx = Impairment(config.latency_s, config.loss_probability, seed=config.seed * 2 + 2)
        self.parser_stats = ParserStats()
        self.parsers: dict[Any, FrameParser] = {}
        self.peers: dict[Any, _Peer] = {}
        self.monitors: dict[Any, _Peer] = {}
        self.stats = SitlStats()
        self.mode = SitlMode.STANDBY
        self.mode_since_s = 0.0
        self.last_command_s: float | None = None
        self.last_command = Command(CommandMode.RATES, np.zeros(3), self.params.vehicle.hover_thrust_n)
        self.hold_z_m = self.sim.measurement().z_m if self.on_ground else config.initial_z_m
        self.hold_yaw_rad = 0.0
        self.failsafe_entry_times_s: list[float] = []
        self.failsafe_exit_times_s: list[float] = []
        self._stop = False
        self._t0: float | None = None
        self._last_reject_notice_s = -math.inf
        self._last_param_notice_s = -math.inf
        self._injections: set[int] = set()
        self._ts_log: CsvLog | None = None
        self._ev_log: CsvLog | None = None
        self._tlog: TlogWriter | None = None
        if config.log_dir is not None:
            d = Path(config.log_dir)
            self._ts_log = CsvLog(d / "sitl-timeseries.csv", [
                "t_s", "mode", "roll_rad", "pitch_rad", "yaw_rad", "p_rad_s", "q_rad_s", "r_rad_s", "z_m",
                "vz_m_s", "voltage_v", "true_roll_rad", "true_pitch_rad", "true_yaw_rad", "cmd_p_rad_s",
                "cmd_q_rad_s", "cmd_r_rad_s", "cmd_thrust_n", "loop_lag_ms", "commands_accepted",
                "commands_rejected"])
            try:
                self._ev_log = CsvLog(d / "sitl-events.csv", ["t_s", "event", "detail"])
                self._tlog = TlogWriter(d / "sitl.tlog")
            except ConfigError:
                self.close_logs()
                raise

    # ---- time ------------------------------------------------------------------------------------------
    def now_s(self) -> float:
        if self._t0 is None:
            self._t0 = self.clock()
        return self.clock() - self._t0

    def stop(self) -> None:
        self._stop = True

    # ---- events ----------------------------------------------------------------------------------------
    def event(self, now_s: float, what: str, detail: str = "", notify: bool = True,
              severity: int = mavlink2.MAV_SEVERITY_WARNING) -> None:
        if len(self.stats.events) < 1000:
            self.stats.events.append(f"t={now_s:.3f}s {what} {detail}".rstrip())
        if self._ev_log is not None:
            self._ev_log.row([now_s, what, detail])
        if notify:
            self._broadcast(now_s, self.encoder.statustext(f"{what} {detail}".strip(), severity))

    # ---- the loop --------------------------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> SitlStats:
        period = 1.0 / self.cfg.telemetry_rate_hz
        batt_period = 1.0 / self.cfg.battery_rate_hz
        hb_period = 1.0 / self.cfg.heartbeat_rate_hz
        hold_period = 1.0 / self.cfg.hold_rate_hz
        now = self.now_s()
        next_telem = next_batt = next_hb = next_hold = now
        fd = self.transport.fileno()
        self.event(now, "SITL started", self.start_description(), notify=False)
        try:
            while not self._stop:
                now = self.now_s()
                if duration_s is not None and now >= duration_s:
                    break
                due = [next_telem, next_batt, next_hb, next_hold, now + 0.002]
                for imp in (self.rx, self.tx):
                    r = imp.next_release_s()
                    if r is not None:
                        due.append(r)
                wait = max(0.0, min(due) - now)
                try:
                    ready, _, _ = select.select([fd], [], [], wait)
                except InterruptedError:
                    ready = []
                now = self.now_s()
                self._receive(now, bool(ready))
                # the plant reaches "now" before anything that arrived is applied
                a0 = time.perf_counter()
                self.sim.advance_to(now)
                spent = time.perf_counter() - a0
                self.stats.plant_wall_s += spent
                self.stats.max_advance_ms = max(self.stats.max_advance_ms, spent * 1000.0)
                self.sim.drain_log()
                for frame, peer in self.rx.pop_due(now):
                    self._handle(frame, peer, now)
                self._check_failsafe(now)
                if now >= next_hold:
                    if self.mode is not SitlMode.ACTIVE:
                        self._fly_hold(now)
                    next_hold = _next_deadline(next_hold, hold_period, now)
                if now >= next_telem:
                    lag_ms = (now - next_telem) * 1000.0
                    self.stats.max_loop_lag_ms = max(self.stats.max_loop_lag_ms, lag_ms)
                    self.stats.telemetry_overruns += lag_ms >= period * 1000.0
                    self._send_telemetry(now, lag_ms)
                    next_telem = _next_deadline(next_telem, period, now)
                if now >= next_batt:
                    m = self.sim.measurement()
                    self._broadcast(now, self.encoder.sys_status(m.voltage_v))
                    next_batt = _next_deadline(next_batt, batt_period, now)
                if now >= next_hb:
                    self._broadcast(now, self.encoder.heartbeat(True, MODE_STATUS[self.mode]))
                    self._expire_peers(now)
                    if self._state_path is not None:
                        save_signing_state(self._state_path, self.verifier, LEASE)
                    next_hb = _next_deadline(next_hb, hb_period, now)
                for data, peer in self.tx.pop_due(now):
                    if self.transport.send_to(data, peer):
                        self.stats.msgs_sent += 1
                        if self._tlog is not None:
                            self._tlog.write(data)
                    else:
                        self.stats.send_errors += 1
        except KeyboardInterrupt:
            self.event(self.now_s(), "SITL interrupted", notify=False)
        finally:
            self.stats.injected_losses = self.rx.dropped + self.tx.dropped
            if self._state_path is not None:
                save_signing_state(self._state_path, self.verifier)  # clean end: the exact timestamps
            self.event(self.now_s(), "SITL stopped", notify=False)
            self.close_logs()
        return self.stats

    def close_logs(self) -> None:
        for log in (self._ts_log, self._ev_log, self._tlog):
            if log is not None:
                log.close()
        self._ts_log = self._ev_log = self._tlog = None

    # ---- receiving -------------------------------------------------------------------------------------
    def _receive(self, now: float, readable: bool) -> None:
        chunks = self.transport.receive() if readable else []
        for data, peer, datagram in chunks:
            parser = self.parsers.pop(peer, None)  # re-inserted last: dict order = least recently heard first
            if parser is None:
                parser = FrameParser(self.parser_stats)
                if len(self.parsers) >= MAX_PARSERS:
                    del self.parsers[next(iter(self.parsers))]
            self.parsers[peer] = parser
            parser.last_rx_s = now
            frames = parser.feed(data)
            if datagram:
                frames += parser.flush()
            for f in frames:
                self.rx.push(now, (f, peer))
            if frames:
                self._register(peer, now)
        # a quiet serial line with half a frame in the buffer: drop the stale candidate (costs one byte)
        for peer, parser in self.parsers.items():
            if parser.pending_bytes and now - parser.last_rx_s > self.cfg.serial_idle_flush_s:
                for f in parser.flush():
                    self.rx.push(now, (f, peer))

    def _register(self, peer: Any, now: float) -> None:
        """A peer that sent a well-formed frame subscribes to telemetry (authenticated ones: _promote)."""
        if peer in self.peers or peer in self.monitors:
            return
        if self.verifier is None:
            table, limit = self.peers, self.cfg.max_peers
        else:
            table, limit = self.monitors, self.cfg.max_monitor_peers
        if len(table) < limit:
            table[peer] = _Peer(now)

    def _promote(self, peer: Any, now: float) -> None:
        """An authenticated frame from ``peer``: it gets a place in the main table."""
        p = self.monitors.pop(peer, None)
        if peer in self.peers:
            self.peers[peer].authenticated = True
            return
        if p is None:
            p = _Peer(now)
        if len(self.peers) >= self.cfg.max_peers:  # evict the longest-silent peer
            oldest = min(self.peers, key=lambda k: self.peers[k].last_seen_s)
            del self.peers[oldest]
        p.authenticated = True
        self.peers[peer] = p

    def _expire_peers(self, now: float) -> None:
        for table in (self.peers, self.monitors):
            for k in [k for k, p in table.items() if now - p.last_seen_s > self.cfg.peer_timeout_s]:
                del table[k]

    def _handle(self, frame, peer: Any, now: float) -> None:
        msg = self.decoder.decode(frame)
        if msg is None:
            return
        self.stats.msgs_received += 1
        if self._tlog is not None:
            self._tlog.write(frame.raw)
        kind = msg.get_type()
        if self.verifier is not None:
            verdict = self.verifier.check(frame)
            if verdict is not Verdict.ACCEPTED:
                self.stats.messages_rejected += 1
                if kind == "SET_ATTITUDE_TARGET":
                    if verdict is Verdict.UNSIGNED:
                        self.stats.commands_rejected_unsigned += 1
                    elif verdict is Verdict.BAD_SIGNATURE:
                        self.stats.commands_rejected_bad_signature += 1
                    else:
                        self.stats.commands_rejected_replay += 1
                if kind in COMMAND_TYPES and now - self._last_reject_notice_s > 1.0:
                    self._last_reject_notice_s = now
                    self.event(now, "REJECTED", f"{verdict.value} {kind}")
                p = self.monitors.get(peer)
                if p is not None:
                    p.last_seen_s = now  # an unauthenticated watcher stays subscribed to telemetry
                return
            self._promote(peer, now)
        p = self.peers.get(peer)
        if p is not None:
            p.last_seen_s = now
        if kind == "SET_ATTITUDE_TARGET":
            self._on_command(msg, now)
        elif kind == "PARAM_SET":
            self._on_param_set(msg, peer, now)
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self.stats.timesync_replies += 1
            self._send(now, self.encoder.timesync(max(1, int(now * 1e9)), msg.ts1), peer)
        elif kind == "COMMAND_LONG" and msg.target_system in (0, VEHICLE_SYSID):
            self._on_command_long(msg, peer, now)

    def _on_command(self, msg, now: float) -> None:
        if msg.target_system not in (0, VEHICLE_SYSID):
            self.stats.commands_rejected_wrong_target += 1
            return
        cmd, why = command_from_message(msg, self.params.vehicle.rotor_thrust_max_n)
        if cmd is None:
            self.stats.commands_rejected_invalid += 1
            if now - self._last_reject_notice_s > 1.0:
                self._last_reject_notice_s = now
                self.event(now, "REJECTED", f"invalid SET_ATTITUDE_TARGET: {why}")
            return
        self.stats.commands_accepted += 1
        self.last_command_s = now
        self.last_command = cmd
        if self.mode is not SitlMode.ACTIVE:
            if self.mode is SitlMode.FAILSAFE:
                self.stats.failsafe_exits += 1
                self.failsafe_exit_times_s.append(now)
                self.event(now, "FAILSAFE exit", "commands resumed", severity=mavlink2.MAV_SEVERITY_NOTICE)
            else:
                self.event(now, "ACTIVE", "ground station in control", severity=mavlink2.MAV_SEVERITY_INFO)
            self._set_mode(now, SitlMode.ACTIVE)
        self.sim.apply_command(cmd)

    def _on_command_long(self, msg, peer: Any, now: float) -> None:
        if msg.command != INJECT_COLLISION_CMD:
            self._send(now, self.encoder.command_ack(msg.command, mavlink2.MAV_RESULT_UNSUPPORTED), peer)
            return
        axis, jump, ident = int(msg.param1), float(msg.param2), int(msg.param3)
        if axis not in (0, 1, 2) or not math.isfinite(jump) or abs(jump) > 50.0:
            self._send(now, self.encoder.command_ack(msg.command, mavlink2.MAV_RESULT_DENIED), peer)
            return
        if ident not in self._injections:
            self._injections.add(ident)
            from ..sim.vehicle import Disturbance

            value = [0.0, 0.0, 0.0]
            value[axis] = jump
            self.sim.inject_disturbance(Disturbance("rate_jump", self.sim.t_s, tuple(value)))
            self.stats.injections += 1
            self.event(now, "INJECTED", f"collision: body rate {'pqr'[axis]} +{math.degrees(jump):.0f} deg/s",
                       severity=mavlink2.MAV_SEVERITY_NOTICE)
        self._send(now, self.encoder.command_ack(msg.command, mavlink2.MAV_RESULT_ACCEPTED), peer)

    def _on_param_set(self, msg, peer: Any, now: float) -> None:
        """Set a rate-loop gain or the voltage compensation; answered with PARAM_VALUE (the value now in force).

        Refused (STATUSTEXT ``REJECTED``, counted in ``params_rejected``, PARAM_VALUE echoing the unchanged
        value so the sender sees the refusal): unknown names, non-finite values, gains outside
        ``[0, MAX_RATE_GAINS]``, VCOMP_ENABLE other than 0 or 1, and any change while ACTIVE (flying the ground
        station's commands: gains are set before a flight, in STANDBY or failsafe). Re-sending the value
        already in force is always answered."""
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
        value = float(msg.param_value)
        count = len(RATE_GAIN_PARAM_IDS) + 1
        if name in RATE_GAIN_PARAM_IDS:
            index = RATE_GAIN_PARAM_IDS.index(name)
            hi = MAX_RATE_GAINS[index % 3]
            if not math.isfinite(value):
                bad = "non-finite"
            elif value < 0.0:
                bad = "< 0"
            elif value > hi * (1.0 + 1e-6):  # the bound as a REAL32 is accepted
                bad = f"> max {hi:g}"
            else:
                bad = None
        elif name == VOLTAGE_COMP_PARAM_ID:
            index = len(RATE_GAIN_PARAM_IDS)
            bad = None if value in (0.0, 1.0) else "not 0 or 1"
        else:
            self.stats.params_rejected += 1
            self.event(now, "REJECTED", f"unknown parameter {name}")
            return
        current = self.param_value(name)
        unchanged = math.isclose(value, current, rel_tol=1e-6, abs_tol=1e-12)  # REAL32 on the wire
        if bad is None and not unchanged and self.mode is SitlMode.ACTIVE:
            bad = "while ACTIVE"  # flying the ground station's commands
        if bad is not None:
            self.stats.params_rejected += 1
            notify = now - self._last_param_notice_s > 1.0  # a retrying sender: one STATUSTEXT a second
            if notify:
                self._last_param_notice_s = now
            self.event(now, "REJECTED", f"{name}={value:.3g} {bad}", notify=notify)  # fits a STATUSTEXT
            self._send(now, self.encoder.param_value(name, current, index, count), peer)
            return
        if name == VOLTAGE_COMP_PARAM_ID:
            self.voltage_compensation = value == 1.0
            self.sim.set_voltage_compensation(self.voltage_compensation)
        else:
            axis, k = divmod(index, 3)
            g = self.rate_gains[axis]
            vals = [g.kp, g.ki, g.kd]
            vals[k] = value
            self.rate_gains[axis] = PidGains(*vals)
            self.sim.set_rate_gains(tuple(self.rate_gains))
        self.stats.params_set += 1
        self._send(now, self.encoder.param_value(name, self.param_value(name), index, count), peer)

    def param_value(self, name: str) -> float:
        if name == VOLTAGE_COMP_PARAM_ID:
            return 1.0 if self.voltage_compensation else 0.0
        axis, k = divmod(RATE_GAIN_PARAM_IDS.index(name), 3)
        g = self.rate_gains[axis]
        return (g.kp, g.ki, g.kd)[k]

    # ---- failsafe and the on-board hold law ----------------------------------------------------------
    def _check_failsafe(self, now: float) -> None:
        if self.mode is not SitlMode.ACTIVE or self.last_command_s is None:
            return
        silent = now - self.last_command_s
        if silent > self.cfg.failsafe_timeout_s:
            self._set_mode(now, SitlMode.FAILSAFE)
            self.stats.failsafe_entries += 1
            self.failsafe_entry_times_s.append(now)
            m = self.sim.measurement()
            self.hold_z_m = m.z_m
            self.hold_yaw_rad = float(m.euler_rad[2])
            self.hold.reset()
            self.event(now, "FAILSAFE entry", f"no valid command for {silent * 1000:.0f} ms: level and hold",
                       severity=mavlink2.MAV_SEVERITY_CRITICAL)
            self._fly_hold(now)

    def _set_mode(self, now: float, mode: SitlMode) -> None:
        """Change mode and announce it with a HEARTBEAT at once (as flight stacks do), not at the next 1 Hz
        beat: a ground station sees CRITICAL within the link latency of the failsafe, not up to 1 s later."""
        self.mode = mode
        self.mode_since_s = now
        self._broadcast(now, self.encoder.heartbeat(True, MODE_STATUS[mode]))

    def hold_command(self, m: Measurement, z_ref_m: float) -> Command:
        k, lim = self.cfg.level_gain_per_s, self.cfg.level_rate_limit_rad_s
        yaw_err = (self.hold_yaw_rad - m.euler_rad[2] + math.pi) % (2 * math.pi) - math.pi
        rates = np.clip(np.array([-k * m.euler_rad[0], -k * m.euler_rad[1], k * yaw_err]), -lim, lim)
        if self.on_ground and self.mode is SitlMode.STANDBY:
            # waiting on the floor: an altitude hold at the resting height would hover it a hair above the floor
            hover = self.params.vehicle.hover_thrust_n
            thrust = self._tilt_compensate(self.params, self.cfg.ground_thrust_fraction * hover,
                                           float(m.euler_rad[0]), float(m.euler_rad[1]))
        else:
            thrust = self.hold.update(z_ref_m, m)
        return Command(CommandMode.RATES, rates, thrust)

    def start_description(self) -> str:
        plant = self.cfg.plant if self.cfg.plant == "rigid" else f"{self.cfg.plant}, scene {self.cfg.scene or 'air'}"
        where = (f"on the ground at z {self.hold_z_m:.3f} m" if self.on_ground
                 else f"hover at {self.cfg.initial_z_m:g} m")
        return f"{where} ({plant})"

    def _fly_hold(self, now: float) -> None:
        m = self.sim.measurement()
        z_ref = self.hold_z_m
        if self.mode is SitlMode.FAILSAFE and self.cfg.failsafe_descent_m_s > 0:
            z_ref = max(self.cfg.failsafe_floor_m,
                        self.hold_z_m - self.cfg.failsafe_descent_m_s * (now - self.mode_since_s))
        if m.problem() is not None:
            cmd = Command(CommandMode.RATES, np.zeros(3), self.params.vehicle.hover_thrust_n)
        else:
            cmd = self.hold_command(m, z_ref)
        self.last_command = cmd
        self.sim.apply_command(cmd)

    # ---- sending ---------------------------------------------------------------------------------------
    def _send(self, now: float, data: bytes, peer: Any) -> None:
        self.tx.push(now, (data, peer))

    def _broadcast(self, now: float, data: bytes) -> None:
        for peer in (*self.peers, *self.monitors):
            self.tx.push(now, (data, peer))

    def _send_telemetry(self, now: float, lag_ms: float) -> None:
        m = self.sim.measurement()
        t = self.sim.t_s
        self._broadcast(now, self.encoder.attitude(t, m.euler_rad, m.rates_rad_s))
        self._broadcast(now, self.encoder.local_position_ned(t, m.z_m, m.vz_m_s))
        if m.applied_torque_nm is not None:
            self._broadcast(now, self.encoder.actuator_control_target(t, m.applied_torque_nm, self._torque_scale))
        if self._ts_log is not None:
            true_eul = self.sim.true_euler()
            c = self.last_command
            self._ts_log.row([t, self.mode, *map(float, m.euler_rad), *map(float, m.rates_rad_s), m.z_m,
                              m.vz_m_s, m.voltage_v, *map(float, true_eul), *map(float, c.setpoint),
                              float(c.thrust_n), lag_ms, self.stats.commands_accepted,
                              self.stats.commands_rejected])

    # ---- report ----------------------------------------------------------------------------------------
    def report(self) -> dict:
        s = self.stats
        out = {
            "uptime_s": self.now_s(),
            "mode": self.mode,
            "signing": self.verifier is not None,
            "commands_accepted": s.commands_accepted,
            "commands_rejected": s.commands_rejected,
            "commands_rejected_unsigned": s.commands_rejected_unsigned,
            "commands_rejected_bad_signature": s.commands_rejected_bad_signature,
            "commands_rejected_replay": s.commands_rejected_replay,
            "commands_rejected_invalid": s.commands_rejected_invalid,
            "commands_rejected_wrong_target": s.commands_rejected_wrong_target,
            "messages_rejected": s.messages_rejected,
            "crc_errors": self.parser_stats.errors,
            "garbage_bytes": self.parser_stats.garbage_bytes,
            "decode_errors": self.decoder.errors,
            "failsafe_entries": s.failsafe_entries,
            "failsafe_exits": s.failsafe_exits,
            "params_set": s.params_set,
            "params_rejected": s.params_rejected,
            "injections": s.injections,
            "timesync_replies": s.timesync_replies,
            "msgs_received": s.msgs_received,
            "msgs_sent": s.msgs_sent,
            "msgs_dropped_injected": self.rx.dropped + self.tx.dropped,
            "send_errors": s.send_errors,
            "max_loop_lag_ms": s.max_loop_lag_ms,
            "telemetry_overruns": s.telemetry_overruns,
            "max_advance_ms": s.max_advance_ms,
            # share of the wall clock spent integrating the vehicle: below 1 it keeps real time
            "plant_load": s.plant_wall_s / max(self.now_s(), 1e-9),
            "plant": self.cfg.plant,
            "scene": (self.cfg.scene or "air") if self.cfg.plant == "mujoco" else "air",
            "start": self.cfg.start,
            "latency_ms": self.cfg.latency_s * 1000.0,
            "loss": self.cfg.loss_probability,
            "peers": len(self.peers),
            "monitor_peers": len(self.monitors),
            "rate_gains": [[g.kp, g.ki, g.kd] for g in self.rate_gains],
            "voltage_compensation": self.voltage_compensation,
            "events": s.events[-50:],
        }
        out.update(self.sim.backend.stats())  # the contact backend: contact_fraction, max_contact_force_n
        if self.verifier is not None:
            out["signature_verdicts"] = dict(self.verifier.counts)
        return out


def _next_deadline(deadline: float, period: float, now: float) -> float:
    """Absolute schedule: the next multiple of ``period``; skip (not bunch up) periods already missed."""
    deadline += period
    if deadline <= now:
        deadline += period * math.ceil((now - deadline) / period + 1e-9)
    return deadline
