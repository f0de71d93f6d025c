"""Where the contact kinds start and what they fly: ground-roll's altitude reference is the cage's rest height, so
that the outer controllers' altitude channel is at equilibrium while the thrust share is commanded (a reference 1 m
above the floor made the offset-free MPC's observer run away and turn the cage over, found by the section V
contact-torque study); wall-hit arrives at the asked speed and angle on the wall along the axis; a start inside
the scene is refused; placement looks through moving bodies."""

from __future__ import annotations

import numpy as np
import pytest

from sphere_mpc.control.registry import make_controller
from sphere_mpc.errors import ConfigError
from sphere_mpc.model import plant as pm
from sphere_mpc.params import Params
from sphere_mpc.sim import Scenario, simulate
from sphere_mpc.sim.backends import make_plant_backend
from sphere_mpc.sim.contact_scenarios import launch_speed_m_s, place


def _run(controller: str, angle_deg: float):
    p = Params()
    sc = Scenario(kind="ground-roll", angle_deg=angle_deg, duration_s=4.0)
    return simulate(p, make_controller(controller, p), sc, plant=make_plant_backend("mujoco", p, "hardwood"))


def test_ground_roll_holds_the_altitude_the_cage_rests_at():
    r = _run("pid", 0.0)
    c = Params().contact
    rest = c.cage_radius_m - c.cage_center_offset_m  # level, the cage touching a floor at z = 0
    assert np.allclose(r.reference[:, 0], r.scenario.z_ref_m)
    assert abs(r.scenario.z_ref_m - rest) < 2e-3  # the placement's clearance plus the contact's few-um sink
    assert np.max(np.abs(r.z_m - rest)) < 2e-3


def test_the_offset_free_mpc_removes_the_skid_offset_that_the_torque_mpc_keeps():
    # the cage skids with its attitude held: sliding friction at the contact point is a sustained roll torque,
    # a constant input disturbance for the observer (docs/section-v.md, contact torque)
    free, plain = _run("mpc-offset-free", 10.0), _run("mpc", 10.0)
    tail = free.t_s > 3.0
    off_free = np.degrees(np.mean(free.euler_rad[tail, 0] - free.reference[tail, 1]))
    off_plain = np.degrees(np.mean(plain.euler_rad[tail, 0] - plain.reference[tail, 1]))
    assert free.counters["contact_fraction"] > 0.95 and plain.counters["contact_fraction"] > 0.95
    assert abs(off_plain) > 1.0  # the torque MPC holds a skid offset ...
    assert abs(off_free) < 0.25 * abs(off_plain)  # ... which the offset-free observer removes


def _wall_hit(angle_deg: float, speed_m_s: float, axis: str = "roll"):
    p = Params()
    sc = Scenario(kind="wall-hit", axis=axis, speed_m_s=speed_m_s, wall_angle_deg=angle_deg, duration_s=1.5)
    return simulate(p, make_controller("pid", p), sc, plant=make_plant_backend("mujoco", p, "room"))


@pytest.mark.parametrize("angle_deg", [0.0, 60.0, -45.0])
def test_a_wall_hit_arrives_at_the_asked_speed_and_angle_on_the_axis_wall(angle_deg):
    # the room's +y wall stands at y = 3 m; the launch speed makes up for drag in closed form (level flight,
    # still air: m v dv/dx = -(k1 v + k2 v^2)), so the simulated plant must arrive at the asked speed
    r = _wall_hit(angle_deg, 2.0)
    c = Params().contact
    assert r.counters["impact_speed_m_s"] == pytest.approx(2.0, rel=0.01)
    t, x, y = r.t_s, r.column("x_m"), r.column("y_m")
    hit = t < r.counters["impact_time_s"]
    i0, i1 = np.searchsorted(t, 0.2), np.flatnonzero(hit)[-1]
    flown = np.degrees(np.arctan2(x[i1] - x[i0], y[i1] - y[i0]))  # from the wall's normal (+y into the wall)
    assert abs(abs(flown) - abs(angle_deg)) < 0.5
    assert np.max(y) == pytest.approx(3.0 - c.cage_radius_m, abs=0.01)  # the cage reached the +y wall ...
    assert np.max(np.abs(x)) < 3.0 - c.cage_radius_m - 0.05  # ... and no other


