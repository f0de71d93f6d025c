"""Scenes for the contact backend (``sim.mujoco_plant``): the world the caged vehicle flies, rolls and crashes in.

A scene is MJCF (MuJoCo's XML) without the vehicle: the tool inserts the vehicle itself (a free body with the
parameter set's mass and inertia, the cage sphere, the sites its rotors' wrench acts at and a touch sensor),
so a user's own file with walls, obstacles or terrain works as it is. Shipped scenes (:data:`SCENES`):

``air``       nothing: free flight (what the rigid backend simulates; the check that both agree);
``lawn``      a flat floor with grass's friction and rolling resistance (``params.contact``);
``hardwood``  a flat floor, wood's values;
``gravel``    a heightfield of seeded random bumps (``contact.gravel_bump_height_m`` on a
              ``gravel_cell_m`` grid), gravel's values;
``room``      a hardwood floor and four walls 3 m from the centre, 3 m high (collisions, ``wall-hit``).

MuJoCo resolves the cage's contacts without friction (normal forces only: the cage geom has priority and
``condim="1"``); Coulomb friction and rolling resistance are the project's, applied at the contact point
(``sim.mujoco_plant``), because MuJoCo's soft frictional contact lifts a lightly loaded sliding body off the
ground (measured: a 0.2 m sphere carrying 20 % of its weight, sliding at 1-1.6 m/s, touched the floor in 0-3 %
of its steps, every cone and integrator). A shipped scene carries its coefficients; a user's scene may too, as
``<custom><numeric name="ground_friction" data="mu"/>`` (contacts whose normal is within 45 deg of vertical),
``wall_friction`` (the rest) and ``rolling_resistance`` (F = c N); missing ones take ``params.contact``'s hardwood
and wall values and 0. Every scene runs at the plant's step (``timing.plant_rate_hz``); the integrator is RK4 in
free air and ``implicitfast`` where contact is possible (see :func:`integrator_for`).
"""

from __future__ import annotations

import copy
import ctypes
import functools
import glob
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..params import ContactParams

SCENES = ("air", "lawn", "hardwood", "gravel", "room")
SURFACES = ("lawn", "hardwood", "gravel")
#: the vehicle's names inside a scene (a user scene must not use them)
VEHICLE_BODY = "sphere_mpc_vehicle"
CAGE_GEOM = "sphere_mpc_cage"
TOUCH_SITE = "sphere_mpc_touch"
COM_SITE = "sphere_mpc_com"
TOUCH_SENSOR = "sphere_mpc_cage_touch"
ROLLING_NUMERIC = "rolling_resistance"
GROUND_FRICTION_NUMERIC = "ground_friction"
WALL_FRICTION_NUMERIC = "wall_friction"
ROOM_HALF_WIDTH_M = 3.0
ROOM_HEIGHT_M = 3.0
GRAVEL_HALF_SIZE_M = 30.0  # 60 m x 60 m: a 15 s run at 2-3 m/s stays on it from the centre
MAX_HFIELD_POINTS = 9_000_000  # ~36 MB of float32 per model copy (every run copies the model)


#: MuJoCo's warnings of this process (its default handler appends them to MUJOCO_LOG.TXT in the working
#: directory, a file nobody asked for; see :func:`mujoco_module`)
MUJOCO_WARNINGS: list[str] = []
_HOOKS: list = []  # keeps the ctypes callback alive


def libmujoco() -> ctypes.CDLL:
    """MuJoCo's C library (the one the Python bindings load, beside them in the package)."""
    import mujoco

    libs = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))
    if not libs:  # pragma: no cover (the wheels ship it beside the bindings)
        raise ConfigError("the contact backend cannot find MuJoCo's C library (libmujoco.so) in the mujoco package")
    return ctypes.CDLL(libs[0])


def _route_warnings() -> None:
    """Send MuJoCo's warnings to :data:`MUJOCO_WARNINGS` instead of a log file in the working directory (errors
    already raise Python exceptions in the bindings)."""
    if _HOOKS:
        return
    callback = ctypes.CFUNCTYPE(None, ctypes.c_char_p)(
        lambda msg: MUJOCO_WARNINGS.append(msg.decode(errors="replace") if msg else ""))
    _HOOKS.append(callback)
    ctypes.c_void_p.in_dll(libmujoco(), "mju_user_warning").value = ctypes.cast(callback, ctypes.c_void_p).value


