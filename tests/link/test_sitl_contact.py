"""The SITL on the contact backend (``sitl --plant mujoco --scene ...``): real-time flights over 127.0.0.1 UDP and
the bad plant/scene/start inputs (one line, exit 2, before the port or the logs are opened).

Truth is the SITL's plant state (``sim.true_state``) and the scene's geometry, not what the ground station was told.
"""

from __future__ import annotations

import math
import time

import pytest
from linkhelpers import start_sitl, stop_sitl

from sphere_mpc.control import make_controller
from sphere_mpc.link.cli import main
from sphere_mpc.link.ground import FlyConfig, GroundStation
from sphere_mpc.link.sitl import SitlConfig
from sphere_mpc.link.transport import UdpTransport
from sphere_mpc.model import state as st
from sphere_mpc.params import load_params
from sphere_mpc.sim.scenarios import Scenario

PARAMS = load_params()


def _udp_pair(**sitl_kw):
    server = UdpTransport(("127.0.0.1", 0))
    sitl, th = start_sitl(SitlConfig(PARAMS, **sitl_kw), server)
    client = UdpTransport(remote=server.local_address)
    return sitl, th, client


def _fly(transport, controller, scenario):
    gs = GroundStation(FlyConfig(PARAMS, scenario), transport, make_controller(controller, PARAMS))
    gs.connect()
    return gs.fly()


def test_contact_plant_flies_a_step_in_real_time_above_the_floor():
    sitl, th, client = _udp_pair(plant="mujoco", scene="hardwood")
    try:
        res = _fly(client, "pid", Scenario(kind="step", axis="roll", angle_deg=20.0, duration_s=3.0))
        assert res["stop_reason"] == "completed"
        assert abs(math.degrees(sitl.sim.true_euler()[0]) - 20.0) < 1.5
        rep = sitl.report()
        assert rep["plant"] == "mujoco" and rep["scene"] == "hardwood"
        # hovering at 1 m the cage (radius 0.2 m) never reaches the floor at z = 0
        assert rep["contact_fraction"] == 0.0
        assert sitl.sim.true_state()[st.X_Z] > 0.5
        # the time spent integrating is reported (what it costs is a measurement: README, not asserted)
        assert 0.0 < rep["plant_load"] and rep["max_advance_ms"] > 0.0
    finally:
        stop_sitl(sitl, th)


def test_ground_start_rests_on_the_floor_then_the_ground_station_lifts_it():
    sitl, th, client = _udp_pair(plant="mujoco", scene="hardwood", start="ground")
    try:
        c = PARAMS.contact
        rest_z_m = c.cage_radius_m - c.cage_center_offset_m  # cage touching the floor at z = 0
        time.sleep(1.0)  # standby on the floor
        x = sitl.sim.true_state()
        assert x[st.X_Z] == pytest.approx(rest_z_m, abs=0.005)
        assert max(abs(v) for v in sitl.sim.true_euler()[:2]) < math.radians(1.0)
        assert sitl.sim.backend.stats()["contact_fraction"] > 0.95
        res = _fly(client, "pid", Scenario(kind="hover", duration_s=3.0))
        assert res["stop_reason"] == "completed"
        z = sitl.sim.true_state()[st.X_Z]
        assert z > rest_z_m + 0.3, z  # took off towards the station's 1 m reference
        assert max(abs(v) for v in sitl.sim.true_euler()[:2]) < math.radians(3.0)
    finally:
        stop_sitl(sitl, th)


def test_live_ground_roll_holds_the_tilt_and_rolls_the_cage_along_the_floor():
    sitl, th, client = _udp_pair(plant="mujoco", scene="hardwood", start="ground")
    try:
        c = PARAMS.contact
        rest_z_m = c.cage_radius_m - c.cage_center_offset_m
        res = _fly(client, "pid", Scenario(kind="ground-roll", axis="roll", angle_deg=10.0, step_time_s=0.5,
                                           duration_s=3.0))
        assert res["stop_reason"] == "completed"
        x = sitl.sim.true_state()
        assert abs(math.degrees(sitl.sim.true_euler()[0]) - 10.0) < 1.5
        # 0.8 of the weight carried by the rotors: the cage stays on the floor ...
        assert x[st.X_Z] == pytest.approx(rest_z_m, abs=0.01)
        assert sitl.report()["contact_fraction"] > 0.9
        # ... and the thrust tilted by +10 deg roll (body z towards -y) pushes it along -y
        assert x[st.X_POS + 1] < -0.1 and x[st.X_VEL + 1] < 0.0
    finally:
        stop_sitl(sitl, th)


@pytest.mark.parametrize("extra, expect", [
    (["--scene", "hardwood"], "needs --plant mujoco"),
    (["--plant", "mujoco", "--scene", "moon"], "unknown scene 'moon'"),
    (["--plant", "mujoco", "--scene", "{tmp}/nothere.xml"], "not found"),
    (["--plant", "mujoco", "--scene", "{tmp}/bad.xml"], "not valid MJCF"),
    (["--start", "ground"], "needs the contact backend"),
    (["--plant", "mujoco", "--scene", "air", "--start", "ground"], "no floor under its origin"),
])
def test_bad_plant_scene_or_start_is_one_line_before_the_port_and_logs(capsys, tmp_path, extra, expect):
    (tmp_path / "bad.xml").write_text("<mujoco><worldbody><geom type='nonsense'/></worldbody></mujoco>")
    busy = UdpTransport(("127.0.0.1", 0))  # had the port been opened first, the error would be "in use"
    try:
        argv = ["sitl", "--udp", f"127.0.0.1:{busy.local_address[1]}", "--log", str(tmp_path / "logs"),
                *(a.replace("{tmp}", str(tmp_path)) for a in extra)]
        assert main(argv) == 2
    finally:
        busy.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err
    assert not (tmp_path / "logs").exists()
