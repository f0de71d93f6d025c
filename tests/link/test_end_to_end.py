"""Real-time flights over 127.0.0.1 UDP and over a pty serial pair: SITL thread + ground station.

Truth is the SITL's plant state (``sim.true_euler``), not what the ground station was told.
"""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest
from linkhelpers import start_sitl, stop_sitl
from pymavlink.dialects.v20 import common as mavlink2

from sphere_mpc.control import make_controller
from sphere_mpc.link.ground import ConnectError, FlyConfig, GroundStation
from sphere_mpc.link.sitl import SitlConfig
from sphere_mpc.link.transport import SerialTransport, UdpTransport
from sphere_mpc.params import load_params
from sphere_mpc.sim.scenarios import Scenario

PARAMS = load_params()
KEY = bytes(range(7, 39))


def _udp_pair(**sitl_kw):
    server = UdpTransport(("127.0.0.1", 0))
    sitl, th = start_sitl(SitlConfig(PARAMS, **sitl_kw), server)
    client = UdpTransport(remote=server.local_address)
    return sitl, th, client


def _fly(transport, controller, angle_deg=30.0, duration_s=3.0, key=None, log_dir=None):
    sc = Scenario(kind="step", axis="roll", angle_deg=angle_deg, duration_s=duration_s)
    gs = GroundStation(FlyConfig(PARAMS, sc, key=key, log_dir=log_dir), transport,
                       make_controller(controller, PARAMS))
    gs.connect()
    return gs, gs.fly()


def _assert_converged(sitl, result, angle_deg, tol_deg=1.5):
    true_roll_deg = math.degrees(sitl.sim.true_euler()[0])
    assert abs(true_roll_deg - angle_deg) < tol_deg, true_roll_deg
    assert abs(result["final_error_deg"]) < tol_deg
    assert result["stop_reason"] == "completed"
    assert result["msgs_received"] > 0 and result["msgs_sent"] >= result["cycles"]


def test_udp_pid_step_converges_with_timing_and_link_figures(tmp_path):
    sitl, th, client = _udp_pair(log_dir=tmp_path / "sitl")
    try:
        gs, res = _fly(client, "pid", duration_s=3.0, log_dir=tmp_path / "fly")
        _assert_converged(sitl, res, 30.0)
        assert sitl.stats.commands_accepted >= res["cycles"] - 5
        for k in ("period_jitter_ms_p50", "period_jitter_ms_p99", "deadline_misses", "solve_time_us_p99",
                  "link_rtt_ms_median", "msgs_sent", "msgs_received", "msgs_dropped", "overshoot_deg"):
            assert res[k] is not None, k
        assert 0 < res["link_rtt_ms_median"] < 100
        # like simulate's JSON: flight seconds and real-time factor; and where the metrics come from
        assert res["sim_time_s"] == pytest.approx(3.0) and 0.9 < res["realtime_factor"] < 1.1
        assert res["metrics_source"] == "telemetry"
        assert 0 < res["measurement_age_ms_median"] < 10 and res["clock_offset_ms"] is not None
        # the vehicle flew the PID's rate gains, set over PARAM_SET
        assert sitl.rate_gains[0].kp == pytest.approx(PARAMS.pid.rate_gains[0].kp, rel=1e-6)
    finally:
        stop_sitl(sitl, th)
        client.close()
    rows = (tmp_path / "fly" / "fly-timeseries.csv").read_text().splitlines()
    assert len(rows) == res["cycles"] + 1
    assert (tmp_path / "sitl" / "sitl-events.csv").read_text().count("ACTIVE") == 1


def test_pty_serial_mpc_pid_step_converges(pty_cable):
    server = SerialTransport(pty_cable.a, 460800)
    sitl, th = start_sitl(SitlConfig(PARAMS), server)
    client = SerialTransport(pty_cable.b, 460800)
    try:
        _, res = _fly(client, "mpc-pid", duration_s=3.0)
        _assert_converged(sitl, res, 30.0)
    finally:
        stop_sitl(sitl, th)
        client.close()


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["pid", "mpc-pid"])
@pytest.mark.parametrize("link", ["udp", "serial"])
def test_step_converges_both_controllers_both_links(controller, link, pty_cable):
    if link == "udp":
        sitl, th, client = _udp_pair()
    else:
        sitl, th = start_sitl(SitlConfig(PARAMS), SerialTransport(pty_cable.a, 921600))
        client = SerialTransport(pty_cable.b, 921600)
    try:
        _, res = _fly(client, controller, duration_s=5.0)
        _assert_converged(sitl, res, 30.0, tol_deg=1.0)
    finally:
        stop_sitl(sitl, th)
        client.close()