def mujoco_module():
    """``import mujoco`` (its warnings routed to :data:`MUJOCO_WARNINGS`), or a one-line ConfigError saying how
    to get it."""
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover (mujoco is a declared dependency)
        raise ConfigError(f"the contact backend needs MuJoCo (pip install 'mujoco>=4.0.1,<4.1'): {exc}") from None
    _route_warnings()
    return mujoco


@dataclass(frozen=True)
class SceneInfo:
    """What the tool knows about a compiled scene (besides the MuJoCo model)."""

    name: str  # a shipped scene's name or the file's path
    surface: str  # lawn / hardwood / gravel / "" (air, or a user's scene)
    rolling_resistance: float  # dimensionless, F = c N
    ground_friction: float  # Coulomb, contacts with a normal within 45 deg of vertical
    wall_friction: float  # Coulomb, the other contacts
    contact_possible: bool  # any geom besides the cage


def _world_xml(name: str, c: ContactParams) -> str:
    """MJCF of a shipped scene (no vehicle)."""
    ts, dr = c.cage_time_constant_s, c.cage_damping_ratio
    floor_mat = '<texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1=".35 .5 .3" ' \
                'rgb2=".3 .45 .25"/><material name="grid" texture="grid" texrepeat="8 8"/>'

    def rr(crr: float, mu: float) -> str:
        return (f'<custom><numeric name="{ROLLING_NUMERIC}" data="{crr!r}"/>'
                f'<numeric name="{GROUND_FRICTION_NUMERIC}" data="{mu!r}"/>'
                f'<numeric name="{WALL_FRICTION_NUMERIC}" data="{c.wall_friction!r}"/></custom>')

    if name == "air":
        return "<mujoco model='air'><worldbody/></mujoco>"
    if name in ("lawn", "hardwood"):
        mu, crr = c.surface(name)
        return (f"<mujoco model='{name}'>{rr(crr, mu)}<asset>{floor_mat}</asset><worldbody>"
                f'<geom name="floor" type="plane" size="100 100 0.1" material="grid" '
                f'solref="{ts!r} {dr!r}"/></worldbody></mujoco>')
    if name == "gravel":
        mu, crr = c.surface(name)
        n = int(round(2 * GRAVEL_HALF_SIZE_M / c.gravel_cell_m)) + 1
        h = max(c.gravel_bump_height_m, 1e-6)
        return (f"<mujoco model='gravel'>{rr(crr, mu)}<asset>"
                f'<hfield name="gravel" nrow="{n}" ncol="{n}" '
                f'size="{GRAVEL_HALF_SIZE_M} {GRAVEL_HALF_SIZE_M} {h!r} 0.1"/>'
                f"</asset><worldbody>"
                f'<geom name="floor" type="hfield" hfield="gravel" '
                f'solref="{ts!r} {dr!r}" rgba=".55 .5 .45 1"/></worldbody></mujoco>')
    if name == "room":
        mu, crr = c.surface("hardwood")
        w, hgt, t = ROOM_HALF_WIDTH_M, ROOM_HEIGHT_M, 0.05
        walls = "".join(
            f'<geom name="wall_{tag}" type="box" pos="{px} {py} {hgt / 2}" size="{sx} {sy} {hgt / 2}" '
            f'solref="{ts!r} {dr!r}" rgba=".8 .8 .75 1"/>'
            for tag, px, py, sx, sy in (("east", w + t, 0, t, w + 2 * t), ("west", -w - t, 0, t, w + 2 * t),
                                         ("north", 0, w + t, w + 2 * t, t), ("south", 0, -w - t, w + 2 * t, t)))
        return (f"<mujoco model='room'>{rr(crr, mu)}<asset>{floor_mat}</asset><worldbody>"
                f'<geom name="floor" type="plane" size="{w + 1} {w + 1} 0.1" material="grid" '
                f'solref="{ts!r} {dr!r}"/>{walls}</worldbody></mujoco>')
    raise ConfigError(f"unknown scene '{name}' (known: {', '.join(SCENES)}, or an MJCF file *.xml)")


def integrator_for(contact_possible: bool) -> str:
    """RK4 in free air (it matches the rigid backend to round-off, tested); ``implicitfast`` where the cage
    can touch something: RK4 runs the contact solver four times per step, and contact dominates the error
    there anyway (the free-flight cost of implicitfast is stated in docs/paper-notes.md)."""
    return "RK4" if not contact_possible else "implicitfast"


