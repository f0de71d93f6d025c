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
_RAY_FROM_M = 50.0  # ground-roll: look for the floor from this high above the origin
_GAP_M = 1e-4  # start with the cage this far above the floor (no initial penetration)


def check_contact_kind(scenario: Scenario, backend) -> None:
    """A contact kind needs the contact backend: one line otherwise."""
    if scenario.kind in CONTACT_KINDS and getattr(backend, "name", "rigid") != "mujoco":
        raise ConfigError(f"scenario '{scenario.kind}' needs the contact backend (--plant mujoco --scene ...)")


def check_start(params: Params, scenario: Scenario, backend) -> None:
    """Refuse, before a command writes anything, a run that would fail at its start: a contact kind off the
    contact backend, a scene that does not compile (MuJoCo missing, bad MJCF, reserved names, numerics out of
    range) or has no place to start ``scenario`` (no floor, no wall). Uses a throwaway copy of the backend
    (``backend`` itself stays unbound: one backend object serves one run)."""
    check_contact_kind(scenario, backend)
    if getattr(backend, "name", "rigid") != "mujoco":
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
        R, off = backend.contact.cage_radius_m, backend.contact.cage_center_offset_m
        ang = math.radians(scenario.wall_angle_deg)
        base = (0.0, 1.0) if scenario.axis == "roll" else (1.0, 0.0)
        d = np.array([base[0] * math.cos(ang) - base[1] * math.sin(ang),
                      base[0] * math.sin(ang) + base[1] * math.cos(ang), 0.0])
        centre = np.array([0.0, 0.0, scenario.z_ref_m + off])
        dist = backend.ray_m(centre, d)
        if not math.isfinite(dist):
            raise ConfigError(f"scene '{backend.scene}' has no wall in the approach direction from its origin "
                              f"at {scenario.z_ref_m:g} m: scenario 'wall-hit' needs one (the room scene has four)")
        if dist - R < 0:
            raise ConfigError(f"scene '{backend.scene}': the cage does not fit between the origin and the wall")
        # start WALL_LEAD_S of flight before the wall: ahead of the origin, or behind it (as far as there is room)
        shift = dist - R - scenario.speed_m_s * WALL_LEAD_S
        if shift < 0:
            behind = backend.ray_m(centre, -d)
            shift = max(shift, -(behind - R - 0.05)) if math.isfinite(behind) else shift
        start = centre + d * shift
        x[st.X_POS:st.X_POS + 3] = (start[0], start[1], scenario.z_ref_m)
        x[st.X_VEL:st.X_VEL + 3] = d * scenario.speed_m_s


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