def test_stopping_the_ground_station_engages_failsafe_within_timeout_plus_a_period():
    timeout_s = 0.5
    sitl, th, client = _udp_pair(failsafe_timeout_s=timeout_s)
    try:
        sc = Scenario(kind="step", axis="roll", angle_deg=20.0, duration_s=30.0)
        gs = GroundStation(FlyConfig(PARAMS, sc), client, make_controller("pid", PARAMS))
        gs.connect()
        import threading

        t = threading.Thread(target=gs.fly, daemon=True)
        t.start()
        time.sleep(1.5)
        gs.stop()
        t.join(timeout=5)
        deadline = time.monotonic() + 3.0
        while sitl.stats.failsafe_entries == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert sitl.stats.failsafe_entries == 1
        gap = sitl.failsafe_entry_times_s[0] - sitl.last_command_s
        period = 1.0 / PARAMS.timing.outer_rate_hz
        assert timeout_s < gap <= timeout_s + period + 0.02  # 20 ms: scheduling margin on a loaded machine
        time.sleep(1.0)
        assert abs(math.degrees(sitl.sim.true_euler()[0])) < 5.0  # levelled from 20 deg
        assert sitl.mode == "failsafe"
        # commands return: the vehicle recovers
        gs2 = GroundStation(FlyConfig(PARAMS, Scenario(kind="hover", duration_s=0.5)), client,
                            make_controller("pid", PARAMS))
        gs2.connect()
        gs2.fly()
        assert sitl.stats.failsafe_exits == 1 and sitl.mode == "active"
        assert any(t.startswith("FAILSAFE exit") for t in gs2.vehicle_texts)  # the ground side hears it
    finally:
        stop_sitl(sitl, th)
        client.close()


def test_keyed_sitl_ignores_plain_pymavlink_client_and_replays():
    sitl, th, keyed = _udp_pair(key=KEY)
    plain = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plain.bind(("127.0.0.1", 0))
    target = sitl.transport.local_address
    try:
        mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)  # plain pymavlink, no key
        roll0 = sitl.sim.true_euler()[0]
        for _ in range(50):
            msg = mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 3.0, 0.0, 0.0, 0.5)
            plain.sendto(msg.pack(mav), target)
            time.sleep(0.01)
        time.sleep(0.2)
        assert sitl.stats.commands_accepted == 0
        assert sitl.stats.commands_rejected_unsigned == 50
        assert sitl.mode == "standby"
        assert abs(sitl.sim.true_euler()[0] - roll0) < math.radians(2.0)  # 3 rad/s for 0.5 s would be 86 deg
        # an unkeyed ground station cannot even start a flight
        unkeyed = UdpTransport(remote=target)
        with pytest.raises(ConnectError, match="did not acknowledge"):
            sc = Scenario(kind="hover", duration_s=1.0)
            GroundStation(FlyConfig(PARAMS, sc, connect_timeout_s=1.0), unkeyed,
                          make_controller("pid", PARAMS)).connect()
        unkeyed.close()
        # a signed command is accepted once; its replays are counted and ignored
        from sphere_mpc.control.base import Command, CommandMode
        from sphere_mpc.link.wire import Encoder

        raw = Encoder(255, 190, KEY, link_id=4).set_attitude_target(
            0.0, Command(CommandMode.RATES, np.zeros(3), PARAMS.vehicle.hover_thrust_n), 9.5)
        plain.sendto(raw, target)
        time.sleep(0.1)
        assert sitl.stats.commands_accepted == 1
        for _ in range(20):
            plain.sendto(raw, target)
            time.sleep(0.005)
        time.sleep(0.1)
        assert sitl.stats.commands_accepted == 1 and sitl.stats.commands_rejected_replay == 20
    finally:
        stop_sitl(sitl, th)
        keyed.close()
        plain.close()


@pytest.mark.slow
def test_keyed_flight_with_latency_and_loss_predicts_through_gaps():
    sitl, th, client = _udp_pair(key=KEY, latency_s=0.01, loss_probability=0.05, seed=3)
    try:
        _, res = _fly(client, "mpc-pid", angle_deg=20.0, duration_s=4.0, key=KEY)
        assert res["stop_reason"] == "completed"
        assert res["msgs_dropped"] > 0
        assert res["link_rtt_ms_median"] >= 20.0  # 10 ms each way
        assert res["input_delay_ms"] == pytest.approx(res["link_rtt_ms_median"] / 2, rel=0.3)
        assert abs(math.degrees(sitl.sim.true_euler()[0]) - 20.0) < 3.0
    finally:
        stop_sitl(sitl, th)
        client.close()


def test_vehicle_vanishing_mid_flight_makes_the_station_hold_not_crash():
    sitl, th, client = _udp_pair()
    sc = Scenario(kind="hover", duration_s=2.5)
    gs = GroundStation(FlyConfig(PARAMS, sc), client, make_controller("pid", PARAMS))
    try:
        gs.connect()
        import threading

        threading.Timer(1.0, sitl.stop).start()
        res = gs.fly()
        assert res["stop_reason"] == "completed"
        assert res["hold_cycles"] > 50 and res["telemetry_gaps"] >= 1
        assert 0 < res["predicted_cycles"] <= 12  # 100 ms of prediction at 100 Hz, then hold
    finally:
        stop_sitl(sitl, th)
        client.close()


