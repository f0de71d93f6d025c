"""MAVLink 2 wire format: framing, encoding and decoding of the link's message set (pure: bytes in/out).

Message set (MAVLink ``common`` dialect; see ``docs/link.md`` for the firmware author's guide):

=====================  ==========  ===========================================================
message                direction   content
=====================  ==========  ===========================================================
HEARTBEAT              both        ``MAV_TYPE_QUADROTOR`` (vehicle) / ``MAV_TYPE_GCS``; the
                                   vehicle's ``system_status`` is ACTIVE, STANDBY or CRITICAL
                                   (failsafe)
ATTITUDE               FC -> GS    roll, pitch, yaw (rad, ZYX) and body rates p, q, r (rad/s), in
                                   MAVLink's frames (FRD body, NED world): see :func:`flu_to_frd`
LOCAL_POSITION_NED     FC -> GS    ``z = -altitude`` (NED: down), ``vz = -vertical rate``
SYS_STATUS             FC -> GS    ``voltage_battery`` (mV)
ACTUATOR_CONTROL_TARGET FC -> GS   group 0: ``controls[0:3]`` = the body torques the rate loop applied
                                   (FRD), each divided by the vehicle's largest torque on that axis
                                   (:func:`torque_scale_nm`), in [-1, 1]; the others 0 (Algorithm 2's
                                   residual uses them: :attr:`Measurement.applied_torque_nm`)
SET_ATTITUDE_TARGET    GS -> FC    ``type_mask = ATTITUDE_IGNORE`` (128): FRD body rates (rad/s) and
                                   ``thrust = thrust_n / (4 rotor_thrust_max_n)`` in [0, 1]
TIMESYNC               both        round-trip measurement (``tc1 = 0`` request, echo ``ts1``)
STATUSTEXT             FC -> GS    events (failsafe entry/exit, rejected commands)
PARAM_SET/PARAM_VALUE  GS <-> FC   the rate-loop gains the outer controller expects
COMMAND_LONG/ACK       GS <-> FC   SITL only: ``MAV_CMD_USER_1`` injects a collision (scenario
                                   ``disturbance``); real firmware answers UNSUPPORTED
=====================  ==========  ===========================================================

The parser (:class:`FrameParser`) does its own framing instead of pymavlink's ``parse_char``: pymavlink
takes the length byte after any start byte at face value and, when the frame fails its CRC, discards the
whole claimed length, so one stray ``0xFD`` can swallow up to 280 bytes of good frames behind it. Here a
candidate frame that fails (bad CRC, unknown message id, bad flags, truncated at a datagram boundary)
costs one byte: scanning resumes at the byte after its start byte. Frames whose message id is not in the
dialect cannot be CRC-checked (no CRC_EXTRA) and are therefore treated as garbage. Decoding of a framed,
CRC-checked message is pymavlink's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from ..control.base import Command, CommandMode, Measurement
from ..params import VehicleParams

MARKER_V2 = 0xFD
MARKER_V1 = 0xFE
HEADER_LEN_V2 = 10  # including the start byte
HEADER_LEN_V1 = 6
CRC_LEN = 2
SIGNATURE_LEN = 13  # link id (1) + timestamp (6) + signature (6)
IFLAG_SIGNED = 0x01
MAX_FRAME_LEN = HEADER_LEN_V2 + 255 + CRC_LEN + SIGNATURE_LEN  # 280

VEHICLE_SYSID = 1
VEHICLE_COMPID = mavlink2.MAV_COMP_ID_AUTOPILOT1
GCS_SYSID = 255
GCS_COMPID = mavlink2.MAV_COMP_ID_MISSIONPLANNER

#: SET_ATTITUDE_TARGET type mask: use the body rates and thrust, ignore the attitude quaternion.
RATES_THRUST_TYPE_MASK = mavlink2.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
#: Largest body-rate command the vehicle accepts (rad/s); larger or non-finite values are rejected.
MAX_COMMAND_RATE_RAD_S = 20.0

#: Rate-loop gains the ground station sets with PARAM_SET (roll, pitch, yaw) x (P, I, D), per-sample gains.
RATE_GAIN_PARAM_IDS = tuple(f"RATE_{ax}_{k}" for ax in ("RLL", "PIT", "YAW") for k in ("P", "I", "D"))
VOLTAGE_COMP_PARAM_ID = "VCOMP_ENABLE"
#: Largest rate-loop gain (P, I, D, in the per-sample units the parameters use) the vehicle accepts: ten times the
#: largest Table III value of that term over the three axes and both controllers' rate loops (PID and
#: MPC-PID; Table III prints gains x 1000): P 3.5 -> 35, I 0.010 -> 0.1, D 4.0 -> 40. Gains are >= 0.
MAX_RATE_GAINS = (35.0, 0.1, 40.0)
#: SITL-only: COMMAND_LONG with this command injects a collision (body-rate jump) into the simulated plant.
INJECT_COLLISION_CMD = mavlink2.MAV_CMD_USER_1

# MAVLink 2 signing timestamps count 10 us since 2015-01-01 00:00:00 UTC.
_SIGNING_EPOCH_UNIX_S = 1420070400


def signing_timestamp_now() -> int:
    """The current MAVLink 2 signing timestamp (units of 10 us since 1 January 2015 GMT)."""
    return int((time.time() - _SIGNING_EPOCH_UNIX_S) * 100_000)


#: The project's frames -> MAVLink's: body x forward, y left, z up (FLU) -> forward-right-down (FRD); world z up
#: -> NED (world x -> north, y -> west, z up -> down). Both are a half turn about x, so in ZYX Euler angles and
#: body rates roll and p keep their sign while pitch, yaw, q and r change sign. The map is its own inverse.
_FLU_FRD_SIGNS = np.array([1.0, -1.0, -1.0])


def flu_to_frd(v: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) or (p, q, r) of the project's FLU body / z-up world -> MAVLink FRD body / NED world."""
    return np.asarray(v, dtype=float) * _FLU_FRD_SIGNS


