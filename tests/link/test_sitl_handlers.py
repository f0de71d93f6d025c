"""SITL and ground-station frame handling driven through an in-memory transport (no clock, no sockets)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from linkhelpers import FakeTransport

from sphere_mpc.control.base import Command, CommandMode
from sphere_mpc.link.ground import FlyConfig, GroundStation
from sphere_mpc.link.sitl import SitlConfig, SitlFlightController
from sphere_mpc.link.wire import RATE_GAIN_PARAM_IDS, Encoder
from sphere_mpc.params import load_params

KEY = bytes(range(100, 132))
PARAMS = load_params()
GCS = ("127.0.0.1", 40000)


def _sitl(key=None):
    return SitlFlightController(SitlConfig(PARAMS, key=key), FakeTransport())


def _pump(sitl, now=1.0):
    sitl._receive(now, True)
    for frame, peer in sitl.rx.pop_due(now):
        sitl._handle(frame, peer, now)


def _cmd(enc, roll_rate=2.0):
    return enc.set_attitude_target(0.0, Command(CommandMode.RATES, np.array([roll_rate, 0, 0]), 12.0), 9.5)


def test_unsigned_command_with_key_is_counted_and_not_acted_on():
    sitl = _sitl(KEY)
    before = sitl.last_command
    sitl.transport.inject(_cmd(Encoder(255, 190)), GCS)
    _pump(sitl)
    s = sitl.stats
    assert s.commands_accepted == 0 and s.commands_rejected_unsigned == 1
    assert sitl.mode == "standby" and sitl.last_command is before and sitl.last_command_s is None
    assert GCS in sitl.monitors and GCS not in sitl.peers  # gets telemetry, nothing else


def test_signed_command_accepted_and_its_replay_rejected():
    sitl = _sitl(KEY)
    raw = _cmd(Encoder(255, 190, KEY, link_id=1), roll_rate=0.5)
    sitl.transport.inject(raw, GCS)
    _pump(sitl, 1.0)
    assert sitl.stats.commands_accepted == 1 and sitl.mode == "active"
    np.testing.assert_allclose(sitl.last_command.setpoint, [0.5, 0, 0], atol=1e-6)
    t_accepted = sitl.last_command_s
    for _ in range(3):
        sitl.transport.inject(raw, ("127.0.0.1", 50000))  # replayed, even from another address
    _pump(sitl, 1.1)
    assert sitl.stats.commands_accepted == 1 and sitl.stats.commands_rejected_replay == 3
    assert sitl.last_command_s == t_accepted


def test_forged_packets_do_not_lock_out_the_genuine_sender():
    sitl = _sitl(KEY)
    enc = Encoder(255, 190, KEY, link_id=1)
    sitl.transport.inject(_cmd(enc), GCS)
    _pump(sitl, 1.0)
    forged = bytearray(_cmd(enc))
    ts = int.from_bytes(forged[-12:-6], "little") + 10**12
    forged[-12:-6] = ts.to_bytes(6, "little")  # far future, wrong signature
    for _ in range(5):
        sitl.transport.inject(bytes(forged), ("127.0.0.1", 6666))
    _pump(sitl, 1.1)
    assert sitl.stats.commands_rejected_bad_signature == 5
    sitl.transport.inject(_cmd(enc), GCS)
    _pump(sitl, 1.2)
    assert sitl.stats.commands_accepted == 2


def test_param_set_changes_rate_gains_and_is_echoed():
    sitl = _sitl()
    enc = Encoder(255, 190)
    sitl.transport.inject(enc.param_set("RATE_RLL_P", 2.5), GCS)
    _pump(sitl)
    assert sitl.rate_gains[0].kp == pytest.approx(2.5)
    replies = [d for d, p in sitl.tx.pop_due(10.0) if p == GCS]
    assert replies, "PARAM_VALUE echo expected"
    assert RATE_GAIN_PARAM_IDS[0].encode() in replies[-1]


def test_failsafe_after_timeout_then_recovery():
    sitl = _sitl()
    enc = Encoder(255, 190)
    sitl.transport.inject(_cmd(enc, 0.1), GCS)
    _pump(sitl, 1.0)
    sitl._check_failsafe(1.0 + 0.49)
    assert sitl.mode == "active"
    sitl._check_failsafe(1.0 + 0.51)
    assert sitl.mode == "failsafe" and sitl.stats.failsafe_entries == 1
    # the failsafe flies the level-and-hold law: rates oppose the attitude
    m = sitl.sim.measurement()
    cmd = sitl.hold_command(type(m)(m.t_s, np.array([0.2, -0.1, 0.0]), m.rates_rad_s, m.z_m, m.vz_m_s,
                                    m.voltage_v), 1.0)
    assert cmd.setpoint[0] < 0 < cmd.setpoint[1]
    sitl.transport.inject(_cmd(enc, 0.1), GCS)
    _pump(sitl, 2.0)
    assert sitl.mode == "active" and sitl.stats.failsafe_exits == 1


_SITL_KEYED = _sitl(KEY)
_SITL_OPEN = _sitl()
_GOOD = [_cmd(Encoder(255, 190, KEY, link_id=3)), Encoder(255, 190, KEY).param_set("RATE_PIT_D", 0.3),
         Encoder(255, 190).timesync(0, 123), Encoder(255, 190, KEY).heartbeat(False, 4), _cmd(Encoder(255, 190))]


def _corrupt(data: bytes, flips) -> bytes:
    b = bytearray(data)
    for pos, val in flips:
        if b:
            b[pos % len(b)] = val
    return bytes(b)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(st.binary(max_size=300),
                          st.tuples(st.sampled_from(range(len(_GOOD))),
                                    st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=4))),
                max_size=12),
       st.booleans())
def test_sitl_survives_random_and_corrupted_streams(chunks, datagram):
    for sitl in (_SITL_KEYED, _SITL_OPEN):
        accepted = sitl.stats.commands_accepted
        for c in chunks:
            data = c if isinstance(c, bytes) else _corrupt(_GOOD[c[0]], c[1])
            sitl.transport.inject(data, ("127.0.0.1", 1234), datagram)
        _pump(sitl, 5.0)
        sitl._receive(6.0, False)  # idle flush
        for frame, peer in sitl.rx.pop_due(6.0):
            sitl._handle(frame, peer, 6.0)
        if sitl is _SITL_KEYED:
            # a corrupted signed command may keep a valid CRC only if its signature/header bytes changed
            # and then its signature or timestamp check fails - or it is an untouched genuine frame
            assert sitl.stats.commands_accepted - accepted <= sum(
                1 for c in chunks if not isinstance(c, bytes) and c[0] == 0)


_GS = GroundStation(FlyConfig(PARAMS, scenario=None), FakeTransport(), controller=None)
_GS_KEYED = GroundStation(FlyConfig(PARAMS, scenario=None, key=KEY), FakeTransport(), controller=None)
_TELEM = [Encoder(1, 1, KEY).attitude(1.0, np.ones(3), np.ones(3)), Encoder(1, 1).local_position_ned(1.0, 1.0, 0.0),
          Encoder(1, 1).sys_status(11.1), Encoder(1, 1).timesync(5, 6), Encoder(1, 1).statustext("FAILSAFE entry"),
          Encoder(1, 1).param_value("RATE_RLL_P", 1.0, 0, 10), Encoder(1, 1).heartbeat(True, 5)]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(st.binary(max_size=300),
                          st.tuples(st.sampled_from(range(len(_TELEM))),
                                    st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=4))),
                max_size=12),
       st.booleans())
def test_ground_station_survives_random_and_corrupted_streams(chunks, datagram):
    for gs in (_GS, _GS_KEYED):
        for c in chunks:
            data = c if isinstance(c, bytes) else _corrupt(_TELEM[c[0]], c[1])
            gs.transport.inject(data, ("127.0.0.1", 14550), datagram)
        before = gs.telemetry.attitude_count
        gs._receive()
        if gs is _GS_KEYED:  # only the genuine signed ATTITUDE can refresh a keyed station's attitude
            assert gs.telemetry.attitude_count - before <= sum(
                1 for c in chunks if not isinstance(c, bytes) and c[0] == 0)


def test_ground_station_predicts_through_a_gap_then_holds():
    gs = GroundStation(FlyConfig(PARAMS, scenario=None), FakeTransport(), controller=None)
    enc = Encoder(1, 1)
    for raw in (enc.attitude(0.0, np.array([0.1, 0.0, 0.0]), np.array([0.5, 0.0, 0.0])),
                enc.local_position_ned(0.0, 1.0, 0.2), enc.sys_status(11.5)):
        gs.parser.last_rx_s = 0.0
        for f in gs.parser.feed(raw):
            gs._handle(f, now=100.0)
    period = 0.01
    m, state, _ = gs.estimate(100.015, 1.0, period)
    assert state == "fresh" and m.euler_rad[0] == pytest.approx(0.1)
    m, state, age = gs.estimate(100.05, 1.0, period)
    assert state == "predicted" and age == pytest.approx(0.05)
    assert m.euler_rad[0] == pytest.approx(0.1 + 0.5 * 0.05, rel=1e-6)
    assert m.z_m == pytest.approx(1.0 + 0.2 * 0.05, rel=1e-6)
    m, state, _ = gs.estimate(100.2, 1.0, period)
    assert m is None and state == "hold"


def test_collision_injection_applied_once_per_id_and_needs_signature_with_key():
    sitl = _sitl(KEY)
    raw_unsigned = Encoder(255, 190).inject_collision(0, 2.0, injection_id=7)
    sitl.transport.inject(raw_unsigned, GCS)
    _pump(sitl, 1.0)
    assert sitl.stats.injections == 0 and sitl.sim.events.shape[0] == 0
    enc = Encoder(255, 190, KEY)
    for _ in range(3):  # the ground station repeats it on lossy links: one collision
        sitl.transport.inject(enc.inject_collision(0, 2.0, injection_id=7), GCS)
    _pump(sitl, 1.1)
    assert sitl.stats.injections == 1 and sitl.sim.events.shape[0] == 1
    p0 = sitl.sim.true_state()[10]
    sitl.sim.advance_to(sitl.sim.t_s + 0.002)
    assert sitl.sim.true_state()[10] - p0 == pytest.approx(2.0, abs=0.3)  # body rate p jumped by 2 rad/s


def _param_replies(sitl):
    from pymavlink.dialects.v20 import common as mavlink2

    mav = mavlink2.MAVLink(None)
    out = []
    for d, p in sitl.tx.pop_due(1e9):
        if p == GCS:
            out += [m for m in (mav.parse_buffer(d) or []) if m.get_type() in ("PARAM_VALUE", "STATUSTEXT")]
    return out


@pytest.mark.parametrize("name, value", [("RATE_RLL_P", 36.0), ("RATE_PIT_I", 0.2), ("RATE_YAW_D", 41.0),
                                         ("RATE_RLL_D", -0.1), ("RATE_RLL_P", float("inf")),
                                         ("VCOMP_ENABLE", 0.5), ("NO_SUCH_PARAM", 1.0)])
def test_param_set_out_of_range_is_refused_and_reported(name, value):
    sitl = _sitl()
    before = list(sitl.rate_gains), sitl.voltage_compensation
    sitl.transport.inject(Encoder(255, 190).param_set(name, value), GCS)
    _pump(sitl)
    assert (list(sitl.rate_gains), sitl.voltage_compensation) == before
    assert sitl.stats.params_rejected == 1 and sitl.stats.params_set == 0
    assert sitl.report()["params_rejected"] == 1
    replies = _param_replies(sitl)
    texts = [m.text for m in replies if m.get_type() == "STATUSTEXT"]
    assert texts and texts[0].startswith("REJECTED") and name in texts[0]
    if name != "NO_SUCH_PARAM":  # the echo carries the value still in force
        echo = [m for m in replies if m.get_type() == "PARAM_VALUE"]
        assert echo and echo[0].param_value == pytest.approx(sitl.param_value(name), rel=1e-6)


def test_param_set_at_the_documented_bounds_is_accepted():
    from sphere_mpc.link.wire import MAX_RATE_GAINS

    sitl = _sitl()
    enc = Encoder(255, 190)
    for name, v in zip(RATE_GAIN_PARAM_IDS[:3], MAX_RATE_GAINS, strict=True):
        sitl.transport.inject(enc.param_set(name, v), GCS)
    sitl.transport.inject(enc.param_set("RATE_PIT_P", 0.0), GCS)
    _pump(sitl)
    assert sitl.stats.params_set == 4 and sitl.stats.params_rejected == 0
    assert (sitl.rate_gains[0].kp, sitl.rate_gains[0].ki, sitl.rate_gains[0].kd) == pytest.approx(MAX_RATE_GAINS)


def test_param_set_refused_while_active_and_accepted_in_failsafe():
    sitl = _sitl()
    enc = Encoder(255, 190)
    sitl.transport.inject(_cmd(enc, 0.1), GCS)
    _pump(sitl, 1.0)
    assert sitl.mode == "active"
    kp0 = sitl.rate_gains[0].kp
    sitl.transport.inject(enc.param_set("RATE_RLL_P", 2.5), GCS)
    sitl.transport.inject(enc.param_set("VCOMP_ENABLE", 0.0), GCS)
    sitl.transport.inject(enc.param_set("RATE_PIT_P", sitl.rate_gains[1].kp), GCS)  # unchanged: just echoed
    _pump(sitl, 1.1)
    assert sitl.rate_gains[0].kp == kp0 and sitl.voltage_compensation
    assert sitl.stats.params_rejected == 2 and sitl.stats.params_set == 1
    texts = [m.text for m in _param_replies(sitl) if m.get_type() == "STATUSTEXT"]
    assert any("ACTIVE" in t and "RATE_RLL_P" in t for t in texts)
    sitl._check_failsafe(2.0)
    assert sitl.mode == "failsafe"
    sitl.transport.inject(enc.param_set("RATE_RLL_P", 2.5), GCS)
    _pump(sitl, 2.1)
    assert sitl.rate_gains[0].kp == pytest.approx(2.5)


def _gs_feed(gs, raws, now):
    for raw in raws:
        for f in gs.parser.feed(raw):
            gs._handle(f, now=now)


def test_measurement_is_stamped_with_its_vehicle_time_on_the_local_clock():
    """The MPC-PID's predictor runs from Measurement.t_s to t + input delay: the stamp must be the time the
    vehicle took the sample (here 25 ms before the cycle: 20 ms downlink + 5 ms waiting), not the cycle time."""
    class DelayOnly:  # the one controller method the TIMESYNC path calls
        input_delay_s = None

        def set_input_delay(self, d):
            self.input_delay_s = d

    gs = GroundStation(FlyConfig(PARAMS, scenario=None), FakeTransport(), DelayOnly())
    enc = Encoder(1, 1)
    # TIMESYNC: request sent at local 100.000, vehicle clock read 7.020 (its time), answered at local 100.040
    gs._timesync_pending[123] = 100.0
    _gs_feed(gs, [enc.timesync(int(7.020e9), 123)], now=100.040)
    assert gs._clock_offset_s == pytest.approx(100.020 - 7.020)  # local = vehicle + 93 s
    assert gs.stats.rtts_s == [pytest.approx(0.040)]
    assert gs.controller.input_delay_s == pytest.approx(0.020)  # the uplink half: when a command acts
    # sampled at vehicle 7.100 (= local 100.100), arrives at local 100.120, used at local 100.125
    _gs_feed(gs, [enc.attitude(7.100, np.array([0.1, 0, 0]), np.zeros(3)), enc.local_position_ned(7.1, 1, 0),
                  enc.sys_status(11.5)], now=100.120)
    m, state, gap = gs.estimate(100.125, 2.0, 0.01)
    assert state == "fresh" and gap == pytest.approx(0.005)
    assert m.t_s == pytest.approx(2.0 - 0.025)  # flight time axis: 25 ms before the cycle at t = 2.0
    assert gs.stats.measurement_ages_s == [pytest.approx(0.025)]


def test_stale_attitude_is_not_fed_again_as_a_new_measurement():
    gs = GroundStation(FlyConfig(PARAMS, scenario=None), FakeTransport(), controller=None)
    enc = Encoder(1, 1)
    att = enc.attitude(5.0, np.array([0.1, 0, 0]), np.array([0.5, 0, 0]))
    _gs_feed(gs, [att, enc.local_position_ned(5.0, 1, 0), enc.sys_status(11.5)], now=50.0)
    m1, s1, _ = gs.estimate(50.001, 1.0, 0.01)
    assert s1 == "fresh"
    # next cycle: nothing newer arrived -> not the same frame again, but a prediction from it
    m2, s2, gap = gs.estimate(50.011, 1.01, 0.01)
    assert s2 == "stale" and gap == pytest.approx(0.011)
    assert m2.euler_rad[0] == pytest.approx(0.1 + 0.5 * 0.011, rel=1e-6)
    assert m2.t_s == pytest.approx(m1.t_s + 0.011)  # dated when the prediction holds (the cycle)
    # the same time stamp re-sent (a duplicate / a vehicle whose clock stalled) does not refresh it
    _gs_feed(gs, [enc.attitude(5.0, np.array([0.1, 0, 0]), np.array([0.5, 0, 0]))], now=50.02)
    _, s3, gap3 = gs.estimate(50.03, 1.02, 0.01)
    assert s3 == "predicted" and gap3 == pytest.approx(0.03)
    assert gs.estimate(50.2, 1.2, 0.01)[1] == "hold"
    # a newer stamp is fresh again
    _gs_feed(gs, [enc.attitude(5.21, np.array([0.2, 0, 0]), np.zeros(3))], now=50.21)
    m4, s4, _ = gs.estimate(50.211, 1.21, 0.01)
    assert s4 == "fresh" and m4.euler_rad[0] == pytest.approx(0.2)