def test_launch_speed_inverts_the_drag_model():
    p = pm.pack_params(Params())
    v0 = launch_speed_m_s(p, 2.0, 2.0)
    # integrate dv/dx = -(k1 + k2 v) / m by hand (independent of the closed form)
    v, dx = v0, 1e-4
    for _ in range(20000):
        v -= (p[pm.P_DRAG_LIN] + p[pm.P_DRAG_QUAD] * v) / p[pm.P_MASS] * dx
    assert v == pytest.approx(2.0, rel=1e-4)


def test_placement_looks_through_moving_bodies(tmp_path):
    scene = tmp_path / "ball.xml"
    scene.write_text('<mujoco><worldbody><geom type="plane" size="5 5 .1"/>'
                     '<body pos="0 0 0.6"><freejoint/><geom type="sphere" size="0.1" mass="0.1"/></body>'
                     '</worldbody></mujoco>')
    p = Params()
    b = make_plant_backend("mujoco", p, str(scene))
    b.bind(pm.pack_params(p))
    x = pm.initial_state(p)
    place(b, x, Scenario(kind="ground-roll", angle_deg=10.0))
    assert x[2] == pytest.approx(p.contact.cage_radius_m - p.contact.cage_center_offset_m, abs=1e-3)


def test_a_start_inside_the_scene_geometry_is_refused(tmp_path):
    scene = tmp_path / "slab.xml"
    scene.write_text('<mujoco><worldbody><geom type="plane" size="5 5 .1"/>'
                     '<geom name="slab" type="box" pos="0 0 1" size="0.5 0.5 0.1"/></worldbody></mujoco>')
    p = Params()
    b = make_plant_backend("mujoco", p, str(scene))
    b.bind(pm.pack_params(p))
    with pytest.raises(ConfigError, match="overlaps 'slab'"):
        place(b, pm.initial_state(p), Scenario(kind="step"))


@pytest.mark.parametrize(("axis", "speed_m_s", "angle_deg"), [("roll", 5.0, 40.0), ("pitch", 20.0, 45.0)])
def test_a_fast_oblique_wall_hit_in_the_room_shortens_its_run_up_instead_of_failing(axis, speed_m_s, angle_deg):
    # the run-up would need 5 m / 20 m at 40-45 deg: the side walls cut it; the hit still arrives at the speed
    p = Params()
    sc = Scenario(kind="wall-hit", axis=axis, speed_m_s=speed_m_s, wall_angle_deg=angle_deg, duration_s=1.2)
    r = simulate(p, make_controller("pid", p), sc, plant=make_plant_backend("mujoco", p, "room"))
    assert r.counters["impact_speed_m_s"] == pytest.approx(speed_m_s, rel=0.01)
    assert r.counters["impact_time_s"] < 1.0  # shortened


def test_a_post_beside_the_path_shortens_the_run_up_to_behind_it(tmp_path):
    # a post whose face is 0.12 m from the path's centre line: a line misses it, the cage (R = 0.2 m) would not
    scene = tmp_path / "post.xml"
    scene.write_text('<mujoco><worldbody><geom type="plane" size="10 10 .1"/>'
                     '<geom name="wall" type="box" pos="3.1 0 1.5" size="0.1 5 1.5"/>'
                     '<geom name="post" type="box" pos="1.5 0.22 1" size="0.1 0.1 1"/></worldbody></mujoco>')
    p = Params()
    sc = Scenario(kind="wall-hit", axis="pitch", speed_m_s=2.0, duration_s=1.5)
    b = make_plant_backend("mujoco", p, str(scene))
    r = simulate(p, make_controller("pid", p), sc, plant=b)
    x0 = r.column("x_m")[0]
    corner = np.hypot(x0 - 1.6, 0.12)  # the post's nearest edge (x = 1.6, y = 0.12) from the start
    assert x0 > 1.6 and corner > p.contact.cage_radius_m  # starts past the post, clear of it
    assert r.counters["impact_speed_m_s"] == pytest.approx(2.0, rel=0.01)
    assert np.max(np.abs(r.column("y_m"))) < 0.01  # no sideways knock from the post (drift: ~3 mm)


def test_wall_hit_refuses_a_thrust_share():
    with pytest.raises(ConfigError, match="thrust_fraction"):
        Scenario(kind="wall-hit", thrust_fraction=0.5)
