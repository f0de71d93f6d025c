"""Wire format: round trips through pymavlink's own decoder, resynchronisation, hostile bytes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from sphere_mpc.control.base import Command, CommandMode
from sphere_mpc.link.wire import (
    Decoder,
    Encoder,
    FrameParser,
    TelemetryAssembler,
    command_from_message,
    thrust_to_normalised,
    torque_scale_nm,
)

ROTOR_MAX_N = 9.5


def _telemetry_frames(n: int) -> list[bytes]:
    enc = Encoder(1, 1)
    out = []
    for k in range(n):
        out.append(enc.attitude(k * 0.01, np.array([0.1 * k, -0.2, 0.3]), np.array([0.01, 0.02, -0.03 * k])))
        out.append(enc.local_position_ned(k * 0.01, 1.0 + k, 0.5))
    return out


def _reference_decode(data: bytes) -> list:
    """pymavlink's own parser as an independent decoder of clean streams."""
    mav = mavlink2.MAVLink(None)
    return mav.parse_buffer(data) or []


def test_encoded_frames_decode_with_pymavlink_and_with_ours():
    frames = _telemetry_frames(5)
    ref = _reference_decode(b"".join(frames))
    parser, dec = FrameParser(), Decoder()
    ours = [dec.decode(f) for f in parser.feed(b"".join(frames))]
    kinds = ["ATTITUDE", "LOCAL_POSITION_NED"] * 5
    assert [m.get_type() for m in ours] == [m.get_type() for m in ref] == kinds
    assert ours[2].roll == pytest.approx(0.1, abs=1e-6)
    assert ours[3].z == pytest.approx(-2.0)  # NED: altitude 2 m is z = -2
    assert parser.stats.errors == 0 and parser.stats.garbage_bytes == 0


