"""Offset-free MPC with an augmented-state disturbance observer: the standard comparison for Algorithm 2.

Not in the paper: the textbook answer to "a constant disturbance leaves a steady offset" (Pannocchia and
Rawlings 2003; Maeder, Borrelli and Morari 2009), as a labelled variant beside Algorithm 2's gated estimate.

Model: the fixed hover model with a constant input disturbance ``du`` (thrust N, torques N m),
``x[k+1] = A x[k] + B (u[k] + du) + o``, ``du[k+1] = du[k]``, and a constant gyro bias ``b`` (rad/s) on the
measured body rates, ``y = x + [0; 0; 0; 0; 0; b]`` (the simulated IMU has one; without it the observer
explains the bias by a torque and the loop holds an offset). Observer: the steady-state Kalman filter of the
augmented system ``[x; du; b]`` at the control period (filter form; covariances below, from the sensors'
noise figures and the disturbances' physical scale, not tuned on results), driven by
the thrust commanded and the torques the flight controller applied (``Measurement.applied_torque_nm``; the
commanded torques when not reported). Target calculation each cycle: ``(x_s, u_s)`` with
``x_s = A x_s + B (u_s + du) + o`` and ``C x_s = r`` (least squares over the 12 x 12 system). The condensed
MPC (:class:`.mpc.LinearMPC`, the paper's weights and rotor bounds) then solves the hover model with the
affine term ``o + B du`` and the input reference ``u_s`` from the estimated state: at a steady state of the
loop the model's prediction is exact, so the tracked outputs reach ``r`` (tested on the linear model).
Torques go straight to the mixer (``CommandMode.TORQUES``, like variant ``mpc``): the disturbance model is
an input disturbance, which a cascade's rate loop would hide. No delay compensation (the studies run it
without latency). Implements :class:`~sphere_mpc.control.base.Controller`.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
from scipy.linalg import solve_discrete_are

from ..model.linear import C_OUTPUT, N_STATES, hover_model
from ..params import Params
from .base import (
    Command,
    CommandMode,
    ControllerStats,
    Measurement,
    applied_torque,
    as_reference,
    check_input_delay,
    measurement_problem,
    time_problem,
)
from .mpc import LinearMPC, limit_blas_threads
from .pid import wrap_angle

#: observer covariances (per control period): state process noise, disturbance and bias random walks,
#: measurement noise (the sensors' 1-sigma figures of params.SensorParams, squared)
PROCESS_VAR = 1e-8
DISTURBANCE_VAR = (1e-5, 1e-8, 1e-8, 1e-8)  # N^2, (N m)^2 per period: thrust and torques
BIAS_VAR = 1e-10  # (rad/s)^2 per period
N_AUG = N_STATES + 4 + 3


def observer_matrices(params: Params, period_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(Aa (15x15), Ba (15x4), oa (15,), C (8x15), K (15x8))``: the augmented model ``[x; du; b]`` at
    ``period_s``, its output matrix and steady-state Kalman gain (filter form: ``xa = xa_pred + K (y - C xa_pred)``).
    """
    m = hover_model(params, period_s)
    n, nu = m.B.shape
    aa = np.eye(N_AUG)
    aa[:n, :n], aa[:n, n:n + nu] = m.A, m.B
    ba = np.zeros((N_AUG, nu))
    ba[:n] = m.B
    oa = np.zeros(N_AUG)
    oa[:n] = m.offset
    c = np.zeros((n, N_AUG))
    c[:, :n] = np.eye(n)
    c[5:8, n + nu:] = np.eye(3)  # the gyro bias adds to the measured rates
    qw = np.diag([PROCESS_VAR] * n + list(DISTURBANCE_VAR) + [BIAS_VAR] * 3)
    s = params.sensors
    rv = np.diag(np.square([s.altitude_noise_m, *(s.attitude_noise_rad,) * 3, s.vertical_rate_noise_m_s,
                            *(s.gyro_noise_rad_s,) * 3]))
    p = solve_discrete_are(aa.T, c.T, qw, rv)  # prior covariance
    k = p @ c.T @ np.linalg.inv(c @ p @ c.T + rv)
    return aa, ba, oa, c, k


