"""The contact backend: MuJoCo integrates the caged vehicle's rigid body and its contacts (``--plant mujoco``).

MuJoCo knows rigid bodies and contacts; it does not know the rotors, the ESC, the battery or the project's drag.
Those stay ``model.plant.actuation`` (shared with every backend). One plant step of ``dt``:

1. the actuator and battery states (rotor speeds, state of charge, RC voltage) take the same classical RK4 step
   as in the rigid backend (their derivatives do not depend on the rigid body), and the wrench of each RK4
   stage is averaged with RK4's weights: the rotors' thrust and torques over the step, not at its start (the
   rigid-body-dependent terms, drag and gyroscopic torque, are evaluated at the step's start and held);
2. that wrench goes to MuJoCo as a body-frame force along +z and three body-frame torques (site actuators,
   which turn with the body inside MuJoCo's integrator) and the world-frame force (drag, external pushes) plus
   the cage's Coulomb friction and rolling resistance (:func:`contact_forces`: MuJoCo's own contacts are
   frictionless, see ``sim.scenes``) as ``xfrc_applied``;
3. ``mj_step``; the rigid part of the state is copied back (MuJoCo's free joint: position and world
   velocity of the centre of mass, quaternion body->world [w, x, y, z], body-frame angular velocity: the same
   layout as ``model.state``).

The step is a numba ``cfunc`` (``sim.native`` contract) that calls MuJoCo's C ``mj_step`` by address, so the
flight-controller loop stays compiled and cached and the per-step cost is MuJoCo's own. Each backend owns its
``MjModel`` copy and ``MjData`` (MuJoCo's warm start lives in ``MjData``: runs are bit-identical only when it is
kept, so the data is never rebuilt mid-run).
"""

from __future__ import annotations

import ctypes
import math

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from ..errors import ConfigError
from ..model import plant as pm
from ..model import state as st
from ..model.plant import N_STATE, X_QUAT, X_ROTOR, X_SOC, actuation, battery_terminal, rotor_speed_from_duty
from ..params import ContactParams
from .native import NATIVE_STEP_SIGNATURE
from .plant_base import PlantBackend, PlantKind
from .scenes import CAGE_GEOM, TOUCH_SENSOR, VEHICLE_BODY, build_scene, libmujoco, mujoco_module

# ---- the step's context: int64 array of addresses --------------------------------------------------------------
CX_MJ_STEP, CX_MODEL, CX_DATA, CX_QPOS, CX_QVEL, CX_CTRL, CX_XFRC, CX_TOUCH, CX_FLOATS, CX_CFRC = range(10)
CX_LEN = 10
# ---- float64 block: settings, run figures, scratch -------------------------------------------------------------
FL_RADIUS, FL_ROLL_RES, FL_DEADBAND = 0, 1, 2
FL_STEPS, FL_CONTACT_STEPS, FL_MAX_FORCE, FL_LAST_FORCE = 3, 4, 5, 6
FL_OFFSET, FL_MU_GROUND, FL_MU_WALL, FL_STICK_GAIN = 7, 8, 9, 10
FL_IMPACT_STEP, FL_IMPACT_SPEED = 11, 12  # the first touch after a free step: step number (-1: none), speed m/s
FL_SCRATCH = 14
FL_LEN = FL_SCRATCH + 5 * N_STATE + 3 * pm.W_LEN + 4


def _address_as_pointer(dtype):
    """An intrinsic turning an int64 address into a ``dtype*`` (for ``numba.carray``)."""

    @intrinsic
    def cast(typingctx, addr):
        if not isinstance(addr, types.Integer):
            return None
        sig = types.CPointer(dtype)(addr)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(types.CPointer(dtype)))

        return sig, codegen

    return cast


_f64_ptr = _address_as_pointer(types.float64)
_i64_ptr = _address_as_pointer(types.int64)