def frd_to_flu(v: np.ndarray) -> np.ndarray:
    """Inverse of :func:`flu_to_frd` (the same sign flip)."""
    return np.asarray(v, dtype=float) * _FLU_FRD_SIGNS


def _crc16(buf: bytes | bytearray) -> int:
    return mavlink2.x25crc(buf).crc


@dataclass(frozen=True)
class Frame:
    """One CRC-checked frame as it came off the wire."""

    raw: bytes
    version: int  # 1 or 2
    msg_id: int
    sysid: int
    compid: int
    seq: int
    signed: bool

    @property
    def link_id(self) -> int | None:
        return self.raw[-SIGNATURE_LEN] if self.signed else None

    @property
    def signing_timestamp(self) -> int | None:
        if not self.signed:
            return None
        return int.from_bytes(self.raw[-12:-6], "little")


@dataclass
class ParserStats:
    frames: int = 0  # good frames returned
    crc_errors: int = 0  # candidates (start byte + plausible header) that failed their CRC
    unknown_msg_ids: int = 0  # candidates with a message id outside the dialect (cannot be checked)
    bad_headers: int = 0  # candidates with unknown incompatibility flags
    truncated: int = 0  # candidates cut off at a datagram boundary / idle flush
    garbage_bytes: int = 0  # bytes skipped outside any frame
    decode_errors: int = 0  # CRC-good frames pymavlink could not decode

    @property
    def errors(self) -> int:
        return self.crc_errors + self.unknown_msg_ids + self.bad_headers + self.truncated + self.decode_errors


