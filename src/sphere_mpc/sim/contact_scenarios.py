"""Where the contact kinds (``ground-roll``, ``wall-hit``) start the vehicle in a scene, and the thrust they fly.

Placement asks the scene itself (MuJoCo ray casts from the scene's origin), so a user's MJCF scene works as
long as it has a floor under the origin (ground-roll) or a wall within reach of it (wall-hit); otherwise one
clear ConfigError.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..control.base import Command
from ..control.pid import tilt_compensate
from ..errors import ConfigError
from ..model import plant as pm
from ..model import state as st
from ..params import Params
from .scenarios import CONTACT_KINDS, Scenario

#: wall-hit: the cage reaches the wall this long after the start (room to settle level first)
WALL_LEAD_S = 1.0
RUN_UP_STEP_M = 0.02  # samples of the run-up's path (the cage is 0.4 m across)
RUN_UP_CLEARANCE_M = 0.03  # the path keeps this far from everything but the target wall
MIN_RUN_UP_M = 0.05
_RAY_FROM_M = 50.0  # ground-roll: look for the floor from this high above the origin
_GAP_M = 1e-4  # start with the cage this far above the floor (no initial penetration)


def check_contact_kind(scenario: Scenario, backend) -> None:
    """A contact kind needs the contact backend: one line otherwise."""
    if scenario.kind in CONTACT_KINDS and not getattr(backend, "touches_scene", False):  # None: the rigid default
        raise ConfigError(f"scenario '{scenario.kind}' needs the contact backend (--plant mujoco --scene ...)")


def check_start(params: Params, scenario: Scenario, backend) -> None:
    """Refuse, before a command writes anything, a run that would fail at its start: a contact kind off the
    contact backend, a scene that does not compile (MuJoCo missing, bad MJCF, reserved names, numerics out of
    range) or has no place to start ``scenario`` (no floor, no wall). Uses a throwaway copy of the backend
    (``backend`` itself stays unbound: one backend object serves one run)."""
    check_contact_kind(scenario, backend)
    if not getattr(backend, "touches_scene", False):
        return
    probe = type(backend)(backend.scene, backend.contact, plant_rate_hz=backend.plant_rate_hz)
    probe.bind(pm.pack_params(params, mass_scale=scenario.mass_scale, drag_scale=scenario.drag_scale))
    place(probe, pm.initial_state(params, z_m=scenario.z_ref_m), scenario)


def place(backend, x: np.ndarray, scenario: Scenario) -> None:
    """Move the initial state ``x`` (level at ``z_ref_m``) to where ``scenario`` starts in the backend's scene."""
    check_contact_kind(scenario, backend)
    if scenario.kind == "ground-roll":
        c = backend.contact
        R, off = c.cage_radius_m, c.cage_center_offset_m
        down = backend.ray_m([0.0, 0.0, _RAY_FROM_M], [0.0, 0.0, -1.0])
        if not math.isfinite(down):
            raise ConfigError(f"scene '{backend.scene}' has no floor under its origin: "
                              "scenario 'ground-roll' needs one")
        floor_z = _RAY_FROM_M - down
        # the cage's lowest point touches the floor; the cage centre is `off` above the centre of mass
        x[st.X_POS:st.X_POS + 3] = (0.0, 0.0, floor_z + R - off + _GAP_M)
        x[st.X_VEL:st.X_VEL + 3] = 0.0
        # any relief under the cage (gravel): lift it until clear
        for _ in range(100):
            clear = backend.ray_m([0.0, 0.0, x[st.X_Z] + off], [0.0, 0.0, -1.0])
            if clear >= R:
                break
            x[st.X_Z] += R - clear + _GAP_M
    elif scenario.kind == "wall-hit":
        _place_at_wall(backend, x, scenario)
    # every kind: the cage must not start inside the scene's geometry
    what = backend.overlap(x) if backend.touches_scene else None
    if what is not None:
        p = x[st.X_POS:st.X_POS + 3]
        raise ConfigError(f"scene '{backend.scene}': the vehicle's start at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m "
                          f"overlaps '{what}': move the scene's geometry away from the start")


def launch_speed_m_s(P: np.ndarray, impact_speed_m_s: float, run_up_m: float) -> float:
    """The speed to start level flight at so that, slowed by the drag model alone (still air), the vehicle
    arrives ``run_up_m`` later at ``impact_speed_m_s``: m v dv/dx = -(k1 v + k2 v^2) gives
    ``v(x) = (v0 + k1/k2) exp(-k2 x / m) - k1/k2``."""
    m, k1, k2 = P[pm.P_MASS], P[pm.P_DRAG_LIN], P[pm.P_DRAG_QUAD]
    if k2 <= 0.0:
        return impact_speed_m_s + k1 * run_up_m / m
    return (impact_speed_m_s + k1 / k2) * math.exp(k2 * run_up_m / m) - k1 / k2