@intrinsic
def _call_mj_step(typingctx, fn_addr, m_addr, d_addr):
    """``mj_step(m, d)`` through its address (``void mj_step(const mjModel*, mjData*)``)."""
    if not all(isinstance(a, types.Integer) for a in (fn_addr, m_addr, d_addr)):
        return None
    sig = types.void(fn_addr, m_addr, d_addr)

    def codegen(context, builder, signature, args):
        vp = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [vp, vp])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(fn, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp)])
        return context.get_dummy_value()

    return sig, codegen


@numba.njit(cache=True, fastmath=True, error_model="numpy")
def actuator_step_and_wrench(P, x, w_ss, i_bat, f_ext, tau_ext, wind, dt, scratch, wavg):
    """RK4 step of the actuator and battery states ``x[X_ROTOR:]`` (the rigid part held) in place, and the
    RK4-weighted mean of the four stages' wrenches (``W_*`` layout) into ``wavg``. ``scratch`` >= 5 N_STATE +
    W_LEN."""
    xt = scratch[0:N_STATE]
    k1 = scratch[N_STATE:2 * N_STATE]
    k2 = scratch[2 * N_STATE:3 * N_STATE]
    k3 = scratch[3 * N_STATE:4 * N_STATE]
    k4 = scratch[4 * N_STATE:5 * N_STATE]
    wr = scratch[5 * N_STATE:5 * N_STATE + pm.W_LEN]
    for i in range(N_STATE):
        xt[i] = x[i]
    actuation(P, xt, w_ss, f_ext, tau_ext, wind, i_bat, wr, k1)
    for j in range(pm.W_LEN):
        wavg[j] = wr[j] / 6.0
    for i in range(X_ROTOR, N_STATE):
        xt[i] = x[i] + 0.5 * dt * k1[i]
    actuation(P, xt, w_ss, f_ext, tau_ext, wind, i_bat, wr, k2)
    for j in range(pm.W_LEN):
        wavg[j] += wr[j] / 3.0
    for i in range(X_ROTOR, N_STATE):
        xt[i] = x[i] + 0.5 * dt * k2[i]
    actuation(P, xt, w_ss, f_ext, tau_ext, wind, i_bat, wr, k3)
    for j in range(pm.W_LEN):
        wavg[j] += wr[j] / 3.0
    for i in range(X_ROTOR, N_STATE):
        xt[i] = x[i] + dt * k3[i]
    actuation(P, xt, w_ss, f_ext, tau_ext, wind, i_bat, wr, k4)
    for j in range(pm.W_LEN):
        wavg[j] += wr[j] / 6.0
    for i in range(X_ROTOR, N_STATE):
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    for i in range(4):
        x[X_ROTOR + i] = min(max(x[X_ROTOR + i], P[pm.P_WMIN]), P[pm.P_WMAX])