class FrameParser:
    """Byte-stream (serial) or datagram (UDP) framing with one-byte resynchronisation.

    ``feed(data)`` returns the complete good frames found so far and keeps an incomplete tail;
    ``flush()`` declares the stream interrupted (end of a datagram, or an idle serial line) so an
    incomplete candidate is dropped - costing one byte, not the frames behind it.
    """

    def __init__(self, stats: ParserStats | None = None) -> None:
        self._buf = bytearray()
        self.stats = stats if stats is not None else ParserStats()  # may be shared by several parsers
        self.last_rx_s = -math.inf  # for idle flushing by the caller

    @property
    def pending_bytes(self) -> int:
        return len(self._buf)

    def feed(self, data: bytes | bytearray) -> list[Frame]:
        self._buf.extend(data)
        return self._scan(final=False)

    def flush(self) -> list[Frame]:
        return self._scan(final=True)

    def _scan(self, final: bool) -> list[Frame]:
        buf = self._buf
        out: list[Frame] = []
        i = 0
        n = len(buf)
        while i < n:
            b = buf[i]
            if b != MARKER_V2 and b != MARKER_V1:
                j2 = buf.find(MARKER_V2, i)
                j1 = buf.find(MARKER_V1, i)
                cands = [j for j in (j1, j2) if j >= 0]
                j = min(cands) if cands else n
                self.stats.garbage_bytes += j - i
                i = j
                continue
            hlen = HEADER_LEN_V2 if b == MARKER_V2 else HEADER_LEN_V1
            if n - i < hlen:
                if final:
                    self.stats.truncated += 1
                    i += 1
                    continue
                break
            plen = buf[i + 1]
            if b == MARKER_V2:
                iflags = buf[i + 2]
                if iflags & ~IFLAG_SIGNED:
                    self.stats.bad_headers += 1
                    i += 1
                    continue
                signed = bool(iflags & IFLAG_SIGNED)
                seq, sysid, compid = buf[i + 4], buf[i + 5], buf[i + 6]
                msg_id = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
            else:
                signed = False
                seq, sysid, compid, msg_id = buf[i + 2], buf[i + 3], buf[i + 4], buf[i + 5]
            total = hlen + plen + CRC_LEN + (SIGNATURE_LEN if signed else 0)
            if n - i < total:
                if final:
                    self.stats.truncated += 1
                    i += 1
                    continue
                break
            msgtype = mavlink2.mavlink_map.get(msg_id)
            if msgtype is None:
                self.stats.unknown_msg_ids += 1
                i += 1
                continue
            crc_end = i + hlen + plen
            crc_buf = bytearray(buf[i + 1:crc_end])
            crc_buf.append(msgtype.crc_extra)
            crc_rx = buf[crc_end] | (buf[crc_end + 1] << 8)
            if _crc16(crc_buf) != crc_rx:
                self.stats.crc_errors += 1
                i += 1
                continue
            raw = bytes(buf[i:i + total])
            out.append(Frame(raw, 2 if b == MARKER_V2 else 1, msg_id, sysid, compid, seq, signed))
            self.stats.frames += 1
            i += total
        del buf[:i]
        if final and buf:  # only possible if the loop broke on an incomplete candidate: cannot happen
            self.stats.garbage_bytes += len(buf)  # pragma: no cover
            buf.clear()  # pragma: no cover
        return out


class _NullFile:
    def write(self, data: bytes) -> None:  # pymavlink's MAVLink object wants a file; we pack ourselves
        pass


def new_mavlink(sysid: int = 0, compid: int = 0) -> mavlink2.MAVLink:
    """A pymavlink MAVLink object over a no-op file (we only use it to pack and decode)."""
    return mavlink2.MAVLink(_NullFile(), srcSystem=sysid, srcComponent=compid)


class Decoder:
    """Turns CRC-checked frames into pymavlink message objects (no signature checks: see security.py)."""

    def __init__(self) -> None:
        self._mav = new_mavlink()
        self.errors = 0

    def decode(self, frame: Frame) -> mavlink2.MAVLink_message | None:
        try:
            return self._mav.decode(bytearray(frame.raw))
        except Exception:  # noqa: BLE001 - any pymavlink failure on hostile bytes is a counted decode error
            self.errors += 1
            return None