class OffsetFreeMpcController:
    """Offset-free MPC (see the module docstring); ``label`` names it in reports."""

    def __init__(self, params: Params, *, voltage_compensation: bool | None = None, label: str | None = None
                 ) -> None:
        self.params = params
        self.name = label or "mpc-offset-free"
        self.inner_rate_gains = None
        self.mode = CommandMode.TORQUES
        # no reference preview: the steady-state target calculation takes the reference now (the Controller
        # contract's "held" reading); the preview is the MPC-PID's (issue 10)
        self.preview_offsets_s = np.zeros(0)
        self.voltage_compensation = (params.mpc.voltage_compensation if voltage_compensation is None
                                     else bool(voltage_compensation))
        limit_blas_threads(1)
        self.mpc = LinearMPC(params, disturbance_decay_per_step=1.0)
        self.model = self.mpc.model
        self.period_s = 1.0 / params.timing.outer_rate_hz
        self._aa, self._ba, self._oa, self._c, self.gain = observer_matrices(params, self.period_s)
        a, b = self.model.A, self.model.B
        # target system [I - A, -B; C, 0] [x_s; u_s] = [o + B du; r]
        self._target = np.block([[np.eye(N_STATES) - a, -b], [C_OUTPUT, np.zeros((4, 4))]])
        v = params.vehicle
        span = v.rotor_thrust_max_n - v.rotor_thrust_min_n
        kq = v.drag_torque_coeff_nm_s2 / v.thrust_coeff_n_s2
        self._torque_limit = np.array([v.arm_length_m * span, v.arm_length_m * span, 2.0 * kq * span])
        self._thrust_lim = (4 * v.rotor_thrust_min_n, 4 * v.rotor_thrust_max_n)
        self.u_hover = self.mpc.u_ref.copy()
        self.input_delay_s = 0.0
        self.reset()

    def reset(self) -> None:
        self.stats = ControllerStats()
        self.mpc.reset()
        self.xa: np.ndarray | None = None  # [x (8); du (4); gyro bias (3)]
        self._u_prev = self.u_hover.copy()
        self._last = Command(self.mode, np.zeros(3), float(self.u_hover[0]))

    @property
    def disturbance(self) -> np.ndarray:
        """The observer's input-disturbance estimate ``du`` [thrust N, torques N m] (4,)."""
        return np.zeros(4) if self.xa is None else self.xa[N_STATES:N_STATES + 4].copy()

    def set_input_delay(self, delay_s: float) -> None:
        """Recorded only (no delay compensation); checked (:func:`~.base.check_input_delay`) like every
        controller's."""
        self.input_delay_s = check_input_delay(delay_s)

    def target(self, reference: np.ndarray, du: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(x_s, u_s)`` for the held output reference ``r`` (4,) and the disturbance ``du`` (4,)."""
        rhs = np.concatenate([self.model.offset + self.model.B @ du, reference])
        sol = np.linalg.lstsq(self._target, rhs, rcond=None)[0]
        return sol[:N_STATES], sol[N_STATES:]

    def observe(self, x: np.ndarray, u_applied: np.ndarray) -> None:
        """One filter cycle: predict with the input applied over the last period, correct with ``x``."""
        if self.xa is None:
            self.xa = np.concatenate([x, np.zeros(7)])
            return
        pred = self._aa @ self.xa + self._ba @ u_applied + self._oa
        self.xa = pred + self.gain @ (x - self._c @ pred)

    def update(self, t_s: float, measurement: Measurement, reference: np.ndarray) -> Command:
        why = time_problem(t_s) or measurement_problem(measurement)
        if why is None:
            ref, why = as_reference(reference, 0)
        if why is not None:
            self.stats.rejected_measurements += 1
            self.stats.log(t_s, f"measurement rejected: {why}; holding last command")
            return self._last
        t0 = time.perf_counter()
        e = measurement.euler_rad
        x = np.array([measurement.z_m, e[0], e[1], ref[3] + wrap_angle(e[2] - ref[3]), measurement.vz_m_s,
                      *measurement.rates_rad_s])
        u_applied = self._u_prev.copy()
        tau = applied_torque(measurement)
        if tau is not None:
            u_applied[1:] = tau
        self.observe(x, u_applied)
        x_hat, du = self.xa[:N_STATES].copy(), self.xa[N_STATES:N_STATES + 4]
        _, u_s = self.target(ref, du)
        model = replace(self.model, c=self.model.c + self.model.B @ du)
        res = self.mpc.solve(x_hat, ref, mode="relinearised", model=model, u_ref=u_s)
        if res.ok and math.isfinite(float(res.plan[0].dot(res.plan[0]))):
            u0 = res.plan[0]
        else:
            self.stats.fallbacks += 1
            self.stats.log(t_s, f"mpc fallback: {res.reason}; safe hover")
            u0 = self.u_hover
        thrust = float(np.clip(u0[0], *self._thrust_lim))
        torques = np.clip(u0[1:], -self._torque_limit, self._torque_limit)
        self._u_prev = np.concatenate([[thrust], torques])
        self.stats.solve_times_s.append(time.perf_counter() - t0)
        self._last = Command(self.mode, torques, thrust)
        return self._last

    def switches(self) -> dict[str, bool]:
        return {"voltage_compensation": self.voltage_compensation}