def test_stray_start_byte_costs_no_good_frame_where_pymavlink_loses_them():
    frames = _telemetry_frames(6)
    data = frames[0] + b"\xfd" + b"".join(frames[1:])
    parser = FrameParser()
    got = parser.feed(data) + parser.flush()
    assert [f.raw for f in got] == frames  # every good frame survives
    # Independent check of why we frame ourselves: pymavlink's parser loses frames behind the stray byte.
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    theirs = [m for m in (mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
    assert len(theirs) < len(frames)


@pytest.mark.parametrize("where", [3, 10, 20])
def test_corrupted_frame_costs_only_itself(where):
    frames = _telemetry_frames(4)
    bad = bytearray(frames[2])
    bad[where] ^= 0x5A
    data = b"".join(frames[:2]) + bytes(bad) + b"".join(frames[3:])
    parser = FrameParser()
    got = parser.feed(data) + parser.flush()
    assert [f.raw for f in got] == frames[:2] + frames[3:]
    assert parser.stats.errors >= 1


def test_stream_split_at_every_byte_boundary():
    frames = _telemetry_frames(3)
    data = b"".join(frames)
    parser = FrameParser()
    got = []
    for b in data:
        got += parser.feed(bytes([b]))
    assert [f.raw for f in got] == frames


def test_truncated_candidate_dropped_at_datagram_boundary_keeps_following_frames():
    frames = _telemetry_frames(2)
    parser = FrameParser()
    got = parser.feed(b"\xfd\x30\x00" + frames[0]) + parser.flush()
    assert [f.raw for f in got] == [frames[0]]
    got = parser.feed(frames[1]) + parser.flush()
    assert [f.raw for f in got] == [frames[1]]


def test_set_attitude_target_round_trip_and_validation():
    enc = Encoder(255, 190)
    cmd = Command(CommandMode.RATES, np.array([0.5, -0.25, 0.1]), 14.0)
    parser, dec = FrameParser(), Decoder()
    msg = dec.decode(parser.feed(enc.set_attitude_target(1.0, cmd, ROTOR_MAX_N))[0])
    back, why = command_from_message(msg, ROTOR_MAX_N)
    assert why == ""
    np.testing.assert_allclose(back.setpoint, cmd.setpoint, atol=1e-6)
    assert back.thrust_n == pytest.approx(14.0, rel=1e-6)
    assert msg.thrust == pytest.approx(14.0 / 38.0, rel=1e-6)
    assert thrust_to_normalised(100.0, ROTOR_MAX_N) == 1.0 and thrust_to_normalised(-1, ROTOR_MAX_N) == 0.0
    with pytest.raises(ValueError):
        enc.set_attitude_target(1.0, Command(CommandMode.TORQUES, np.zeros(3), 1.0), ROTOR_MAX_N)

    mav = enc.mav
    for kwargs, reason in [
        (dict(type_mask=0), "attitude"),
        (dict(body_roll_rate=math.nan), "non-finite"),
        (dict(body_pitch_rate=50.0), "rate"),
        (dict(thrust=1.5), "thrust"),
    ]:
        fields = dict(time_boot_ms=0, target_system=1, target_component=1, type_mask=128, q=[1, 0, 0, 0],
                      body_roll_rate=0.0, body_pitch_rate=0.0, body_yaw_rate=0.0, thrust=0.3)
        fields.update(kwargs)
        raw = mav.set_attitude_target_encode(**fields).pack(mav)
        m = dec.decode(parser.feed(raw)[0])
        c, why = command_from_message(m, ROTOR_MAX_N)
        assert c is None and reason in why


def test_telemetry_assembler_needs_all_three_and_converts_ned():
    enc = Encoder(1, 1)
    parser, dec, asm = FrameParser(), Decoder(), TelemetryAssembler()
    raw = enc.attitude(2.5, np.array([0.1, 0.2, 0.3]), np.array([1.0, 2.0, 3.0]))
    asm.update(dec.decode(parser.feed(raw)[0]), now_s=10.0)
    assert asm.measurement() is None
    for raw in (enc.local_position_ned(2.5, 1.25, -0.5), enc.sys_status(11.42)):
        asm.update(dec.decode(parser.feed(raw)[0]), now_s=10.0)
    m = asm.measurement()
    assert m.t_s == pytest.approx(2.5)
    assert m.z_m == pytest.approx(1.25) and m.vz_m_s == pytest.approx(-0.5)
    assert m.voltage_v == pytest.approx(11.42)
    np.testing.assert_allclose(m.rates_rad_s, [1, 2, 3], atol=1e-6)


def test_applied_torques_cross_the_link_as_actuator_control_target():
    """FLU torques in N m -> ACTUATOR_CONTROL_TARGET group 0 (FRD, normalised) -> the same torques, decoded by
    pymavlink's own parser as well; without a scale the message is ignored."""
    from sphere_mpc.params import Params

    scale = torque_scale_nm(Params().vehicle)
    tau = np.array([0.3, -0.12, 0.05])
    enc = Encoder(1, 1)
    raw = enc.actuator_control_target(2.5, tau, scale)
    ref = _reference_decode(raw)[0]
    assert ref.get_type() == "ACTUATOR_CONTROL_TARGET" and ref.group_mlx == 0
    np.testing.assert_allclose(ref.controls[:3], [tau[0] / scale[0], -tau[1] / scale[1], -tau[2] / scale[2]],
                               rtol=1e-6)  # FRD: y and z flip
    frames = [enc.attitude(2.5, np.zeros(3), np.zeros(3)), enc.local_position_ned(2.5, 1.0, 0.0),
              enc.sys_status(11.5), raw]
    for asm, want in ((TelemetryAssembler(torque_scale_nm=scale), tau), (TelemetryAssembler(), None)):
        parser, dec = FrameParser(), Decoder()
        for f in frames:
            asm.update(dec.decode(parser.feed(f)[0]), now_s=10.0)
        got = asm.measurement().applied_torque_nm
        if want is None:
            assert got is None
        else:
            np.testing.assert_allclose(got, want, rtol=1e-6)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2000), st.lists(st.integers(0, 60), max_size=20))
def test_random_bytes_never_crash_parser_or_decoder(data, cuts):
    parser, dec = FrameParser(), Decoder()
    pos = 0
    for c in cuts:
        for f in parser.feed(data[pos:pos + c]):
            dec.decode(f)
        pos += c
    for f in parser.feed(data[pos:]) + parser.flush():
        dec.decode(f)
    assert parser.pending_bytes == 0


_GOOD = _telemetry_frames(4)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=8),
       st.binary(max_size=40), st.sampled_from([b"\xfd", b"\xfe", b""]))
def test_corrupted_streams_lose_at_most_the_frames_they_touch(flips, junk, stray):
    frames = list(_GOOD)
    data = bytearray(b"".join(frames))
    touched = set()
    bounds = np.cumsum([0] + [len(f) for f in frames])
    for pos, val in flips:
        if pos < len(data) and data[pos] != val:
            data[pos] = val
            touched.add(int(np.searchsorted(bounds, pos, side="right") - 1))
    stream = bytes(junk) + stray + bytes(data)
    parser, dec = FrameParser(), Decoder()
    got = parser.feed(stream) + parser.flush()
    for f in got:
        dec.decode(f)
    got_raw = {f.raw for f in got}
    for k, f in enumerate(frames):
        if k not in touched:
            assert f in got_raw


