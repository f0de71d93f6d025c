"""ground-roll's altitude reference: the cage's rest height, so that the outer controllers' altitude channel is at
equilibrium while the thrust share is commanded (a reference 1 m above the floor made the offset-free MPC's
observer run away and turn the cage over, found by the section V contact-torque study)."""

from __future__ import annotations

import numpy as np

from sphere_mpc.control.registry import make_controller
from sphere_mpc.params import Params
from sphere_mpc.sim import Scenario, simulate
from sphere_mpc.sim.backends import make_plant_backend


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