def _place_at_wall(backend, x: np.ndarray, scenario: Scenario) -> None:
    """wall-hit: find the wall along the commanded axis's direction (roll: +y, pitch and yaw: +x) from the
    scene's origin at ``z_ref_m``, aim at the point straight ahead on it at ``wall_angle_deg`` from its normal,
    and start WALL_LEAD_S of run-up before it (shorter where the scene leaves less room: said in one line if too
    little) at the launch speed that arrives at ``speed_m_s``."""
    c = backend.contact
    R, off = c.cage_radius_m, c.cage_center_offset_m
    base = np.array([0.0, 1.0, 0.0]) if scenario.axis == "roll" else np.array([1.0, 0.0, 0.0])
    centre = np.array([0.0, 0.0, scenario.z_ref_m + off])
    dist, normal, gid = backend.ray(centre, base)
    where = f"from the scene's origin at {scenario.z_ref_m:g} m along {'+y' if scenario.axis == 'roll' else '+x'}"
    if not math.isfinite(dist):
        raise ConfigError(f"scene '{backend.scene}' has no wall {where}: scenario 'wall-hit' needs one "
                          "(the room scene has four)")
    if abs(normal[2]) > 0.5:  # steeper than 60 deg only: a ramp or a floor ahead is not a wall
        tilt = math.degrees(math.acos(min(abs(normal[2]), 1.0)))
        raise ConfigError(f"scene '{backend.scene}': the surface {where} is not a wall (inclined {tilt:.0f} deg; "
                          "a wall is steeper than 60 deg)")
    n = np.array([normal[0], normal[1], 0.0])
    n /= np.linalg.norm(n)
    if n @ base > 0:
        n = -n
    hit_centre = centre + base * dist + n * R  # the cage touching the wall straight ahead
    a = math.radians(scenario.wall_angle_deg)
    inward = -n
    d = np.array([inward[0] * math.cos(a) - inward[1] * math.sin(a), inward[0] * math.sin(a) + inward[1] * math.cos(a),
                  0.0])
    # the run-up: sample the cage's path back from the aim point; it must keep RUN_UP_CLEARANCE_M from everything
    # but the target wall (a swept sphere, not a line: posts beside the path and low obstacles count)
    run_up = scenario.speed_m_s * WALL_LEAD_S
    s_m = np.arange(RUN_UP_STEP_M, run_up + RUN_UP_STEP_M / 2, RUN_UP_STEP_M)
    s_m = np.append(s_m[s_m < run_up], run_up)
    com = [hit_centre - d * s - np.array([0.0, 0.0, off]) for s in s_m]
    q = np.array([1.0, 0.0, 0.0, 0.0])
    blocked = backend.first_blocked(com, q, clearance_m=RUN_UP_CLEARANCE_M, ignore_geom=gid)
    if blocked is not None:
        k, what = blocked
        run_up = float(s_m[k - 1]) if k > 0 else 0.0
        if run_up < MIN_RUN_UP_M:
            raise ConfigError(f"scene '{backend.scene}': no room for a wall-hit run-up at {scenario.wall_angle_deg:g} "
                              f"deg: '{what}' stands within {s_m[k]:.2f} m of the aim point on the wall")
    start = hit_centre - d * run_up
    x[st.X_POS:st.X_POS + 3] = (start[0], start[1], scenario.z_ref_m)
    x[st.X_VEL:st.X_VEL + 3] = d * launch_speed_m_s(backend.P, scenario.speed_m_s, run_up)


def ground_reference(scenario: Scenario, rest_z_m: float) -> Scenario:
    """``ground-roll``: the altitude reference at the cage's rest height (the outer controllers' altitude channel
    at equilibrium while the thrust share is commanded; a reference 1 m above the floor would have them plan full
    thrust, which a model-based controller's rotor limits turn into no torque authority, and an offset-free
    observer into a runaway thrust disturbance). Other kinds unchanged."""
    if scenario.kind != "ground-roll":
        return scenario
    return replace(scenario, z_ref_m=float(rest_z_m))


def commanded_thrust(params: Params, scenario: Scenario, command: Command, euler_rad) -> Command:
    """The command with the scenario's thrust share (tilt-compensated at the measured attitude) instead of the
    altitude hold's, where the scenario sets one."""
    f = scenario.effective_thrust_fraction
    if f is None:
        return command
    thrust = tilt_compensate(params, f * params.vehicle.hover_thrust_n, float(euler_rad[0]), float(euler_rad[1]))
    return command._replace(thrust_n=thrust)
