"""The truth model: 6-DOF rigid body, four rotors with motor lag, ESC (eq. 12), battery, drag.

Compiled with numba because Monte Carlo studies run hundreds of 1 kHz simulations; the kernels work on
flat float64 arrays (the packed parameter vector ``P`` and the state ``x``) so one call does a whole
RK4 step without allocations.

State ``x``: the 19 entries of :mod:`.state` (position, velocity, quaternion, body rates, rotor speeds,
battery); the kernels index it with that module's ``X_*`` constants.

Inputs held over a step: ESC duty per rotor (per mille, eq. 12), external force (world, N), external
torque (body, N m), wind velocity (world, m/s).

Physics (paper eq. 1-7 with the DESIGN.md readings):
    m v' = R [0, 0, sum C_T w_i^2] - m g e_z + F_drag + F_ext
    J w' = -w x (J w + h) + tau_rotors + tau_react + tau_drag + tau_ext,   h = J_r sum s_i w_i e_z
    q'   = q (x) [0, w] / 2
    w_i' = (w_ss(eta_i, V) - w_i) / tau_m,  w_ss from eq. 12 inverted: (eta - a0 - a_V V) / a_w
with s_i the spin sign of rotor i about body +z (rotors 1, 3 clockwise: -1), tau_react = -J_r sum s_i w_i' e_z
the reaction of spinning the rotors up, and drag linear + quadratic in the air-relative velocity acting
at the centre of pressure ``drag_center_offset_m`` above the centre of mass.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..errors import ConfigError
from ..params import Params
from .state import (  # noqa: F401  (the layout is re-exported: kernels and callers import it from here too)
    N_RIGID,
    N_STATE,
    X_P,
    X_POS,
    X_Q,
    X_QUAT,
    X_R,
    X_RATE,
    X_ROTOR,
    X_SOC,
    X_VEL,
    X_VRC,
    X_VZ,
    X_Z,
)

# ---- packed parameter vector indices -------------------------------------------------------------
P_MASS, P_ARM, P_CT, P_CM, P_FMIN, P_FMAX, P_JX, P_JY, P_JZ, P_JR, P_TAU_M = range(11)
P_DRAG_LIN, P_DRAG_QUAD, P_ROT_LIN, P_ROT_QUAD, P_COP, P_G = range(11, 17)
P_WMIN, P_WMAX = 17, 18
P_ESC_A0, P_ESC_AW, P_ESC_AV, P_DUTY_MIN, P_DUTY_MAX = range(19, 24)
P_BAT_CAP_AH, P_BAT_R0, P_BAT_R1, P_BAT_C1, P_BAT_EFF, P_BAT_IDEAL, P_BAT_V_IDEAL, P_BAT_CELLS = range(24, 32)
P_INV_MASS, P_INV_JX, P_INV_JY, P_INV_JZ, P_INV_TAU_M = range(32, 37)  # reciprocals: no division per call
P_OCV_N = 37
P_OCV0 = 38  # then n soc breakpoints, then n per-cell voltages

# ---- the wrench on the rigid body (model.plant.actuation -> rigid_body, and any other rigid-body engine) -------
W_THRUST = 0  # 4: rotor thrusts (N) along body +z, applied at ROTOR_POSITIONS_M
W_TORQUE = 4  # 3: body torque (N m) besides the thrusts' moments
W_FORCE = 7  # 3: world force (N) besides thrust and gravity
W_LEN = 10


def rotor_positions_m(arm_length_m: float) -> np.ndarray:
    """(4, 3) rotor hub positions in the body frame (plus configuration of ``model.mixer``): rotor 1 at -y,
    2 at +x, 3 at +y, 4 at -x; their thrusts' moments are the mixer's roll and pitch rows."""
    d = arm_length_m
    return np.array([[0.0, -d, 0.0], [d, 0.0, 0.0], [0.0, d, 0.0], [-d, 0.0, 0.0]])


def pack_params(params: Params, *, mass_scale: float = 1.0, drag_scale: float = 1.0) -> np.ndarray:
    """Flatten the plant's parameters into the vector the kernels read.

    ``mass_scale`` and ``drag_scale`` perturb the plant only (Table IV: the controllers keep the nominal
    model). Inertia scales with mass (same geometry).
    """
    v, b, e = params.vehicle, params.battery, params.esc
    n = len(b.ocv_soc)
    p = np.zeros(P_OCV0 + 2 * n)
    p[P_MASS] = v.mass_kg * mass_scale
    p[P_ARM] = v.arm_length_m
    p[P_CT] = v.thrust_coeff_n_s2
    p[P_CM] = v.drag_torque_coeff_nm_s2
    p[P_FMIN] = v.rotor_thrust_min_n
    p[P_FMAX] = v.rotor_thrust_max_n
    p[P_JX], p[P_JY], p[P_JZ] = (j * mass_scale for j in v.inertia_kg_m2)
    p[P_JR] = v.rotor_inertia_kg_m2
    p[P_TAU_M] = v.motor_time_constant_s
    p[P_DRAG_LIN] = v.drag_linear_n_s_m * drag_scale
    p[P_DRAG_QUAD] = v.drag_quadratic_n_s2_m2 * drag_scale
    p[P_ROT_LIN] = v.rot_drag_linear_nm_s * drag_scale
    p[P_ROT_QUAD] = v.rot_drag_quadratic_nm_s2 * drag_scale
    p[P_COP] = v.drag_center_offset_m
    p[P_G] = v.gravity_m_s2
    p[P_WMIN] = v.rotor_speed_min_rad_s
    p[P_WMAX] = v.rotor_speed_max_rad_s
    p[P_ESC_A0] = e.intercept
    p[P_ESC_AW] = e.coeff_rotor_speed
    p[P_ESC_AV] = e.coeff_voltage
    p[P_DUTY_MIN] = e.duty_min
    p[P_DUTY_MAX] = e.duty_max
    p[P_BAT_CAP_AH] = b.capacity_ah
    p[P_BAT_R0] = b.r0_ohm
    p[P_BAT_R1] = b.r1_ohm
    p[P_BAT_C1] = b.c1_farad
    p[P_BAT_EFF] = b.efficiency
    p[P_BAT_IDEAL] = 1.0 if b.ideal else 0.0
    p[P_BAT_V_IDEAL] = b.open_circuit_v(b.soc_initial)
    p[P_BAT_CELLS] = b.cells
    p[P_INV_MASS] = 1.0 / p[P_MASS]
    p[P_INV_JX], p[P_INV_JY], p[P_INV_JZ] = 1.0 / p[P_JX], 1.0 / p[P_JY], 1.0 / p[P_JZ]
    p[P_INV_TAU_M] = 1.0 / p[P_TAU_M]
    p[P_OCV_N] = n
    p[P_OCV0:P_OCV0 + n] = b.ocv_soc
    p[P_OCV0 + n:P_OCV0 + 2 * n] = b.ocv_cell_v
    return p


def initial_state(params: Params, z_m: float = 1.0, hover: bool = True) -> np.ndarray:
    """Level at altitude ``z_m``, at rest, rotors at hover speed (or stopped), battery at soc_initial."""
    x = np.zeros(N_STATE)
    x[X_Z] = z_m
    x[X_QUAT] = 1.0
    if hover:
        x[X_ROTOR:X_ROTOR + 4] = params.vehicle.hover_rotor_speed_rad_s
    x[X_SOC] = params.battery.soc_initial
    return x


@numba.njit(cache=True, error_model="numpy")
def open_circuit_voltage(P, soc):
    """Pack open-circuit voltage at ``soc`` (piecewise linear in the per-cell table)."""
    n = int(P[P_OCV_N])
    s = min(max(soc, P[P_OCV0]), P[P_OCV0 + n - 1])
    for i in range(n - 1):
        s0 = P[P_OCV0 + i]
        s1 = P[P_OCV0 + i + 1]
        if s <= s1:
            v0 = P[P_OCV0 + n + i]
            v1 = P[P_OCV0 + n + i + 1]
            return P[P_BAT_CELLS] * (v0 + (v1 - v0) * (s - s0) / (s1 - s0))
    return P[P_BAT_CELLS] * P[P_OCV0 + 2 * n - 1]


@numba.njit(cache=True, error_model="numpy")
def battery_terminal(P, x):
    """(terminal voltage V, current A) of the battery feeding the rotors in state ``x``.

    Shaft power sum C_M w^3 over efficiency is drawn from E = OCV - v_rc through R0:
    V^2 - E V + R0 P_el = 0 (the larger root; at the maximum-power point V = E / 2).
    """
    cm = P[P_CM]
    p_shaft = 0.0
    for i in range(4):
        w = x[X_ROTOR + i]
        p_shaft += cm * w * w * w
    p_el = p_shaft / P[P_BAT_EFF]
    if P[P_BAT_IDEAL] > 0.5:
        v = P[P_BAT_V_IDEAL]
        return v, p_el / v
    e = open_circuit_voltage(P, x[X_SOC]) - x[X_VRC]
    disc = e * e - 4.0 * P[P_BAT_R0] * p_el
    v = 0.5 * (e + math.sqrt(disc)) if disc > 0.0 else 0.5 * e
    if v < 1e-3:
        v = 1e-3
    return v, p_el / v


@numba.njit(cache=True, error_model="numpy")
def rotor_speed_from_duty(P, duty, voltage_v):
    """Eq. 12 inverted: steady rotor speed (rad/s) for ESC ``duty`` at battery ``voltage_v``, clamped."""
    w = (duty - P[P_ESC_A0] - P[P_ESC_AV] * voltage_v) / P[P_ESC_AW]
    return min(max(w, P[P_WMIN]), P[P_WMAX])


@numba.njit(cache=True, error_model="numpy")
def duty_from_rotor_speed(P, w_rad_s, voltage_v):
    """Eq. 12: ESC duty (per mille) for rotor speed ``w_rad_s`` at ``voltage_v``, clamped to the ESC range."""
    d = P[P_ESC_A0] + P[P_ESC_AW] * w_rad_s + P[P_ESC_AV] * voltage_v
    return min(max(d, P[P_DUTY_MIN]), P[P_DUTY_MAX])


@numba.njit(cache=True, error_model="numpy")
def derivative(P, x, duty, f_ext, tau_ext, wind, dx):
    """Write dx/dt of state ``x`` into ``dx``. All arrays float64; see the module docstring."""
    v_bat, i_bat = battery_terminal(P, x)
    w_ss = np.empty(4)
    for i in range(4):
        w_ss[i] = rotor_speed_from_duty(P, duty[i], v_bat)
    derivative_at_voltage(P, x, w_ss, f_ext, tau_ext, wind, i_bat, dx, np.empty(W_LEN))


@numba.njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def actuation(P, x, w_ss, f_ext, tau_ext, wind, i_bat, wrench, dx):
    """Everything the plant does besides the rigid body, shared by every plant backend.

    Writes the actuator and battery derivatives ``dx[X_ROTOR:]`` (motor lag toward the speeds ``w_ss`` that the
    ESC duty gives at the present terminal voltage; coulomb counting and one RC pair at current ``i_bat``) and
    the wrench on the rigid body (``W_*`` layout): the four rotor thrusts along body +z at their rotor positions
    (``ROTOR_POSITIONS_M``); the other body torques (rotor drag reaction, gyroscopic ``-w x h`` of the rotors'
    momentum, the reaction of spinning them up, rotational damping, the translational drag's moment about the
    centre of mass from the centre of pressure, ``tau_ext``); the other world forces (drag on the air-relative
    velocity, ``f_ext``). Gravity is the rigid body's.
    """
    ct = P[P_CT]
    cm = P[P_CM]
    jr = P[P_JR]
    qw, qx, qy, qz = x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3]
    p, q, r = x[X_P], x[X_Q], x[X_R]

    # rotors: motor lag toward the speed the ESC duty gives at the present terminal voltage
    inv_tau = P[P_INV_TAU_M]
    w1, w2, w3, w4 = x[X_ROTOR], x[X_ROTOR + 1], x[X_ROTOR + 2], x[X_ROTOR + 3]
    d1 = (w_ss[0] - w1) * inv_tau
    d2 = (w_ss[1] - w2) * inv_tau
    d3 = (w_ss[2] - w3) * inv_tau
    d4 = (w_ss[3] - w4) * inv_tau
    dx[X_ROTOR] = d1
    dx[X_ROTOR + 1] = d2
    dx[X_ROTOR + 2] = d3
    dx[X_ROTOR + 3] = d4
    # spin signs s = (-1, +1, -1, +1): rotor momentum h = sum s_i w_i, drag reaction -s_i C_M w_i^2
    h = -w1 + w2 - w3 + w4
    hdot = -d1 + d2 - d3 + d4
    s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
    wrench[W_THRUST] = ct * s1
    wrench[W_THRUST + 1] = ct * s2
    wrench[W_THRUST + 2] = ct * s3
    wrench[W_THRUST + 3] = ct * s4

    # translational drag on the air-relative velocity (world frame)
    vax = x[X_VEL] - wind[0]
    vay = x[X_VEL + 1] - wind[1]
    vaz = x[X_VEL + 2] - wind[2]
    speed = math.sqrt(vax * vax + vay * vay + vaz * vaz)
    k = P[P_DRAG_LIN] + P[P_DRAG_QUAD] * speed
    fdx, fdy, fdz = -k * vax, -k * vay, -k * vaz
    wrench[W_FORCE] = fdx + f_ext[0]
    wrench[W_FORCE + 1] = fdy + f_ext[1]
    wrench[W_FORCE + 2] = fdz + f_ext[2]

    # drag force in body frame (first two columns of R^T), acting at the centre of pressure (0, 0, cop): r x F
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r01 = 2 * (qx * qy - qw * qz)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = 1 - 2 * (qx * qx + qz * qz)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    fbx = r00 * fdx + r10 * fdy + r20 * fdz
    fby = r01 * fdx + r11 * fdy + r21 * fdz
    cop = P[P_COP]

    # body torques besides the thrusts' moments: gyroscopic -w x h (eq. 5, physical sign), drag at the centre
    # of pressure, rotational damping, rotor drag reaction (eq. 7 yaw row) and spin-up reaction, external
    hz = jr * h
    rl, rq = P[P_ROT_LIN], P[P_ROT_QUAD]
    wrench[W_TORQUE] = -q * hz - cop * fby - (rl + rq * abs(p)) * p + tau_ext[0]
    wrench[W_TORQUE + 1] = p * hz + cop * fbx - (rl + rq * abs(q)) * q + tau_ext[1]
    wrench[W_TORQUE + 2] = cm * (s1 - s2 + s3 - s4) - jr * hdot - (rl + rq * abs(r)) * r + tau_ext[2]

    # battery: coulomb counting and one RC polarisation pair
    if P[P_BAT_IDEAL] > 0.5:
        dx[X_SOC] = 0.0
        dx[X_VRC] = 0.0
    else:
        dx[X_SOC] = -i_bat / (3600.0 * P[P_BAT_CAP_AH])
        dx[X_VRC] = i_bat / P[P_BAT_C1] - x[X_VRC] / (P[P_BAT_R1] * P[P_BAT_C1]) if P[P_BAT_R1] > 0 else 0.0


@numba.njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def rigid_body(P, x, wrench, dx):
    """Newton-Euler for the rigid part ``x[:N_RIGID]`` under ``wrench`` (:func:`actuation`) and gravity::

        m v' = R e_z sum F_i + F_other - m g e_z
        J w' = -w x (J w) + sum r_i x F_i e_z + tau_other
        q'   = q (x) [0, w] / 2

    writes ``dx[:N_RIGID]``. This is the part a rigid-body engine (e.g. MuJoCo) replaces.
    """
    d = P[P_ARM]
    jx, jy, jz = P[P_JX], P[P_JY], P[P_JZ]
    qw, qx, qy, qz = x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3]
    p, q, r = x[X_P], x[X_Q], x[X_R]
    f1, f2, f3, f4 = wrench[W_THRUST], wrench[W_THRUST + 1], wrench[W_THRUST + 2], wrench[W_THRUST + 3]
    thrust = f1 + f2 + f3 + f4

    # third column of the rotation matrix body -> world: the thrust direction
    r02 = 2 * (qx * qz + qw * qy)
    r12 = 2 * (qy * qz - qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    dx[X_POS] = x[X_VEL]
    dx[X_POS + 1] = x[X_VEL + 1]
    dx[X_POS + 2] = x[X_VEL + 2]
    im = P[P_INV_MASS]
    dx[X_VEL] = (r02 * thrust + wrench[W_FORCE]) * im
    dx[X_VEL + 1] = (r12 * thrust + wrench[W_FORCE + 1]) * im
    dx[X_VEL + 2] = (r22 * thrust + wrench[W_FORCE + 2]) * im - P[P_G]

    # thrusts' moments about the centre of mass (rotor positions: ROTOR_POSITIONS_M), Euler's equations
    tx = d * (f3 - f1) + wrench[W_TORQUE]
    ty = d * (f4 - f2) + wrench[W_TORQUE + 1]
    tz = wrench[W_TORQUE + 2]
    dx[X_RATE] = (tx - (q * jz * r - r * jy * q)) * P[P_INV_JX]
    dx[X_RATE + 1] = (ty - (r * jx * p - p * jz * r)) * P[P_INV_JY]
    dx[X_RATE + 2] = (tz - (p * jy * q - q * jx * p)) * P[P_INV_JZ]

    # quaternion kinematics q' = q (x) [0, w] / 2
    dx[X_QUAT] = 0.5 * (-qx * p - qy * q - qz * r)
    dx[X_QUAT + 1] = 0.5 * (qw * p + qy * r - qz * q)
    dx[X_QUAT + 2] = 0.5 * (qw * q - qx * r + qz * p)
    dx[X_QUAT + 3] = 0.5 * (qw * r + qx * q - qy * p)


@numba.njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def derivative_at_voltage(P, x, w_ss, f_ext, tau_ext, wind, i_bat, dx, wrench):
    """:func:`derivative` with the rotors' steady speeds ``w_ss`` (from duty and voltage) and the battery
    current given (both held over one integration step): :func:`actuation` then :func:`rigid_body`;
    ``wrench`` (``W_LEN``) is scratch."""
    actuation(P, x, w_ss, f_ext, tau_ext, wind, i_bat, wrench, dx)
    rigid_body(P, x, wrench, dx)


@numba.njit(cache=True, fastmath=True, error_model="numpy")
def rk4_step(P, x, duty, f_ext, tau_ext, wind, dt, work):
    """Advance ``x`` in place by one classical RK4 step of ``dt`` seconds; ``work`` is (6, 19) scratch.

    Inputs are held over the step (zero-order hold, as the ESC does), and so is the battery's terminal
    voltage and current (evaluated at the step's start: the pack's voltage moves by microvolts per
    millisecond, and it saves three table look-ups per step). The quaternion is renormalised and rotor
    speeds kept inside their limits afterwards (both only undo round-off of the integrator).
    """
    v_bat, i_bat = battery_terminal(P, x)
    w_ss = work[5, :4]
    for i in range(4):
        w_ss[i] = rotor_speed_from_duty(P, duty[i], v_bat)
    rk4_step_at_speeds(P, x, w_ss, i_bat, f_ext, tau_ext, wind, dt, work)


@numba.njit(cache=True, fastmath=True, error_model="numpy")
def rk4_step_at_speeds(P, x, w_ss, i_bat, f_ext, tau_ext, wind, dt, work):
    """:func:`rk4_step` with the rotors' commanded steady speeds ``w_ss`` (rad/s, the ESC bypassed) and the
    battery current ``i_bat`` (A) given; ``work`` is (6, 19) scratch whose row 5 from column 4 on is used."""
    n = x.shape[0]
    k1, k2, k3, k4, xt = work[0], work[1], work[2], work[3], work[4]
    wr = work[5, 4:4 + W_LEN]
    derivative_at_voltage(P, x, w_ss, f_ext, tau_ext, wind, i_bat, k1, wr)
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k1[i]
    derivative_at_voltage(P, xt, w_ss, f_ext, tau_ext, wind, i_bat, k2, wr)
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k2[i]
    derivative_at_voltage(P, xt, w_ss, f_ext, tau_ext, wind, i_bat, k3, wr)
    for i in range(n):
        xt[i] = x[i] + dt * k3[i]
    derivative_at_voltage(P, xt, w_ss, f_ext, tau_ext, wind, i_bat, k4, wr)
    for i in range(n):
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    q0, q1, q2, q3 = x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3]
    qn = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    for i in range(X_QUAT, X_QUAT + 4):
        x[i] /= qn
    for i in range(4):
        x[X_ROTOR + i] = min(max(x[X_ROTOR + i], P[P_WMIN]), P[P_WMAX])


@numba.njit(cache=True, error_model="numpy")
def quat_to_euler(qw, qx, qy, qz):
    """ZYX Euler angles (roll, pitch, yaw) in rad of the body->world quaternion [w, x, y, z]."""
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    s = 2.0 * (qw * qy - qz * qx)
    s = min(max(s, -1.0), 1.0)
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


def euler_from_state(x: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) rad of one state vector or of an (N, 19) array of states."""
    x = np.asarray(x)
    qw, qx, qy, qz = (x[..., X_QUAT + i] for i in range(4))
    roll = np.arctan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    pitch = np.arcsin(np.clip(2 * (qw * qy - qz * qx), -1, 1))
    yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    return np.stack([roll, pitch, yaw], axis=-1)