@numba.njit(cache=True, fastmath=True, error_model="numpy")
def contact_forces(fl, x, cfrc, xfrc):
    """Coulomb friction and rolling resistance on the cage, into ``xfrc`` (world force at the centre of mass,
    world torque), from the normal contact force of MuJoCo's last forward pass.

    MuJoCo's ``cfrc_ext`` holds the contact wrench plus the ``xfrc_applied`` of that pass (still in ``xfrc``):
    their difference is the net normal force ``N n`` (frictionless contacts, all through the cage centre). The
    contact point is ``R`` from the cage centre against ``n``; the friction force opposes the slip velocity there,
    ``min(mu N, k |v_slip|)``: Coulomb when sliding, and a stick phase as stiff as an explicit step holds stably
    (``k`` = half the gain that stops the slip in one step, ``FL_STICK_GAIN``). Rolling resistance ``c N R``
    opposes the cage's rolling (its angular velocity perpendicular to ``n``), fading in below the dead band.
    Ground (``n`` within 45 deg of vertical) takes the ground's friction and rolling resistance, the rest the
    wall's friction.
    """
    fx = cfrc[3] - xfrc[0]
    fy = cfrc[4] - xfrc[1]
    fz = cfrc[5] - xfrc[2]
    for i in range(6):
        xfrc[i] = 0.0
    n_force = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not n_force > 1e-9:
        return
    nx, ny, nz = fx / n_force, fy / n_force, fz / n_force
    qw, qx, qy, qz = x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3]
    p, q, r = x[10], x[11], x[12]
    # body rates in the world frame (R w)
    wx = (1 - 2 * (qy * qy + qz * qz)) * p + 2 * (qx * qy - qw * qz) * q + 2 * (qx * qz + qw * qy) * r
    wy = 2 * (qx * qy + qw * qz) * p + (1 - 2 * (qx * qx + qz * qz)) * q + 2 * (qy * qz - qw * qx) * r
    wz = 2 * (qx * qz - qw * qy) * p + 2 * (qy * qz + qw * qx) * q + (1 - 2 * (qx * qx + qy * qy)) * r
    # contact point relative to the centre of mass: cage centre (offset along body z) minus R n
    off, rad = fl[FL_OFFSET], fl[FL_RADIUS]
    rx = off * 2 * (qx * qz + qw * qy) - rad * nx
    ry = off * 2 * (qy * qz - qw * qx) - rad * ny
    rz = off * (1 - 2 * (qx * qx + qy * qy)) - rad * nz
    vx = x[3] + wy * rz - wz * ry
    vy = x[4] + wz * rx - wx * rz
    vz = x[5] + wx * ry - wy * rx
    vn = vx * nx + vy * ny + vz * nz
    tx, ty, tz = vx - vn * nx, vy - vn * ny, vz - vn * nz
    slip = math.sqrt(tx * tx + ty * ty + tz * tz)
    ground = nz >= 0.7071067811865476
    mu = fl[FL_MU_GROUND] if ground else fl[FL_MU_WALL]
    if slip > 0.0:
        f = min(mu * n_force, fl[FL_STICK_GAIN] * slip) / slip
        ffx, ffy, ffz = -f * tx, -f * ty, -f * tz
        xfrc[0] = ffx
        xfrc[1] = ffy
        xfrc[2] = ffz
        xfrc[3] = ry * ffz - rz * ffy
        xfrc[4] = rz * ffx - rx * ffz
        xfrc[5] = rx * ffy - ry * ffx
    if ground and fl[FL_ROLL_RES] > 0.0:
        wn = wx * nx + wy * ny + wz * nz
        ox, oy, oz = wx - wn * nx, wy - wn * ny, wz - wn * nz
        roll = math.sqrt(ox * ox + oy * oy + oz * oz)
        if roll > 0.0:
            m = fl[FL_ROLL_RES] * n_force * rad * min(roll / fl[FL_DEADBAND], 1.0) / roll
            xfrc[3] -= m * ox
            xfrc[4] -= m * oy
            xfrc[5] -= m * oz


