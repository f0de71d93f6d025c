"""``simulate --plant mujoco --scene ...`` at the command line: bad scenes refused (one line on stderr, exit 2,
no traceback, nothing created under --out), MuJoCo missing from the environment, and a user's own scene."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sphere_mpc.cli import main

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _run(argv, capsys):
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = int(exc.code or 0)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err.strip()


def _refused(rc, err, *words):
    assert rc == 2, err
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err


SCENE_FILES = {
    "malformed.xml": '<mujoco><worldbody><geom type="plane" size="1 1 0.1"</worldbody></mujoco>',
    "reserved.xml": '<mujoco><worldbody><geom name="sphere_mpc_cage" type="plane" size="5 5 0.1"/></worldbody>'
                    '</mujoco>',
    "friction.xml": '<mujoco><custom><numeric name="ground_friction" data="9"/></custom>'
                    '<worldbody><geom type="plane" size="5 5 0.1"/></worldbody></mujoco>',
    "nofloor.xml": '<mujoco><worldbody><geom type="box" pos="5 5 1" size="0.2 0.2 0.2"/></worldbody></mujoco>',
    "nan.xml": '<mujoco><worldbody><geom type="plane" size="5 5 .1" pos="0 0 nan"/></worldbody></mujoco>',
    "inside.xml": '<mujoco><worldbody><geom type="plane" size="5 5 .1"/>'
                  '<geom name="slab" type="box" pos="0 0 1" size="0.5 0.5 0.1"/></worldbody></mujoco>',
    "huge.xml": '<mujoco><asset><hfield name="h" nrow="4000" ncol="4000" size="10 10 .1 .1"/></asset>'
                '<worldbody><geom type="hfield" hfield="h"/></worldbody></mujoco>',
}

CASES = [  # (argv after "simulate", scene file to write or None, words the one line must carry)
    (["--plant", "mujoco", "--scene", "{d}/malformed.xml"], "malformed.xml", ("not valid MJCF",)),
    (["--plant", "mujoco", "--scene", "{d}/missing.xml"], None, ("missing.xml", "not found")),
    (["--plant", "mujoco", "--scene", "moon"], None, ("unknown scene 'moon'",)),
    (["--scene", "hardwood"], None, ("free air only", "--plant mujoco")),
    (["--plant", "mujoco", "--scene", "air", "--scenario", "ground-roll"], None, ("no floor",)),
    (["--plant", "mujoco", "--scene", "{d}/nofloor.xml", "--scenario", "ground-roll"], "nofloor.xml", ("no floor",)),
    (["--plant", "mujoco", "--scene", "hardwood", "--scenario", "wall-hit"], None, ("no wall",)),
    (["--plant", "mujoco", "--scene", "{d}/reserved.xml"], "reserved.xml", ("reserved",)),
    (["--plant", "mujoco", "--scene", "{d}/friction.xml"], "friction.xml", ("ground_friction", "[0, 5]")),
    (["--scenario", "ground-roll"], None, ("contact backend",)),
    (["--plant", "mujoco", "--scene", "{d}/nan.xml"], "nan.xml", ("non-finite", "geom_pos")),
    (["--plant", "mujoco", "--scene", "{d}/inside.xml"], "inside.xml", ("overlaps 'slab'",)),
    (["--plant", "mujoco", "--scene", "{d}/huge.xml"], "huge.xml", ("heightfields of 16,000,000 points",)),
    (["--plant", "mujoco", "--scene", ""], None, ("empty scene name",)),
    (["--plant", "mujoco", "--scene", "{d}"], None, ("is a directory",)),
    (["--plant", "mujoco", "--scene", "room", "--scenario", "wall-hit", "--speed-m-s", "0"], None, ("speed_m_s",)),
    (["--plant", "mujoco", "--scene", "room", "--speed-m-s", "2"], None, ("applies to --scenario wall-hit",)),
]


@pytest.mark.parametrize(("argv", "scene_file", "words"), CASES,
                         ids=[" ".join(c[0]).replace("{d}/", "") for c in CASES])
def test_a_bad_scene_is_refused_in_one_line_before_anything_is_written(tmp_path, capsys, argv, scene_file, words):
    if scene_file:
        (tmp_path / scene_file).write_text(SCENE_FILES[scene_file])
    out = tmp_path / "out"
    argv = [a.replace("{d}", str(tmp_path)) for a in argv]
    rc, _, err = _run(["simulate", "--duration-s", "0.5", *argv, "--out", str(out)], capsys)
    _refused(rc, err, *words)
    assert not out.exists()


def test_mujoco_missing_from_the_environment_says_how_to_install_it(tmp_path):
    out = tmp_path / "out"
    code = ("import sys; sys.modules['mujoco'] = None\n"
            "from sphere_mpc.cli import main\n"
            f"sys.exit(main(['simulate', '--plant', 'mujoco', '--scene', 'hardwood', '--out', {str(out)!r}]))")
    env = {**os.environ, "PYTHONPATH": SRC}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    err = proc.stderr.strip()
    _refused(proc.returncode, err, "needs MuJoCo", "pip install")
    assert not out.exists()


def test_a_users_scene_with_a_floor_and_an_obstacle_runs_ground_roll(tmp_path, capsys):
    """A floor with its own friction and rolling resistance and a crate 1.5 m from the start: the tool inserts
    the vehicle, places it on the floor, and the cage stays on the ground under 80 % of hover thrust."""
    scene = tmp_path / "yard.xml"
    scene.write_text('<mujoco><custom><numeric name="ground_friction" data="0.4"/>'
                     '<numeric name="rolling_resistance" data="0.05"/></custom><worldbody>'
                     '<geom name="ground" type="plane" size="20 20 0.1"/>'
                     '<geom name="crate" type="box" pos="0 -1.5 0.25" size="0.25 0.25 0.25"/>'
                     '</worldbody></mujoco>')
    rc, out, err = _run(["simulate", "--plant", "mujoco", "--scene", str(scene), "--scenario", "ground-roll",
                         "--angle-deg", "10", "--duration-s", "2", "--json"], capsys)
    assert rc == 0, err
    m = json.loads(out)
    assert m["scene"] == str(scene)
    # on the ground throughout (80 % of hover thrust: 20 % of the weight stays on the floor)
    assert m["contact_fraction"] > 0.95
    weight_n = 1.277 * 9.80665
    assert 0.1 * weight_n < m["max_contact_force_n"] < 10 * weight_n
    assert m["final_error_deg"] < 3.0


def test_mujoco_warnings_write_no_log_file_into_the_working_directory(tmp_path, capsys, monkeypatch):
    # MuJoCo's default warning handler appends to MUJOCO_LOG.TXT in the current directory; a NaN in a scene's XML
    # is such a warning (the scene is then refused in one line by our own range check)
    scene = tmp_path / "nan.xml"
    scene.write_text('<mujoco><custom><numeric name="rolling_resistance" data="nan"/></custom>'
                     '<worldbody><geom type="plane" size="1 1 1"/></worldbody></mujoco>')
    monkeypatch.chdir(tmp_path)
    rc, _, err = _run(["simulate", "--plant", "mujoco", "--scene", str(scene), "--duration-s", "0.1"], capsys)
    assert rc == 2 and "rolling_resistance" in err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