def _first_non_finite(model, prefix: str = "model") -> str | None:
    """The first of the compiled model's numeric arrays holding a NaN or an infinity (MuJoCo compiles a NaN in
    a position or size without complaint, and the vehicle's state then diverges at the first contact)."""
    first = ("geom_pos", "geom_size", "geom_quat", "body_pos", "body_quat", "body_mass", "geom_friction",
             "geom_solref", "hfield_size", "hfield_data", "mesh_vert")  # what a scene's author writes
    for name in (*first, *dir(model)):
        if name.startswith("_"):
            continue
        try:
            v = getattr(model, name)
        except Exception:  # noqa: BLE001 (properties the bindings cannot build for this model)
            continue
        if isinstance(v, float) and not math.isfinite(v):
            return f"{prefix}.{name}"
        if isinstance(v, np.ndarray) and v.dtype.kind == "f" and v.size and not np.isfinite(v).all():
            return f"{prefix}.{name}"
    return None


def _gravel_heights(c: ContactParams, n: int) -> np.ndarray:
    """Normalised (0..1) elevations of the gravel heightfield: one uniform random height per grid point."""
    rng = np.random.default_rng(np.random.SeedSequence([c.gravel_seed, 0x6AA7E1]))
    return rng.uniform(0.0, 1.0, n * n).astype(np.float32)


def resolve_scene(scene: str | Path) -> str:
    """A scene argument as given on the command line -> a shipped name or an existing file's path (checked)."""
    s = str(scene)
    if s in SCENES:
        return s
    if not s.strip():
        raise ConfigError(f"empty scene name (known: {', '.join(SCENES)}, or an MJCF file *.xml)")
    if s.lower().endswith(".xml") or "/" in s or Path(s).suffix or Path(s).is_dir():
        p = Path(s)
        if p.is_dir():
            raise ConfigError(f"scene '{s}' is a directory, not an MJCF file")
        if p.exists() and not p.is_file():
            raise ConfigError(f"scene '{s}' is not a regular file")
        if not p.is_file():
            raise ConfigError(f"scene file '{s}' not found")
        return str(p.resolve())
    raise ConfigError(f"unknown scene '{s}' (known: {', '.join(SCENES)}, or an MJCF file *.xml)")