@numba.cfunc(NATIVE_STEP_SIGNATURE, cache=True, error_model="numpy")
def mujoco_plant_step(P_, n_p, x_, duty_, f_ext_, tau_ext_, wind_, dt, ctx):  # pragma: no cover (compiled)
    c = numba.carray(_i64_ptr(ctx), (CX_LEN,))
    P = numba.carray(P_, (n_p,))
    x = numba.carray(x_, (N_STATE,))
    duty = numba.carray(duty_, (4,))
    fl = numba.carray(_f64_ptr(c[CX_FLOATS]), (FL_LEN,))
    qpos = numba.carray(_f64_ptr(c[CX_QPOS]), (7,))
    qvel = numba.carray(_f64_ptr(c[CX_QVEL]), (6,))
    ctrl = numba.carray(_f64_ptr(c[CX_CTRL]), (4,))
    xfrc = numba.carray(_f64_ptr(c[CX_XFRC]), (6,))
    scratch = fl[FL_SCRATCH:FL_SCRATCH + 5 * N_STATE + pm.W_LEN]
    wavg = fl[FL_SCRATCH + 5 * N_STATE + pm.W_LEN:FL_SCRATCH + 5 * N_STATE + 2 * pm.W_LEN]
    w_ss = fl[FL_SCRATCH + 5 * N_STATE + 3 * pm.W_LEN:FL_SCRATCH + 5 * N_STATE + 3 * pm.W_LEN + 4]
    v_bat, i_bat = battery_terminal(P, x)
    for i in range(4):
        w_ss[i] = rotor_speed_from_duty(P, duty[i], v_bat)
    # the rigid part enters MuJoCo as the loop left it (a collision event may have changed the body rates)
    for i in range(3):
        qpos[i] = x[i]
        qvel[i] = x[3 + i]
        qvel[3 + i] = x[10 + i]
    for i in range(4):
        qpos[3 + i] = x[X_QUAT + i]
    v0x, v0y, v0z = x[3], x[4], x[5]
    actuator_step_and_wrench(P, x, w_ss, i_bat, numba.carray(f_ext_, (3,)), numba.carray(tau_ext_, (3,)),
                             numba.carray(wind_, (3,)), dt, scratch, wavg)
    d = P[pm.P_ARM]
    f1, f2, f3, f4 = wavg[pm.W_THRUST], wavg[pm.W_THRUST + 1], wavg[pm.W_THRUST + 2], wavg[pm.W_THRUST + 3]
    ctrl[0] = f1 + f2 + f3 + f4
    ctrl[1] = d * (f3 - f1) + wavg[pm.W_TORQUE]
    ctrl[2] = d * (f4 - f2) + wavg[pm.W_TORQUE + 1]
    ctrl[3] = wavg[pm.W_TORQUE + 2]
    cfrc = numba.carray(_f64_ptr(c[CX_CFRC]), (6,))
    contact_forces(fl, x, cfrc, xfrc)
    for i in range(3):
        xfrc[i] += wavg[pm.W_FORCE + i]
    _call_mj_step(c[CX_MJ_STEP], c[CX_MODEL], c[CX_DATA])
    for i in range(3):
        x[i] = qpos[i]
        x[3 + i] = qvel[i]
        x[10 + i] = qvel[3 + i]
    for i in range(4):
        x[X_QUAT + i] = qpos[3 + i]
    # the touch sensor holds the normal force of the contacts at the step's start (MuJoCo's forward pass)
    touch = numba.carray(_f64_ptr(c[CX_TOUCH]), (1,))[0]
    if touch > 0.0 and fl[FL_LAST_FORCE] <= 0.0 and fl[FL_IMPACT_STEP] < 0.0 and fl[FL_STEPS] > 0.0:
        # the forward pass saw the state at this step's start: the speed it arrived with
        fl[FL_IMPACT_STEP] = fl[FL_STEPS]
        fl[FL_IMPACT_SPEED] = math.sqrt(v0x * v0x + v0y * v0y + v0z * v0z)
    fl[FL_LAST_FORCE] = touch
    fl[FL_STEPS] += 1.0
    if touch > 0.0:
        fl[FL_CONTACT_STEPS] += 1.0
        if touch > fl[FL_MAX_FORCE]:
            fl[FL_MAX_FORCE] = touch
    if x[X_SOC] < 0.0:
        x[X_SOC] = 0.0