def test_disturbance_scenario_injects_a_collision_the_controller_rejects():
    sitl, th, client = _udp_pair()
    sc = Scenario(kind="disturbance", axis="roll", duration_s=2.5, disturbance_time_s=0.8)
    gs = GroundStation(FlyConfig(PARAMS, sc), client, make_controller("mpc-pid", PARAMS))
    try:
        gs.connect()
        res = gs.fly()
        assert res["disturbance_injected"] is True and sitl.stats.injections == 1
        assert res["max_error_deg"] > 2.0  # the 120 deg/s jump was felt ...
        assert abs(math.degrees(sitl.sim.true_euler()[0])) < 1.0  # ... and rejected by the end
        # the applied torques crossed the link (ACTUATOR_CONTROL_TARGET) and Algorithm 2's detector saw the jump
        tau = gs.telemetry.applied_torque_nm
        assert tau is not None and np.all(np.abs(tau) <= 1.1)
        assert gs.controller.detector.fire_count >= 1
    finally:
        stop_sitl(sitl, th)
        client.close()


class _CycleStampedGroundStation(GroundStation):
    """The old behaviour, for comparison: the measurement dated at the cycle (its age ignored)."""

    def measurement_time_local(self) -> float:
        return self.clock()


def _true_overshoot_deg(log_dir, angle_deg: float) -> float:
    import csv

    with open(log_dir / "sitl-timeseries.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["mode"] == "active"]
    return max(math.degrees(float(r["true_roll_rad"])) for r in rows) - angle_deg


@pytest.mark.slow
def test_measurement_age_compensation_cuts_overshoot_with_20ms_each_way(tmp_path):
    """sitl latency 20 ms each way (RTT 40 ms): MPC-PID 30 deg step over UDP. With the measurement dated at
    its vehicle time the predictor covers the whole loop delay (simulate --latency-ms 40: ~0 deg overshoot);
    dated at the cycle it covered only the uplink half (~1.6 deg overshoot)."""
    out = {}
    for name, cls in (("cycle-stamped", _CycleStampedGroundStation), ("vehicle-stamped", GroundStation)):
        server = UdpTransport(("127.0.0.1", 0))
        sitl, th = start_sitl(SitlConfig(PARAMS, latency_s=0.02, log_dir=tmp_path / name), server)
        client = UdpTransport(remote=server.local_address)
        try:
            sc = Scenario(kind="step", axis="roll", angle_deg=30.0, duration_s=3.0)
            gs = cls(FlyConfig(PARAMS, sc), client, make_controller("mpc-pid", PARAMS))
            gs.connect()
            res = gs.fly()
        finally:
            stop_sitl(sitl, th)
            client.close()
        assert res["stop_reason"] == "completed" and res["input_delay_ms"] == pytest.approx(20.0, abs=3.0)
        out[name] = (res["overshoot_deg"], _true_overshoot_deg(tmp_path / name, 30.0), res)
    (tel_old, true_old, _), (tel_new, true_new, res) = out["cycle-stamped"], out["vehicle-stamped"]
    assert res["measurement_age_ms_median"] == pytest.approx(21.0, abs=3.0)  # downlink 20 ms + waiting
    assert tel_new < 0.6 and true_new < 0.6, out
    assert tel_new < tel_old - 0.5 and true_new < true_old - 0.5, out


@pytest.mark.parametrize("preview", [True, False])
def test_fly_gives_the_mpc_the_scenarios_reference_over_its_horizon(preview):
    """The ground station passes the controller the flown scenario's reference at the times it asks for (a ramp,
    sampled as it is), or the reference now when its preview is off."""
    from sphere_mpc.sim.scenarios import Reference, Segment

    sitl, th, client = _udp_pair()
    ctrl = make_controller("mpc-pid", PARAMS, preview=preview)
    seen = []
    real = ctrl.update
    sc = Scenario(kind="hover", axis="roll", duration_s=1.0,
                  reference=Reference(segments=(Segment("ramp", 1.0, 10.0),)))
    try:
        gs = GroundStation(FlyConfig(PARAMS, sc), client, ctrl)
        gs.connect()  # its warm-up calls are not the flight's
        ctrl.update = lambda t, m, r: seen.append((t, np.array(r), ctrl.preview_offsets_s.copy())) or real(t, m, r)
        res = gs.fly()
    finally:
        stop_sitl(sitl, th)
        client.close()
    assert res["stop_reason"] == "completed" and len(seen) > 50
    for t, r, off in seen:
        if preview:
            assert r.shape == (PARAMS.mpc.horizon, 4)
            np.testing.assert_allclose(r[:, 1], np.radians(10.0) * np.minimum(t + off, 1.0), atol=1e-12)
        else:
            assert r.shape == (4,) and r[1] == pytest.approx(np.radians(10.0) * t, abs=1e-12)