# ---- frames: the project's FLU body / z-up world on our side, MAVLink's FRD body / NED world on the wire ----
def _decode_all(frames: list[bytes]) -> list:
    parser, dec = FrameParser(), Decoder()
    return [dec.decode(f) for f in parser.feed(b"".join(frames))]


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1.5, 1.5), min_size=6, max_size=6))
def test_attitude_round_trip_in_the_project_frame(vals):
    eul, rates = np.array(vals[:3]), np.array(vals[3:])
    enc, asm = Encoder(1, 1), TelemetryAssembler()
    msg = _decode_all([enc.attitude(1.0, eul, rates)])[0]
    # on the wire: roll and p as-is, pitch, yaw, q, r sign-flipped (FRD/NED)
    np.testing.assert_allclose([msg.roll, msg.pitch, msg.yaw], eul * [1, -1, -1], atol=1e-6)
    np.testing.assert_allclose([msg.rollspeed, msg.pitchspeed, msg.yawspeed], rates * [1, -1, -1], atol=1e-6)
    asm.update(msg, now_s=0.0)
    np.testing.assert_allclose(asm.euler_rad, eul, atol=1e-6)
    np.testing.assert_allclose(asm.rates_rad_s, rates, atol=1e-6)


def test_set_attitude_target_round_trip_in_the_project_frame():
    enc = Encoder(255, 190)
    cmd = Command(CommandMode.RATES, np.array([0.3, -0.4, 0.5]), 14.0)
    msg = _decode_all([enc.set_attitude_target(1.0, cmd, ROTOR_MAX_N)])[0]
    assert (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate) == pytest.approx((0.3, 0.4, -0.5), abs=1e-6)
    assert list(msg.q) == [1.0, 0.0, 0.0, 0.0]  # identity in any frame, and ignored (type_mask)
    assert msg.thrust == pytest.approx(14.0 / 38.0, rel=1e-6)  # a magnitude: no sign change
    back, why = command_from_message(msg, ROTOR_MAX_N)
    assert why == ""
    np.testing.assert_allclose(back.setpoint, cmd.setpoint, atol=1e-6)


def test_wire_follows_the_mavlink_frd_ned_convention():
    from sphere_mpc.model.plant import quat_from_euler, rotation_matrix

    # nose up by 0.2 rad: in the project's frame (y left) that is a negative pitch
    eul = np.array([0.0, -0.2, 0.0])
    nose = rotation_matrix(quat_from_euler(*eul)) @ [1.0, 0.0, 0.0]
    assert nose[2] > 0.1  # the body x axis points up (world z up)
    # nose turning up at 0.5 rad/s is a negative q about the left axis; a left (counter-clockwise from above) yaw
    # rate is a positive r about the up axis
    ours = [Encoder(1, 1).attitude(1.0, eul, np.array([0.0, -0.5, 0.3]))]
    msg = _reference_decode(b"".join(ours))[0]  # pymavlink's own parser
    assert msg.pitch == pytest.approx(0.2, abs=1e-6)  # MAVLink: positive pitch = nose up
    assert msg.pitchspeed == pytest.approx(0.5, abs=1e-6)  # FRD: positive q = nose going up
    assert msg.yawspeed == pytest.approx(-0.3, abs=1e-6)  # NED/FRD: positive r = clockwise seen from above
    # heading: nose to world +y (left of the x axis, west if x is north) is yaw +90 deg here, -90 deg in NED
    msg = _reference_decode(Encoder(1, 1).attitude(1.0, np.array([0.0, 0.0, math.pi / 2]), np.zeros(3)))[0]
    assert msg.yaw == pytest.approx(-math.pi / 2, abs=1e-6)
    # right wing down is a positive roll in both frames
    eul = np.array([0.3, 0.0, 0.0])
    right_wing = rotation_matrix(quat_from_euler(*eul)) @ [0.0, -1.0, 0.0]
    assert right_wing[2] < 0
    assert _reference_decode(Encoder(1, 1).attitude(1.0, eul, np.zeros(3)))[0].roll == pytest.approx(0.3, abs=1e-6)
    # a vehicle commanded to pitch nose up (FRD q > 0) flies a negative q in the project's frame
    mav = Encoder(255, 190).mav
    raw = mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0.0, 0.5, 0.2, 0.3).pack(mav)
    c, _ = command_from_message(_reference_decode(raw)[0], ROTOR_MAX_N)
    np.testing.assert_allclose(c.setpoint, [0.0, -0.5, -0.2], atol=1e-6)