class MujocoBody(PlantBackend):
    """The caged vehicle on MuJoCo, in ``scene`` (``sim.scenes``: a shipped name or an MJCF file).

    ``contact`` defaults to the bound parameter set's (``Params.contact``) when the backend is made by
    :meth:`for_params`; the plant rate and gravity come from the packed parameters at :meth:`bind`.
    """

    name = "mujoco"
    kind = PlantKind.NATIVE
    touches_scene = True

    def __init__(self, scene: str = "air", contact: ContactParams | None = None, *, plant_rate_hz: int = 1000):
        self.scene = scene
        self.contact = contact or ContactParams()
        self.plant_rate_hz = int(plant_rate_hz)
        self.model = None
        self.data = None
        self.info = None

    def bind(self, P: np.ndarray) -> None:
        super().bind(P)
        mujoco = mujoco_module()
        self.model, self.info = build_scene(
            self.scene, self.contact, timestep_s=1.0 / self.plant_rate_hz, gravity_m_s2=float(P[pm.P_G]),
            mass_kg=float(P[pm.P_MASS]), inertia_kg_m2=(float(P[pm.P_JX]), float(P[pm.P_JY]), float(P[pm.P_JZ])))
        m = self.model
        self.data = mujoco.MjData(m)
        d = self.data
        mujoco.mj_forward(m, d)  # geom poses for ray casts (placement) before the first reset
        self.body_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, VEHICLE_BODY)
        jnt = int(m.body_jntadr[self.body_id])
        self._qadr, self._vadr = int(m.jnt_qposadr[jnt]), int(m.jnt_dofadr[jnt])
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, TOUCH_SENSOR)
        self._sadr = int(m.sensor_adr[sid])
        self._act0 = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "sphere_mpc_wrench0"))
        self.floats = np.zeros(FL_LEN)
        self.floats[FL_RADIUS] = self.contact.cage_radius_m
        self.floats[FL_ROLL_RES] = self.info.rolling_resistance
        self.floats[FL_DEADBAND] = self.contact.rolling_rate_deadband_rad_s
        self.floats[FL_OFFSET] = self.contact.cage_center_offset_m
        self.floats[FL_MU_GROUND] = self.info.ground_friction
        self.floats[FL_MU_WALL] = self.info.wall_friction
        # stick phase: half the viscous gain that stops the contact point's slip in one step; the mobility of
        # the contact point bounded above by 1/m + l^2 / J_min, l its farthest reach from the centre of mass
        reach = self.contact.cage_radius_m + abs(self.contact.cage_center_offset_m)
        mobility = 1.0 / P[pm.P_MASS] + reach * reach / min(P[pm.P_JX], P[pm.P_JY], P[pm.P_JZ])
        self.floats[FL_STICK_GAIN] = 0.5 / (mobility / self.plant_rate_hz)
        self._lib = libmujoco()
        step_addr = ctypes.cast(self._lib.mj_step, ctypes.c_void_p).value
        self.ctx = np.zeros(CX_LEN, dtype=np.int64)
        self.ctx[CX_MJ_STEP] = step_addr
        self.ctx[CX_MODEL] = m._address
        self.ctx[CX_DATA] = d._address
        self.ctx[CX_QPOS] = d.qpos.ctypes.data + 8 * self._qadr
        self.ctx[CX_QVEL] = d.qvel.ctypes.data + 8 * self._vadr
        self.ctx[CX_CTRL] = d.ctrl.ctypes.data + 8 * self._act0
        self.ctx[CX_XFRC] = d.xfrc_applied.ctypes.data + 8 * 6 * self.body_id
        self.ctx[CX_TOUCH] = d.sensordata.ctypes.data + 8 * self._sadr
        self.ctx[CX_FLOATS] = self.floats.ctypes.data
        self.ctx[CX_CFRC] = d.cfrc_ext.ctypes.data + 8 * 6 * self.body_id

    def reset(self, x: np.ndarray) -> None:
        mujoco = mujoco_module()
        d = self.data
        mujoco.mj_resetData(self.model, d)
        self.load_rigid_state(x)
        mujoco.mj_forward(self.model, d)
        self.floats[FL_LAST_FORCE] = float(d.sensordata[self._sadr])
        self.floats[FL_STEPS:FL_LAST_FORCE] = 0.0
        self.floats[FL_IMPACT_STEP], self.floats[FL_IMPACT_SPEED] = -1.0, math.nan

    def load_rigid_state(self, x: np.ndarray) -> None:
        d, qa, va = self.data, self._qadr, self._vadr
        d.qpos[qa:qa + 3] = x[0:3]
        d.qpos[qa + 3:qa + 7] = x[X_QUAT:X_QUAT + 4]
        d.qvel[va:va + 3] = x[3:6]
        d.qvel[va + 3:va + 6] = x[10:13]

    def native_step(self) -> tuple[int, int]:
        if self.data is None:
            raise ConfigError("plant backend 'mujoco': bind() must come before native_step()")
        return int(mujoco_plant_step.address), int(self.ctx.ctypes.data)

    # ---- what the scene offers ------------------------------------------------------------------------------
    def ray(self, origin, direction) -> tuple[float, np.ndarray, int]:
        """``(distance m, surface normal, geom id)`` from ``origin`` along unit ``direction`` to the nearest
        static scene geom (the vehicle and anything that moves are looked through), or ``(inf, 0, -1)``."""
        mujoco = mujoco_module()
        m = self.model
        o, dvec = np.asarray(origin, float).copy(), np.asarray(direction, float)
        travelled = 0.0
        for _ in range(64):  # past moving bodies, one hit at a time
            gid, normal = np.zeros(1, dtype=np.int32), np.zeros(3)
            dist = mujoco.mj_ray(m, self.data, o, dvec, None, 1, self.body_id, gid, normal)
            if dist < 0:
                return math.inf, np.zeros(3), -1
            if m.body_weldid[m.geom_bodyid[gid[0]]] == 0:  # welded to the world: static
                return travelled + float(dist), normal, int(gid[0])
            step = float(dist) + 1e-6
            o = o + dvec * step
            travelled += step
        return math.inf, np.zeros(3), -1  # pragma: no cover (64 stacked moving bodies)

    def ray_m(self, origin, direction) -> float:
        """Distance (m) along ``direction`` to the nearest static scene geom, or inf (:meth:`ray`)."""
        return self.ray(origin, direction)[0]

    def overlap(self, x: np.ndarray, tolerance_m: float = 1e-3) -> str | None:
        """The name (or number) of a scene geom the cage at state ``x`` penetrates by more than
        ``tolerance_m``, or None. MuJoCo's data is left at ``x`` (the backend's reset reloads it)."""
        hit = self.first_blocked([x[0:3]], x[6:10], clearance_m=-tolerance_m)
        return None if hit is None else hit[1]

    def first_blocked(self, positions_m, quaternion, *, clearance_m: float, ignore_geom: int = -1
                      ) -> tuple[int, str] | None:
        """``(index, geom name)`` of the first centre-of-mass position (attitude ``quaternion``) at which the cage
        comes closer than ``clearance_m`` (negative: penetrates deeper than that) to a scene geom other than
        ``ignore_geom``, or None: a swept-sphere check by samples (MuJoCo's own collision with the cage's margin
        raised for the check). MuJoCo's data is left at the last sample (the backend's reset reloads it)."""
        mujoco = mujoco_module()
        m, d = self.model, self.data
        cage = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, CAGE_GEOM)
        margin0 = float(m.geom_margin[cage])
        m.geom_margin[cage] = max(clearance_m, 0.0)
        try:
            x = np.zeros(st.N_STATE)
            x[st.X_QUAT:st.X_QUAT + 4] = quaternion
            for i, p in enumerate(positions_m):
                x[st.X_POS:st.X_POS + 3] = p
                self.load_rigid_state(x)
                mujoco.mj_forward(m, d)
                for k in range(d.ncon):
                    con = d.contact[k]
                    if cage not in (con.geom1, con.geom2):
                        continue
                    other = con.geom2 if con.geom1 == cage else con.geom1
                    if other != ignore_geom and con.dist < clearance_m:
                        return i, m.geom(other).name or f"geom {other}"
        finally:
            m.geom_margin[cage] = margin0
        return None

    def stats(self) -> dict:
        steps = self.floats[FL_STEPS]
        hit = self.floats[FL_IMPACT_STEP]
        return {"contact_fraction": float(self.floats[FL_CONTACT_STEPS] / steps) if steps else 0.0,
                "max_contact_force_n": float(self.floats[FL_MAX_FORCE]),
                # the first touch after contact-free flight (a wall hit's impact), or None
                "impact_time_s": float(hit / self.plant_rate_hz) if hit >= 0 else None,
                "impact_speed_m_s": float(self.floats[FL_IMPACT_SPEED]) if hit >= 0 else None}
