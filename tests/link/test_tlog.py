"""The ``--log`` telemetry log (.tlog) reads back with pymavlink, message for message, and a mode change is
announced by a HEARTBEAT at once (issue 12, section 4)."""

from __future__ import annotations

import collections
import math
import socket
import time

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from linkhelpers import start_sitl, stop_sitl
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from sphere_mpc.control import make_controller
from sphere_mpc.link.ground import FlyConfig, GroundStation
from sphere_mpc.link.sitl import SitlConfig
from sphere_mpc.link.tlog import TlogWriter
from sphere_mpc.link.transport import UdpTransport
from sphere_mpc.link.wire import Encoder
from sphere_mpc.params import load_params
from sphere_mpc.sim.scenarios import Scenario

PARAMS = load_params()
KEY = bytes(range(3, 35))


def read_tlog(path):
    """[(unix time s, sender sysid, type)] of every message pymavlink reads from ``path``."""
    m = mavutil.mavlink_connection(str(path))
    out = []
    while (msg := m.recv_match()) is not None:
        if msg.get_type() != "BAD_DATA":
            out.append((msg._timestamp, msg.get_srcSystem(), msg.get_type()))
    m.close()
    return out


angles = st.floats(-3.0, 3.0, allow_nan=False)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 1e-3 * 3600, allow_nan=False), angles, angles, st.booleans()),
                min_size=1, max_size=40),
       st.booleans())
def test_tlog_reads_back_with_pymavlink_time_and_message_for_message(tmp_path_factory, records, signed):
    path = tmp_path_factory.mktemp("tlog") / "x.tlog"
    clock_s = [1.7e9]
    w = TlogWriter(path, clock=lambda: clock_s[0])
    enc = Encoder(1, 1, KEY if signed else None, link_id=0)
    want = []
    for dt_s, roll, pitch, heartbeat in records:
        clock_s[0] += dt_s
        raw = (enc.heartbeat(True, mavlink2.MAV_STATE_CRITICAL) if heartbeat
               else enc.attitude(1.0, np.array([roll, pitch, 0.0]), np.zeros(3)))
        w.write(raw)
        want.append((clock_s[0], "HEARTBEAT" if heartbeat else "ATTITUDE"))
    w.close()
    got = read_tlog(path)
    assert [g[2] for g in got] == [x[1] for x in want]
    assert all(abs(g[0] - x[0]) < 2e-6 for g, x in zip(got, want, strict=True))  # microsecond stamps


def test_fly_and_sitl_tlogs_hold_every_message_their_counters_count(tmp_path):
    server = UdpTransport(("127.0.0.1", 0))
    sitl, th = start_sitl(SitlConfig(PARAMS, key=KEY, log_dir=tmp_path / "sitl"), server)
    client = UdpTransport(remote=server.local_address)
    t_before = time.time()
    try:
        sc = Scenario(kind="step", axis="roll", angle_deg=20.0, duration_s=1.5)
        gs = GroundStation(FlyConfig(PARAMS, sc, key=KEY, log_dir=tmp_path / "fly"), client,
                           make_controller("pid", PARAMS))
        gs.connect()
        res = gs.fly()
        gs.close_logs()
    finally:
        stop_sitl(sitl, th)
        client.close()
    fly = read_tlog(tmp_path / "fly" / "fly.tlog")
    assert len(fly) == res["msgs_sent"] + res["msgs_received"]
    by = collections.Counter((s, t) for _, s, t in fly)
    assert sum(n for (s, _), n in by.items() if s == 1) == res["msgs_received"]  # vehicle -> us
    assert sum(n for (s, _), n in by.items() if s == 255) == res["msgs_sent"]  # us -> vehicle
    assert by[(1, "ATTITUDE")] > 100 and by[(255, "SET_ATTITUDE_TARGET")] >= res["cycles"]
    stamps = [t for t, _, _ in fly]
    assert t_before - 1 <= stamps[0] and stamps == sorted(stamps) and stamps[-1] <= time.time() + 1
    vehicle = read_tlog(tmp_path / "sitl" / "sitl.tlog")
    assert len(vehicle) == sitl.stats.msgs_sent + sitl.stats.msgs_received


def test_failsafe_shows_as_critical_heartbeat_within_0_1_s():
    server = UdpTransport(("127.0.0.1", 0))
    sitl, th = start_sitl(SitlConfig(PARAMS, failsafe_timeout_s=0.3), server)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.02)
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    rx = mavlink2.MAVLink(None)
    try:
        hover = PARAMS.vehicle.hover_thrust_n / (4 * PARAMS.vehicle.rotor_thrust_max_n)
        for _ in range(30):  # commands: ACTIVE; then silence: failsafe after 0.3 s
            sock.sendto(mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0, hover).pack(mav),
                        server.local_address)
            time.sleep(0.01)
        critical_at = None
        end = time.monotonic() + 3.0
        while critical_at is None and time.monotonic() < end:
            try:
                data = sock.recv(65535)
            except TimeoutError:
                continue
            now = time.monotonic()
            for msg in rx.parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT" and msg.system_status == mavlink2.MAV_STATE_CRITICAL:
                    critical_at = now
        assert sitl.stats.failsafe_entries == 1 and critical_at is not None
        engaged_at = sitl._t0 + sitl.failsafe_entry_times_s[0]  # the SITL's clock is time.monotonic
        assert 0 <= critical_at - engaged_at < 0.1, critical_at - engaged_at
        assert not math.isnan(critical_at)
    finally:
        stop_sitl(sitl, th)
        sock.close()