@functools.lru_cache(maxsize=16)
def _compiled(scene: str, contact: ContactParams, timestep_s: float, gravity_m_s2: float, mass_kg: float,
              inertia_kg_m2: tuple[float, float, float]):
    mujoco = mujoco_module()
    c = contact
    if scene in SCENES:
        spec = mujoco.MjSpec.from_string(_world_xml(scene, c))
    else:
        try:
            spec = mujoco.MjSpec.from_file(scene)
        except Exception as exc:  # MuJoCo raises ValueError with its own (multi-line) parser message
            msg = " ".join(str(exc).split())
            raise ConfigError(f"scene file '{scene}' is not valid MJCF: {msg[:300]}") from None
    for kind, items in (("body", spec.bodies), ("geom", spec.geoms), ("site", spec.sites)):
        for it in items:
            if it.name.startswith("sphere_mpc_"):
                raise ConfigError(f"scene '{scene}': {kind} name '{it.name}' is reserved for the vehicle")
    user_geoms = len(spec.geoms)
    body = spec.worldbody.add_body(name=VEHICLE_BODY, pos=[0.0, 0.0, 1.0])
    body.add_freejoint(name="sphere_mpc_free")
    body.mass = mass_kg
    body.inertia = list(inertia_kg_m2)
    body.ipos = [0.0, 0.0, 0.0]
    body.explicitinertial = True
    R, off = c.cage_radius_m, c.cage_center_offset_m
    # priority: the cage's contact parameters win over any scene geom's: frictionless (friction is applied
    # outside, see the module docstring) and the cage's softness (the cage deflects, not the floor)
    body.add_geom(name=CAGE_GEOM, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[R, 0, 0], pos=[0, 0, off],
                  condim=1, priority=1, solref=[c.cage_time_constant_s, c.cage_damping_ratio],
                  mass=0.0, density=0.0, rgba=[0.15, 0.15, 0.15, 0.35])
    body.add_site(name=COM_SITE, pos=[0, 0, 0], size=[0.01, 0, 0])
    # contact points sit on the cage's surface (half the penetration inside): a slightly larger sphere holds them
    body.add_site(name=TOUCH_SITE, type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=[0, 0, off], size=[R * 1.05 + 0.01, 0, 0],
                  rgba=[0, 0, 0, 0])
    for i, gear in enumerate(([0, 0, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1])):
        spec.add_actuator(name=f"sphere_mpc_wrench{i}", target=COM_SITE, trntype=mujoco.mjtTrn.mjTRN_SITE,
                          gear=gear, ctrllimited=False)
    spec.add_sensor(name=TOUCH_SENSOR, type=mujoco.mjtSensor.mjSENS_TOUCH, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname=TOUCH_SITE)
    # an accelerometer makes MuJoCo compute cfrc_ext (the contact wrench on the body) in every forward pass
    spec.add_sensor(name="sphere_mpc_accel", type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=COM_SITE)
    points = sum(int(h.nrow) * int(h.ncol) for h in spec.hfields)  # before compiling: it allocates them
    if points > MAX_HFIELD_POINTS:
        raise ConfigError(f"scene '{scene}': heightfields of {points:,} points, more than {MAX_HFIELD_POINTS:,} "
                          "(a 5 cm grid over 150 m x 150 m); use a coarser grid")
    contact_possible = user_geoms > 0
    # the scene's own flags and overrides go: the contact model, gravity and the integrator are the tool's
    spec.option.disableflags = 0
    spec.option.enableflags = 0
    spec.option.timestep = timestep_s
    spec.option.gravity = [0.0, 0.0, -gravity_m_s2]
    spec.option.integrator = getattr(mujoco.mjtIntegrator, "mjINT_" + integrator_for(contact_possible).upper())
    spec.option.density = 0.0  # drag is the project's own model (model.plant.actuation)
    spec.option.viscosity = 0.0
    try:
        model = spec.compile()
    except Exception as exc:
        msg = " ".join(str(exc).split())
        raise ConfigError(f"scene '{scene}' does not compile with the vehicle: {msg[:300]}") from None
    if model.nhfielddata > MAX_HFIELD_POINTS:
        raise ConfigError(f"scene '{scene}': heightfields of {model.nhfielddata:,} points, more than "
                          f"{MAX_HFIELD_POINTS:,} (a 5 cm grid over 150 m x 150 m); use a coarser grid")
    if scene == "gravel":
        hid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_HFIELD, "gravel")
        n = int(model.hfield_nrow[hid])
        model.hfield_data[:] = _gravel_heights(c, n)
    surface = scene if scene in SURFACES else ("hardwood" if scene == "room" else "")

    def numeric(name: str, default: float, hi: float) -> float:
        nid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
        if nid < 0:
            return default
        v = float(model.numeric_data[model.numeric_adr[nid]])
        if not (math.isfinite(v) and 0.0 <= v <= hi):
            raise ConfigError(f"scene '{scene}': numeric '{name}' must be in [0, {hi:g}], got {v}")
        return v

    info = SceneInfo(name=scene, surface=surface, rolling_resistance=numeric(ROLLING_NUMERIC, 0.0, 1.0),
                     ground_friction=numeric(GROUND_FRICTION_NUMERIC, c.hardwood_friction, 5.0),
                     wall_friction=numeric(WALL_FRICTION_NUMERIC, c.wall_friction, 5.0),
                     contact_possible=contact_possible)
    bad = _first_non_finite(model) or _first_non_finite(model.opt, "model.opt")  # after the named numerics
    if bad is not None:
        raise ConfigError(f"scene '{scene}': non-finite value (NaN or inf) in {bad}")
    return model, info


def build_scene(scene: str | Path, contact: ContactParams, *, timestep_s: float, gravity_m_s2: float,
                mass_kg: float, inertia_kg_m2: tuple[float, float, float]):
    """``(model, SceneInfo)``: the scene with the vehicle inserted, a private copy of a per-process cache (a
    backend may change its copy); ConfigError in one line for an unknown name, a missing or malformed file."""
    key = resolve_scene(scene)
    model, info = _compiled(key, contact, float(timestep_s), float(gravity_m_s2), float(mass_kg),
                            tuple(float(v) for v in inertia_kg_m2))
    return copy.copy(model), info


def check_scene(scene: str | Path, contact: ContactParams | None = None) -> SceneInfo:
    """Validate a scene argument (name or file) by compiling it; returns its SceneInfo."""
    from ..params import Params

    p = Params()
    c = contact or p.contact
    return build_scene(scene, c, timestep_s=1.0 / p.timing.plant_rate_hz, gravity_m_s2=p.vehicle.gravity_m_s2,
                       mass_kg=p.vehicle.mass_kg, inertia_kg_m2=p.vehicle.inertia_kg_m2)[1]
