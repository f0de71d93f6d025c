"""Compiled right half of the loop (paper Fig. 3): link delivery, IMU + 10 ms filter, 200 Hz rate PID,
mixer, ESC duty with voltage compensation (eq. 12), plant, disturbances, logging; on integer base ticks.

The base clock runs at the least common multiple of all rates (2 kHz for 1000/400/200/100 Hz), so every
loop fires on an exact tick and nothing drifts. Order inside base tick k (time t_k = k / base_hz):

1. commands whose arrival time is <= t_k become the flight controller's setpoint (hold-last otherwise);
2. IMU tick: sample the plant at t_k (linear interpolation inside the current plant step when the IMU tick
   falls between plant ticks, e.g. 400 Hz against 1 kHz), add seeded noise and bias, low-pass (tau 10 ms,
   exact discretisation alpha = 1 - exp(-Ts / tau));
3. inner tick: rate PID on the filtered gyro -> torques -> inverse mixer -> rotor thrust limits ->
   rotor speeds -> ESC duty (eq. 12, measured or calibration voltage);
4. log row on inner ticks (true state and flight-controller signals);
5. plant tick: the plant backend advances the state t_k -> t_k + 1/plant_hz with the duty held, disturbances
   applied (``io``: external force, torque, wind for this step), then collisions jump the body rates.

The plant is a backend (``sim.backends``) behind the state vector ``x`` (``model.state`` layout), chosen by
``kind``: ``PLANT_COMPILED`` steps the numba rigid body (``model.plant.rk4_step``) inline; ``PLANT_NATIVE``
calls a compiled step by its address (``sim.native``: e.g. MuJoCo); ``PLANT_PYTHON`` returns to the caller at
the plant tick (``C[C_PENDING]`` = the tick to resume at) so that Python code steps the plant, then
:func:`after_plant_step` and the next ``advance`` call go on. Everything else here (IMU, filter, rate PID,
mixer, ESC, link delivery, disturbance schedule) is the same for every backend.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..control.pid import pid_law
from ..model.plant import (
    N_STATE,
    P_ARM,
    P_CM,
    P_CT,
    P_FMAX,
    P_FMIN,
    X_POS,
    X_QUAT,
    X_RATE,
    X_ROTOR,
    X_SOC,
    X_VZ,
    X_Z,
    battery_terminal,
    duty_from_rotor_speed,
    quat_to_euler,
    rk4_step,
)
from .native import call_plant_step

# ---- flight-controller parameter vector F ----------------------------------------------------------
F_GAINS = 0  # 9: kp, ki, kd for roll, pitch, yaw
F_TORQUE_LIM = 9  # 3
F_ILIM = 12
F_DALPHA = 13
F_DMEAS = 14
F_VCOMP = 15
F_VCAL = 16
F_SALPHA = 17
F_NOISE_STD = 18  # 9, in measure_true's order: attitude x3, gyro x3, z, vz, voltage
F_NOISE_ON = 27
F_DT_PLANT = 28
F_BASE_HZ = 29
F_PLANT_DIV = 30
F_IMU_DIV = 31
F_INNER_DIV = 32
F_LOG_DIV = 33
F_LEN = 40

# ---- flight-controller state vector S --------------------------------------------------------------
S_PID = 0  # 3 x 4: per axis [integral N m, previous D signal, filtered D, started] (control.pid.pid_law)
S_TORQUE = 12  # 3 last torque command
S_DUTY = 15  # 4 ESC duty
S_MEAS = 19  # 9 filtered: roll, pitch, yaw, p, q, r, z, vz, voltage
S_SETPOINT = 28  # 5: mode, s0, s1, s2, thrust
S_N_CMDS = 33  # commands delivered so far
S_T_LAST_CMD = 34  # arrival time of the last delivered command
S_BIAS = 35  # 3 gyro bias (rad/s)
S_LEN = 40

# ---- counters C (int64) ------------------------------------------------------------------------------
C_LOG_N, C_NOISE_I, C_WIND_I, C_Q_HEAD, C_Q_TAIL, C_IMU_TICKS, C_PLANT_TICKS, C_INNER_TICKS = range(8)
C_PENDING = 8  # PLANT_PYTHON: base tick to resume at after the caller's plant step (0: none pending)
C_LEN = 9

# ---- plant backends (sim.backends.PlantKind) ---------------------------------------------------------
PLANT_COMPILED, PLANT_NATIVE, PLANT_PYTHON = 0, 1, 2
# ---- plant inputs of the current step, io: [f_ext world N (3), tau_ext body N m (3), wind world m/s (3)] ----
IO_FORCE, IO_TORQUE, IO_WIND = 0, 3, 6
IO_LEN = 9

# ---- command queue rows Q: [arrival_t, mode, s0, s1, s2, thrust] ------------------------------------
Q_LEN = 6
# ---- disturbance events E: [kind, t0, t1, a, b, c, done] --------------------------------------------
EV_RATE_JUMP, EV_TORQUE, EV_FORCE = 0, 1, 2
E_LEN = 7
# ---- log columns ------------------------------------------------------------------------------------
LOG_COLUMNS = (
    "t_s", "roll_rad", "pitch_rad", "yaw_rad", "p_rad_s", "q_rad_s", "r_rad_s", "z_m", "vz_m_s",
    "w1_rad_s", "w2_rad_s", "w3_rad_s", "w4_rad_s", "voltage_v", "soc",
    "meas_roll_rad", "meas_pitch_rad", "meas_yaw_rad", "meas_p_rad_s", "meas_q_rad_s", "meas_r_rad_s",
    "meas_z_m", "meas_vz_m_s", "meas_voltage_v",
    "sp_mode", "sp0", "sp1", "sp2", "sp_thrust_n", "tau_x_nm", "tau_y_nm", "tau_z_nm",
    "duty1", "duty2", "duty3", "duty4", "x_m", "y_m",
)
LOG_LEN = len(LOG_COLUMNS)


@numba.njit(cache=True, error_model="numpy")
def _battery_voltage(P, x):
    return battery_terminal(P, x)[0]


@numba.njit(cache=True, error_model="numpy")
def measure_true(P, x, out):
    """The 9 measured channels of the state, noise-free: roll, pitch, yaw, p, q, r, z, vz, voltage."""
    roll, pitch, yaw = quat_to_euler(x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3])
    out[0] = roll
    out[1] = pitch
    out[2] = yaw
    out[3] = x[X_RATE]
    out[4] = x[X_RATE + 1]
    out[5] = x[X_RATE + 2]
    out[6] = x[X_Z]
    out[7] = x[X_VZ]
    out[8] = _battery_voltage(P, x)


@numba.njit(cache=True, error_model="numpy")
def init_filter(P, x, S):  # noqa: D401
    """Flight controller booted and converged: filtered measurements equal the true state."""
    tmp = np.empty(9)
    measure_true(P, x, tmp)
    for i in range(9):
        S[S_MEAS + i] = tmp[i]


@numba.njit(cache=True, error_model="numpy")
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True, fastmath=True, error_model="numpy")
def imu_sample(P, F, S, x_now, x_prev, frac, noise_row, raw, tmp, xi):
    """One IMU tick: sample the plant (interpolated at ``frac`` of the current plant step), add noise, filter.

    ``raw`` (9), ``tmp`` (9) and ``xi`` (19) are scratch arrays (no allocation on the hot path)."""
    if frac > 0.0:
        for i in range(N_STATE):
            xi[i] = x_prev[i] + frac * (x_now[i] - x_prev[i])
        qn = math.sqrt(xi[X_QUAT] ** 2 + xi[X_QUAT + 1] ** 2 + xi[X_QUAT + 2] ** 2 + xi[X_QUAT + 3] ** 2)
        for i in range(X_QUAT, X_QUAT + 4):
            xi[i] /= qn
        measure_true(P, xi, tmp)
    else:
        measure_true(P, x_now, tmp)
    noise_on = F[F_NOISE_ON] > 0.5
    for i in range(9):
        v = tmp[i]
        if noise_on:
            v += F[F_NOISE_STD + i] * noise_row[i]
            if 3 <= i < 6:
                v += S[S_BIAS + i - 3]
        raw[i] = v
    a = F[F_SALPHA]
    for i in range(9):
        if i < 3:  # angles: filter the wrapped difference so yaw does not jump at +-pi
            S[S_MEAS + i] = _wrap(S[S_MEAS + i] + a * _wrap(raw[i] - S[S_MEAS + i]))
        else:
            S[S_MEAS + i] += a * (raw[i] - S[S_MEAS + i])


@numba.njit(cache=True, fastmath=True, error_model="numpy")
def inner_loop(P, F, S, tau, f):
    """200 Hz flight controller: rate PID (or torque passthrough) -> mixer -> limits -> ESC duty.

    ``tau`` (3) and ``f`` (4) are scratch arrays."""
    mode = S[S_SETPOINT]
    if mode < 0.5:  # RATES
        dalpha, dmeas, ilim = F[F_DALPHA], F[F_DMEAS] > 0.5, F[F_ILIM]
        for i in range(3):
            y = S[S_MEAS + 3 + i]
            g = F_GAINS + 3 * i
            tau[i] = pid_law(S[S_PID + 4 * i:S_PID + 4 * i + 4], S[S_SETPOINT + 1 + i] - y, y, F[g], F[g + 1],
                             F[g + 2], F[F_TORQUE_LIM + i], ilim, dalpha, dmeas)
    else:  # TORQUES: straight to the mixer
        for i in range(3):
            tau[i] = S[S_SETPOINT + 1 + i]
    thrust = S[S_SETPOINT + 4]
    for i in range(3):
        S[S_TORQUE + i] = tau[i]
    # inverse mixer (see model.mixer): F1..F4 from thrust and torques
    d = P[P_ARM]
    k = P[P_CM] / P[P_CT]
    a = thrust / 4.0
    yz = tau[2] / (4.0 * k)
    f[0] = a - tau[0] / (2.0 * d) + yz
    f[1] = a - tau[1] / (2.0 * d) - yz
    f[2] = a + tau[0] / (2.0 * d) + yz
    f[3] = a + tau[1] / (2.0 * d) - yz
    v_used = S[S_MEAS + 8] if F[F_VCOMP] > 0.5 else F[F_VCAL]
    for i in range(4):
        fi = min(max(f[i], P[P_FMIN]), P[P_FMAX])
        w = math.sqrt(fi / P[P_CT])
        S[S_DUTY + i] = duty_from_rotor_speed(P, w, v_used)


@numba.njit(cache=True, error_model="numpy")
def plant_inputs(events, C, wind, t, io):
    """The plant step's held inputs at time ``t`` into ``io``: scheduled torques and forces, this tick's wind."""
    for j in range(6):
        io[j] = 0.0
    for e in range(events.shape[0]):
        kind = int(events[e, 0])
        if events[e, 1] <= t + 1e-12 and t < events[e, 2] - 1e-12:
            if kind == EV_TORQUE:
                for j in range(3):
                    io[IO_TORQUE + j] += events[e, 3 + j]
            elif kind == EV_FORCE:
                for j in range(3):
                    io[IO_FORCE + j] += events[e, 3 + j]
    wrow = C[C_WIND_I] % wind.shape[0]
    for j in range(3):
        io[IO_WIND + j] = wind[wrow, j]


@numba.njit(cache=True, error_model="numpy")
def after_plant_step(x, C, events, t_end):
    """Book a plant step that ended at ``t_end``; collisions due by then jump the body rates (once each)."""
    C[C_WIND_I] += 1
    C[C_PLANT_TICKS] += 1
    for e in range(events.shape[0]):
        if int(events[e, 0]) == EV_RATE_JUMP and events[e, 6] < 0.5 and events[e, 1] <= t_end + 1e-12:
            for j in range(3):
                x[X_RATE + j] += events[e, 3 + j]
            events[e, 6] = 1.0


@numba.njit(cache=True, fastmath=True, error_model="numpy")
def advance(P, F, x, x_prev, S, C, k0, k1, queue, events, noise, wind, log, kind, fn_addr, ctx, io):
    """Run base ticks k0 <= k < k1. Mutates x, x_prev, S, C, queue (head), events (done flags), log, io.

    ``noise`` is (n, 9) standard normals consumed one row per IMU tick from C[C_NOISE_I]; ``wind`` is
    (m, 3) world wind (m/s) consumed one row per plant tick from C[C_WIND_I] (both wrap around).
    ``kind`` is the plant backend's (``PLANT_*``); ``fn_addr``, ``ctx`` its native step and context
    (``PLANT_NATIVE`` only). With ``PLANT_PYTHON`` the call returns at the first plant tick with ``io``
    and ``x_prev`` set and ``C[C_PENDING]`` the tick to resume at. Returns the number of commands delivered.
    """
    base_hz = F[F_BASE_HZ]
    plant_div = int(F[F_PLANT_DIV])
    imu_div = int(F[F_IMU_DIV])
    inner_div = int(F[F_INNER_DIV])
    log_div = int(F[F_LOG_DIV])
    dt = F[F_DT_PLANT]
    raw = np.empty(9)
    tmp = np.empty(9)
    xi = np.empty(N_STATE)
    tau = np.empty(3)
    fr = np.empty(4)
    work = np.empty((6, N_STATE))
    f_ext = io[IO_FORCE:IO_FORCE + 3]
    tau_ext = io[IO_TORQUE:IO_TORQUE + 3]
    wnd = io[IO_WIND:IO_WIND + 3]
    qn = queue.shape[0]
    delivered = 0
    for k in range(k0, k1):
        t = k / base_hz
        # 1. link delivery (latest arrived command wins; hold-last otherwise)
        while C[C_Q_HEAD] < C[C_Q_TAIL]:
            row = C[C_Q_HEAD] % qn
            if queue[row, 0] <= t + 1e-12:
                for j in range(5):
                    S[S_SETPOINT + j] = queue[row, 1 + j]
                S[S_N_CMDS] += 1.0
                S[S_T_LAST_CMD] = queue[row, 0]
                C[C_Q_HEAD] += 1
                delivered += 1
            else:
                break
        # 2. IMU
        if k % imu_div == 0:
            rem = k % plant_div
            frac = rem / plant_div
            nrow = C[C_NOISE_I] % noise.shape[0]
            imu_sample(P, F, S, x, x_prev, frac, noise[nrow], raw, tmp, xi)
            C[C_NOISE_I] += 1
            C[C_IMU_TICKS] += 1
        # 3. inner loop
        if k % inner_div == 0:
            inner_loop(P, F, S, tau, fr)
            C[C_INNER_TICKS] += 1
        # 4. log (the state is at t_k on plant ticks; log ticks are plant ticks by construction)
        if k % log_div == 0 and C[C_LOG_N] < log.shape[0]:
            log_row(P, x, S, t, log[C[C_LOG_N]])
            C[C_LOG_N] += 1
        # 5. plant
        if k % plant_div == 0:
            plant_inputs(events, C, wind, t, io)
            for j in range(N_STATE):
                x_prev[j] = x[j]
            duty = S[S_DUTY:S_DUTY + 4]
            if kind == PLANT_COMPILED:
                rk4_step(P, x, duty, f_ext, tau_ext, wnd, dt, work)
            elif kind == PLANT_NATIVE:
                call_plant_step(fn_addr, P, x, duty, f_ext, tau_ext, wnd, dt, ctx)
            else:  # PLANT_PYTHON: the caller steps the plant, then after_plant_step, then resumes at k + 1
                C[C_PENDING] = k + 1
                return delivered
            after_plant_step(x, C, events, t + dt)
    return delivered


@numba.njit(cache=True, error_model="numpy")
def log_row(P, x, S, t, row):
    """One log row (``LOG_COLUMNS``): true state at ``t`` and the flight controller's signals."""
    roll, pitch, yaw = quat_to_euler(x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3])
    row[0] = t
    row[1] = roll
    row[2] = pitch
    row[3] = yaw
    for j in range(3):
        row[4 + j] = x[X_RATE + j]
    row[7] = x[X_Z]
    row[8] = x[X_VZ]
    for j in range(4):
        row[9 + j] = x[X_ROTOR + j]
    row[13] = _battery_voltage(P, x)
    row[14] = x[X_SOC]
    for j in range(9):
        row[15 + j] = S[S_MEAS + j]
    for j in range(5):
        row[24 + j] = S[S_SETPOINT + j]
    for j in range(3):
        row[29 + j] = S[S_TORQUE + j]
    for j in range(4):
        row[32 + j] = S[S_DUTY + j]
    row[36] = x[X_POS]
    row[37] = x[X_POS + 1]
