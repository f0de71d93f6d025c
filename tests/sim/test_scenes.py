"""Scenes (``sim.scenes``): what the shipped ones contain, what a user's file may carry, and what is refused."""

import numpy as np
import pytest

from sphere_mpc.errors import ConfigError
from sphere_mpc.model import plant as pm
from sphere_mpc.params import ContactParams, Params
from sphere_mpc.sim import scenes
from sphere_mpc.sim.backends import make_plant_backend
from sphere_mpc.sim.mujoco_plant import MujocoBody


def _bound(scene, contact=None):
    b = MujocoBody(scene, contact or ContactParams())
    b.bind(pm.pack_params(Params()))
    return b


@pytest.mark.parametrize("name", scenes.SCENES)
def test_shipped_scenes_carry_the_parameter_sets_surface(name):
    c = ContactParams(lawn_friction=0.51, lawn_rolling_resistance=0.12, wall_friction=0.33)
    info = scenes.check_scene(name, c)
    if name in ("lawn", "hardwood", "gravel"):
        assert (info.ground_friction, info.rolling_resistance) == c.surface(name)
    if name == "room":
        assert info.ground_friction == c.hardwood_friction and info.wall_friction == 0.33
    assert info.contact_possible == (name != "air")
    b = _bound(name, c)
    mujoco = scenes.mujoco_module()
    want = mujoco.mjtIntegrator.mjINT_RK4 if name == "air" else mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert b.model.opt.integrator == want
    assert b.model.opt.timestep == pytest.approx(1e-3)


def test_the_room_has_walls_3_m_from_the_centre_and_the_floor_is_at_zero():
    b = _bound("room")
    for d in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0)):
        assert b.ray_m([0, 0, 1.0], d) == pytest.approx(scenes.ROOM_HALF_WIDTH_M)
    assert b.ray_m([0, 0, 1.0], [0, 0, -1]) == pytest.approx(1.0)
    assert b.ray_m([0, 0, 1.0], [0, 0, 1]) == float("inf")


def test_gravel_relief_is_seeded_and_as_high_as_the_parameter_says():
    c = ContactParams()
    heights = []
    for seed in (0, 0, 1):
        b = _bound("gravel", ContactParams(gravel_seed=seed))
        tops = [50.0 - b.ray_m([x, y, 50.0], [0, 0, -1]) for x, y in np.random.default_rng(5).uniform(-3, 3, (200, 2))]
        heights.append(np.array(tops))
    assert np.array_equal(heights[0], heights[1])
    assert not np.array_equal(heights[0], heights[2])
    assert heights[0].min() >= -1e-9 and heights[0].max() <= c.gravel_bump_height_m + 1e-9
    assert heights[0].max() - heights[0].min() > 0.5 * c.gravel_bump_height_m


def test_a_user_scene_without_numerics_takes_hardwood_friction_and_no_rolling_resistance(tmp_path):
    f = tmp_path / "plain.xml"
    f.write_text('<mujoco><worldbody><geom type="plane" size="5 5 0.1"/></worldbody></mujoco>')
    c = ContactParams()
    info = scenes.check_scene(str(f), c)
    assert (info.ground_friction, info.wall_friction, info.rolling_resistance) == (c.hardwood_friction,
                                                                                    c.wall_friction, 0.0)
    g = tmp_path / "own.xml"
    g.write_text('<mujoco><custom><numeric name="ground_friction" data="0.7"/><numeric name="wall_friction" '
                 'data="0.2"/><numeric name="rolling_resistance" data="0.03"/></custom>'
                 '<worldbody><geom type="plane" size="5 5 0.1"/></worldbody></mujoco>')
    info = scenes.check_scene(str(g), c)
    assert (info.ground_friction, info.wall_friction, info.rolling_resistance) == (0.7, 0.2, 0.03)


@pytest.mark.parametrize(("xml", "words"), [
    ('<mujoco><worldbody><body name="sphere_mpc_vehicle"/></worldbody></mujoco>', "reserved"),
    ('<mujoco><worldbody><site name="sphere_mpc_touch"/></worldbody></mujoco>', "reserved"),
    ('<mujoco><custom><numeric name="rolling_resistance" data="-0.1"/></custom><worldbody/></mujoco>', "[0, 1]"),
    ('<mujoco><custom><numeric name="wall_friction" data="nan"/></custom><worldbody/></mujoco>', "[0, 5]"),
    ('<mujoco><worldbody><geom type="plane"</worldbody></mujoco>', "not valid MJCF"),
    ('<mujoco><worldbody><geom type="mesh" mesh="nope"/></worldbody></mujoco>', "does not compile"),
])
def test_bad_user_scenes_are_refused_in_one_line(tmp_path, xml, words):
    f = tmp_path / "bad.xml"
    f.write_text(xml)
    with pytest.raises(ConfigError) as info:
        scenes.check_scene(str(f))
    assert words in str(info.value) and "\n" not in str(info.value)


def test_scene_arguments_are_resolved_or_refused(tmp_path):
    assert scenes.resolve_scene("lawn") == "lawn"
    with pytest.raises(ConfigError, match="unknown scene 'moon'"):
        scenes.resolve_scene("moon")
    with pytest.raises(ConfigError, match="not found"):
        scenes.resolve_scene(tmp_path / "none.xml")
    with pytest.raises(ConfigError, match="free air only"):
        make_plant_backend("rigid", scene="lawn")
    assert make_plant_backend("rigid", scene="air").name == "rigid"