def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """Body->world rotation matrix (3x3) of the unit quaternion [w, x, y, z]."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def quat_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Unit quaternion [w, x, y, z] of ZYX Euler angles (rad)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


class Plant:
    """The truth model for scripts and tests: ``Plant(params).step(x, duty, dt_s)``.

    Three ways to drive the rotors, each held over the step: ESC duty (per mille, eq. 12 at the battery's
    terminal voltage: what the flight controller sends), commanded rotor speeds (rad/s: the ESC and the
    battery's voltage bypassed, motor lag kept) or commanded rotor thrusts (N, ``C_T w^2``). All return the
    new state and leave the input unchanged; the battery drains in every case. The simulator calls the
    compiled kernels directly; this class only keeps scratch arrays.
    """

    def __init__(self, params: Params, *, mass_scale: float = 1.0, drag_scale: float = 1.0) -> None:
        self.params = params
        self.P = pack_params(params, mass_scale=mass_scale, drag_scale=drag_scale)
        self._work = np.zeros((6, N_STATE))
        self._zero3 = np.zeros(3)

    def _inputs(self, f_ext, tau_ext, wind):
        z = self._zero3
        return tuple(z if v is None else np.asarray(v, dtype=float) for v in (f_ext, tau_ext, wind))

    def derivative(self, x, duty, f_ext=None, tau_ext=None, wind=None) -> np.ndarray:
        """dx/dt (19,) at state ``x`` under ESC ``duty`` (4,)."""
        dx = np.zeros(N_STATE)
        derivative(self.P, np.asarray(x, float), np.asarray(duty, float), *self._inputs(f_ext, tau_ext, wind), dx)
        return dx

    def wrench(self, x, duty, f_ext=None, tau_ext=None, wind=None) -> np.ndarray:
        """The shared models' wrench on the rigid body at ``x`` (``W_*`` layout; :func:`actuation`)."""
        x = np.asarray(x, float)
        v_bat, i_bat = battery_terminal(self.P, x)
        w_ss = np.array([rotor_speed_from_duty(self.P, float(d), v_bat) for d in duty])
        out, dx = np.zeros(W_LEN), np.zeros(N_STATE)
        actuation(self.P, x, w_ss, *self._inputs(f_ext, tau_ext, wind), i_bat, out, dx)
        return out

    def step(self, x, duty, dt_s, f_ext=None, tau_ext=None, wind=None) -> np.ndarray:
        """One RK4 step of ``dt_s`` under ESC ``duty`` (4,), per mille."""
        x = np.array(x, dtype=float)
        rk4_step(self.P, x, np.asarray(duty, float), *self._inputs(f_ext, tau_ext, wind), dt_s, self._work)
        return x

    def step_rotor_speeds(self, x, rotor_speeds_rad_s, dt_s, f_ext=None, tau_ext=None, wind=None) -> np.ndarray:
        """One RK4 step with the rotors driven toward ``rotor_speeds_rad_s`` (4,) (clamped to the rotor limits)."""
        x = np.array(x, dtype=float)
        w = np.asarray(rotor_speeds_rad_s, dtype=float)
        if w.shape != (4,) or not np.all(np.isfinite(w)):
            raise ConfigError(f"rotor speeds must be four finite numbers (rad/s), got {rotor_speeds_rad_s!r}")
        w = np.clip(w, self.P[P_WMIN], self.P[P_WMAX])
        _, i_bat = battery_terminal(self.P, x)
        rk4_step_at_speeds(self.P, x, w, i_bat, *self._inputs(f_ext, tau_ext, wind), dt_s, self._work)
        return x

    def step_rotor_thrusts(self, x, rotor_thrusts_n, dt_s, f_ext=None, tau_ext=None, wind=None) -> np.ndarray:
        """One RK4 step with the rotors driven toward the speeds that give ``rotor_thrusts_n`` (4,), N (>= 0)."""
        f = np.asarray(rotor_thrusts_n, dtype=float)
        if f.shape != (4,) or not np.all(np.isfinite(f)) or np.any(f < 0):
            raise ConfigError(f"rotor thrusts must be four finite numbers >= 0 (N), got {rotor_thrusts_n!r}")
        return self.step_rotor_speeds(x, np.sqrt(f / self.P[P_CT]), dt_s, f_ext, tau_ext, wind)

    def duty_for_rotor_speeds(self, w_rad_s, voltage_v) -> np.ndarray:
        return np.array([duty_from_rotor_speed(self.P, float(w), float(voltage_v)) for w in w_rad_s])

    def terminal_voltage(self, x) -> float:
        return battery_terminal(self.P, np.asarray(x, float))[0]