@dataclass
class Encoder:
    """Packs messages as MAVLink 2 frames from one (sysid, compid), optionally signed.

    Signing (when ``secret_key`` is set): the 13-byte signature block carries ``link_id``, a 48-bit
    timestamp (10 us since 2015) kept strictly increasing across packets, and
    ``sha256(key + header + payload + crc + link_id + timestamp)[:6]``.
    """

    sysid: int
    compid: int
    secret_key: bytes | None = None
    link_id: int = 0
    _mav: mavlink2.MAVLink = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._mav = new_mavlink(self.sysid, self.compid)
        if self.secret_key is not None:
            self._mav.signing.secret_key = bytes(self.secret_key)
            self._mav.signing.sign_outgoing = True
            self._mav.signing.link_id = self.link_id
            self._mav.signing.timestamp = signing_timestamp_now()

    @property
    def mav(self) -> mavlink2.MAVLink:
        return self._mav

    def encode(self, msg: mavlink2.MAVLink_message) -> bytes:
        if self.secret_key is not None:
            s = self._mav.signing
            s.timestamp = max(s.timestamp, signing_timestamp_now())
        buf = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        return buf

    # --- the message set -------------------------------------------------------------------------

    def heartbeat(self, vehicle: bool, system_status: int) -> bytes:
        m = self._mav
        if vehicle:
            mode = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
            return self.encode(m.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_GENERIC,
                                                  mode, 0, system_status))
        return self.encode(m.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                                              system_status))

    def attitude(self, t_s: float, euler_rad: np.ndarray, rates_rad_s: np.ndarray) -> bytes:
        """``euler_rad``/``rates_rad_s`` in the project's FLU body frame; sent in MAVLink's FRD/NED."""
        e = flu_to_frd(euler_rad)
        w = flu_to_frd(rates_rad_s)
        return self.encode(self._mav.attitude_encode(
            _time_ms(t_s), float(e[0]), float(e[1]), float(e[2]), float(w[0]), float(w[1]), float(w[2])))

    def local_position_ned(self, t_s: float, z_up_m: float, vz_up_m_s: float) -> bytes:
        # NED: z points down, so altitude z_up = -z_ned.
        return self.encode(self._mav.local_position_ned_encode(
            _time_ms(t_s), 0.0, 0.0, -float(z_up_m), 0.0, 0.0, -float(vz_up_m_s)))

    def sys_status(self, voltage_v: float) -> bytes:
        mv = int(round(min(max(voltage_v, 0.0), 65.534) * 1000))
        battery = mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
        return self.encode(self._mav.sys_status_encode(battery, battery, battery, 0, mv, -1, -1,
                                                       0, 0, 0, 0, 0, 0))

    def actuator_control_target(self, t_s: float, torque_nm: np.ndarray, scale_nm: np.ndarray) -> bytes:
        """Applied body torques (FLU, N m) as ACTUATOR_CONTROL_TARGET group 0, normalised by ``scale_nm``."""
        w = np.clip(flu_to_frd(np.asarray(torque_nm, dtype=float)) / scale_nm, -1.0, 1.0)
        controls = [float(w[0]), float(w[1]), float(w[2])] + [0.0] * 5
        return self.encode(self._mav.actuator_control_target_encode(int(round(t_s * 1e6)), 0, controls))

    def set_attitude_target(self, t_s: float, command: Command, rotor_thrust_max_n: float,
                            target_sysid: int = VEHICLE_SYSID, target_compid: int = VEHICLE_COMPID) -> bytes:
        if command.mode != CommandMode.RATES:
            raise ValueError("SET_ATTITUDE_TARGET carries body rates: the command must be in RATES mode")
        thrust = thrust_to_normalised(command.thrust_n, rotor_thrust_max_n)  # a magnitude: no frame sign
        p, q, r = (float(x) for x in flu_to_frd(command.setpoint))  # FLU body rates -> FRD
        return self.encode(self._mav.set_attitude_target_encode(
            _time_ms(t_s), target_sysid, target_compid, RATES_THRUST_TYPE_MASK, [1.0, 0.0, 0.0, 0.0],
            p, q, r, thrust))

    def timesync(self, tc1: int, ts1: int) -> bytes:
        return self.encode(self._mav.timesync_encode(int(tc1), int(ts1)))

    def statustext(self, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> bytes:
        return self.encode(self._mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def param_set(self, param_id: str, value: float, target_sysid: int = VEHICLE_SYSID,
                  target_compid: int = VEHICLE_COMPID) -> bytes:
        return self.encode(self._mav.param_set_encode(target_sysid, target_compid, param_id.encode("ascii"),
                                                      float(value), mavlink2.MAV_PARAM_TYPE_REAL32))

    def param_value(self, param_id: str, value: float, index: int, count: int) -> bytes:
        return self.encode(self._mav.param_value_encode(param_id.encode("ascii"), float(value),
                                                        mavlink2.MAV_PARAM_TYPE_REAL32, count, index))


    def inject_collision(self, axis: int, rate_jump_rad_s: float, injection_id: int,
                         target_sysid: int = VEHICLE_SYSID, target_compid: int = VEHICLE_COMPID) -> bytes:
        """SITL-only simulation hook (COMMAND_LONG ``MAV_CMD_USER_1``): a collision makes body rate ``axis``
        (0 p, 1 q, 2 r) jump by ``rate_jump_rad_s``; ``injection_id`` lets repeats be recognised."""
        return self.encode(self._mav.command_long_encode(target_sysid, target_compid, INJECT_COLLISION_CMD, 0,
                                                         float(axis), float(rate_jump_rad_s),
                                                         float(injection_id), 0, 0, 0, 0))

    def command_ack(self, command: int, result: int) -> bytes:
        return self.encode(self._mav.command_ack_encode(command, result))


def _time_ms(t_s: float) -> int:
    return int(max(t_s, 0.0) * 1000) & 0xFFFFFFFF


def torque_scale_nm(vehicle: VehicleParams) -> np.ndarray:
    """Largest body torque per axis (roll, pitch, yaw; N m): arm x rotor thrust span, 2 k x span for yaw (the
    normalisation of ACTUATOR_CONTROL_TARGET's controls)."""
    span = vehicle.rotor_thrust_max_n - vehicle.rotor_thrust_min_n
    k = vehicle.drag_torque_coeff_nm_s2 / vehicle.thrust_coeff_n_s2
    return np.array([vehicle.arm_length_m * span, vehicle.arm_length_m * span, 2.0 * k * span])


def thrust_to_normalised(thrust_n: float, rotor_thrust_max_n: float) -> float:
    """SET_ATTITUDE_TARGET.thrust: collective thrust as a fraction of all four rotors at full thrust."""
    return float(min(max(thrust_n / (4.0 * rotor_thrust_max_n), 0.0), 1.0))


def thrust_from_normalised(thrust: float, rotor_thrust_max_n: float) -> float:
    return float(thrust) * 4.0 * rotor_thrust_max_n


def command_from_message(msg: mavlink2.MAVLink_message,
                         rotor_thrust_max_n: float) -> tuple[Command | None, str]:
    """A SET_ATTITUDE_TARGET as a RATES :class:`Command`, or ``(None, reason)`` if it must not be flown."""
    if msg.get_type() != "SET_ATTITUDE_TARGET":
        return None, "not SET_ATTITUDE_TARGET"
    if not msg.type_mask & RATES_THRUST_TYPE_MASK:
        return None, "attitude setpoints are not supported (type_mask must ignore the attitude)"
    if msg.type_mask & 0b111:  # body rates ignored: nothing to fly
        return None, "body-rate fields ignored by type_mask"
    vals = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust)
    if not all(math.isfinite(v) for v in vals):
        return None, "non-finite value"
    if any(abs(v) > MAX_COMMAND_RATE_RAD_S for v in vals[:3]):
        return None, f"body rate above {MAX_COMMAND_RATE_RAD_S} rad/s"
    if not 0.0 <= msg.thrust <= 1.0:
        return None, "thrust outside [0, 1]"
    rates = frd_to_flu(np.array(vals[:3], dtype=float))  # MAVLink FRD body rates -> the project's FLU
    return Command(CommandMode.RATES, rates, thrust_from_normalised(msg.thrust, rotor_thrust_max_n)), ""


@dataclass
class TelemetryAssembler:
    """Collects ATTITUDE, LOCAL_POSITION_NED and SYS_STATUS into :class:`Measurement` objects.

    A measurement is complete once all three kinds have arrived; ATTITUDE (the fastest) dates it.
    ACTUATOR_CONTROL_TARGET (group 0), when ``torque_scale_nm`` is set, gives the applied torques
    (``Measurement.applied_torque_nm``; None until one arrived).
    Time stamps are the vehicle's (``time_boot_ms``); ``received_at_s`` is the local clock of the latest
    ATTITUDE, ``advanced_at_s`` the local clock of the latest ATTITUDE whose time stamp moved forward (a
    repeated or older frame does not make the measurement fresher). Angles and rates arrive in MAVLink's
    FRD/NED frames and are stored in the project's FLU frame.
    """

    euler_rad: np.ndarray | None = None
    rates_rad_s: np.ndarray | None = None
    z_m: float | None = None
    vz_m_s: float | None = None
    voltage_v: float | None = None
    vehicle_t_s: float = 0.0
    received_at_s: float = -math.inf
    advanced_at_s: float = -math.inf
    attitude_count: int = 0
    torque_scale_nm: np.ndarray | None = None  # the vehicle's torque_scale_nm; None ignores the torques
    applied_torque_nm: np.ndarray | None = None

    def update(self, msg: mavlink2.MAVLink_message, now_s: float) -> bool:
        """Take a message; return True when it refreshed the attitude (a new measurement)."""
        kind = msg.get_type()
        if kind == "ATTITUDE":
            t_v = msg.time_boot_ms / 1000.0
            if self.attitude_count and 0.0 < self.vehicle_t_s - t_v <= 1.0:
                return False  # older than what we have (reordered): keep the newer frame (> 1 s back: a reboot)
            if not self.attitude_count or t_v > self.vehicle_t_s:
                self.advanced_at_s = now_s
            self.euler_rad = frd_to_flu(np.array([msg.roll, msg.pitch, msg.yaw], dtype=float))
            self.rates_rad_s = frd_to_flu(np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=float))
            self.vehicle_t_s = t_v
            self.received_at_s = now_s
            self.attitude_count += 1
            return True
        if kind == "LOCAL_POSITION_NED":
            self.z_m = -float(msg.z)
            self.vz_m_s = -float(msg.vz)
        elif kind == "SYS_STATUS":
            self.voltage_v = msg.voltage_battery / 1000.0
        elif kind == "ACTUATOR_CONTROL_TARGET" and msg.group_mlx == 0 and self.torque_scale_nm is not None:
            tau = frd_to_flu(np.array(msg.controls[:3], dtype=float)) * self.torque_scale_nm
            self.applied_torque_nm = tau if np.all(np.isfinite(tau)) else None
        return False

    def measurement(self) -> Measurement | None:
        if self.euler_rad is None or self.z_m is None or self.voltage_v is None:
            return None
        tau = None if self.applied_torque_nm is None else self.applied_torque_nm.copy()
        return Measurement(self.vehicle_t_s, self.euler_rad.copy(), self.rates_rad_s.copy(), self.z_m,
                           self.vz_m_s, self.voltage_v, tau)


def frame_overhead_bytes(signed: bool) -> int:
    """MAVLink 2 bytes around a payload: header 10 + CRC 2 (+ signature 13)."""
    return HEADER_LEN_V2 + CRC_LEN + (SIGNATURE_LEN if signed else 0)


def wire_payload_len(msg_name: str) -> int:
    """Payload bytes on the wire, worst case (MAVLink 2 trims trailing zeros; budget without trimming)."""
    cls = {m.msgname: m for m in mavlink2.mavlink_map.values()}[msg_name]
    return cls.unpacker.size
