"""MPC-PID cascade (paper Fig. 3, eq. 13) and the plain ``mpc`` variant, on the Controller contract.

Each outer cycle (100 Hz, ``timing.outer_rate_hz``):

1. reject a bad measurement (``Measurement.problem()``): count, log, hold the previous command;
2. disturbance detector (Algorithm 2): residual of the measured z-rate / body rates against their
   prediction from the previous measurement under the thrust in effect and the torques the flight controller
   applied (``Measurement.applied_torque_nm``, mean of the previous and the current report; the MPC's planned
   torques when it is not reported), per second of the window (:mod:`.disturbance`);
3. delay compensation (eq. 8-11): predict the state at the moment the new command takes effect
   (:mod:`.delay`); without it the MPC starts from the measured state;
4. condensed MPC (Algorithm 1, :class:`.mpc.LinearMPC`) for the reference over the horizon (``preview``,
   Algorithm 2 line 14: rows at ``t + lead + (k+1) step``, :attr:`preview_offsets_s`; else the current
   reference held) with the fixed hover model, or re-linearised at
   the measured state (Algorithm 2 line 5) with its affine term; by default without the first-order
   lift-vs-attitude coupling of the z row (``relin_lift_coupling``: with Table III weights the MPC
   otherwise uses the attitude as its altitude actuator; docs/paper-notes.md);
5. ``Tm`` (eq. 13, DESIGN.md reading): the MPC's torques become desired body rates as the rates the
   plan's inputs reach ``lookahead_steps`` prediction steps ahead through the model (the disturbance term
   excluded: rejecting the actual disturbance is the inner rate loop's job); the thrust
   passes through, tilt-compensated ``1 / (cos phi cos theta)`` with the fixed level model (the
   re-linearised model already contains the tilt). Variant ``mpc`` sends the torques themselves
   (``CommandMode.TORQUES``, no inner rate PID).

Never unsafe: a failed, infeasible or timed-out solve (``mpc.max_solve_time_s``) or a non-finite state uses
the previous plan shifted to now; once that is used up (or there is none), a safe hover command
(hover thrust, zero rates / torques). Every fallback is counted in ``stats.fallbacks`` and logged.
``stats.solve_times_s`` records the wall time of each whole MPC step (steps 2-5).

With the fixed model, steps 2-5 and the command are one compiled call (``_nb_outer_step``); the separate
path (re-linearised model, or a patched solver / predictor) calls the same detector and command kernels.

Supply-voltage compensation (eq. 12) runs on the flight controller; it reads :attr:`voltage_compensation`.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np

from ..errors import ConfigError
from ..model.linear import N_STATES, compose, linearize
from ..params import Params
from .base import (
    MAX_INPUT_DELAY_S,
    NO_PREVIEW,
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
from .delay import _NO_PIECES, InputDelayPredictor, SegmentPropagator, _nb_propagate
from .disturbance import DETECT_ACTIVE, DisturbanceDetector, _nb_detect, thresholds
from .mpc import _NO_DELTA, _NO_KR, LinearMPC, MpcResult, _nb_fixed_step, limit_blas_threads
from .pid import wrap_angle
from .qp import QpStatus

VARIANTS = ("mpc-pid", "mpc")


@numba.njit(cache=True)
def _nb_command(u0: np.ndarray, rates: np.ndarray, x_at: np.ndarray, terms: np.ndarray, rates_mode: bool,
                out: np.ndarray) -> None:
    """``out = [thrust N, setpoint (3)]`` from a finite wrench ``u0`` and Tm's ``rates``, with
    ``terms = [tilt compensation on, thrust_lo, thrust_hi, limit x3]``: thrust tilt-compensated
    ``1 / max(cos phi cos theta, 0.5)`` at ``x_at`` (skipped when that is not finite), clamped to
    [thrust_lo, thrust_hi]; setpoint = rates (``rates_mode``) or torques, each clamped to its limit."""
    thrust = u0[0]
    if terms[0] != 0.0:
        c = math.cos(x_at[1]) * math.cos(x_at[2])
        if c < 0.5:
            c = 0.5
        thrust = u0[0] / c  # c NaN: thrust NaN, compensation skipped below
        if not math.isfinite(thrust):
            thrust = u0[0]
    out[0] = min(max(thrust, terms[1]), terms[2])
    for i in range(3):
        v = rates[i] if rates_mode else u0[1 + i]
        out[1 + i] = min(max(v, -terms[3 + i]), terms[3 + i])


@numba.njit(cache=True)
def _nb_outer_step(detect: bool, det_pieces: np.ndarray, det_ubuf: np.ndarray, det_row0: int, prev_x: np.ndarray,
                   inv_window_s: float, res: np.ndarray, estimate: np.ndarray, fired: np.ndarray,
                   threshold: np.ndarray, decay: float, active: bool, dist_scale: float,
                   pieces: np.ndarray, x: np.ndarray, ubuf: np.ndarray, row0: int, k_stack: np.ndarray,
                   ref: np.ndarray, lo: float, hi: float, pz: np.ndarray, pw: np.ndarray, cmd_terms: np.ndarray,
                   rates_mode: bool, d: np.ndarray, x0: np.ndarray, z: np.ndarray, w: np.ndarray, ur: np.ndarray,
                   cmd: np.ndarray, kr: np.ndarray, delta: np.ndarray) -> int:
    """The fixed-model outer cycle in one compiled call: Algorithm 2's detector on the residual acceleration
    ``res`` of the one-step prediction from ``prev_x`` through ``det_pieces`` with inputs ``det_ubuf``
    (``detect``; ``inv_window_s`` = 1 / the window's length), the disturbance term ``d = Dvalue * step * estimate``,
    then :func:`.mpc._nb_fixed_step` (with the preview's ``kr``, ``delta``) and, when its minimiser is optimal
    and finite, the command
    (:func:`_nb_command` with ``cmd_terms``). Returns
    ``fixed_step_flag | detector_flags << 2``. The same numbers as the separate steps (tested)."""
    dflags = DETECT_ACTIVE if active else 0
    if detect:
        xp = np.empty(x.shape[0])
        _nb_propagate(det_pieces, prev_x, det_ubuf, det_row0, xp)
        for i in range(4):
            res[i] = (x[4 + i] - xp[4 + i]) * inv_window_s
        dflags = _nb_detect(res, estimate, fired, threshold, decay, active)
    for i in range(4):
        d[i] = dist_scale * estimate[i] if dflags & DETECT_ACTIVE else 0.0
    flag = _nb_fixed_step(pieces, x, ubuf, row0, k_stack, ref, d, lo, hi, pz, pw, x0, z, w, ur, kr, delta)
    if flag == 1:
        _nb_command(ur[:4], ur[4:], x0, cmd_terms, rates_mode, cmd)
    return flag | (dflags << 2)


_WARM = [False]


def _warm_up_kernels(mpc: LinearMPC) -> None:
    """Compile (or load from numba's cache) this module's kernels once, so no control cycle pays for it."""
    if _WARM[0]:
        return
    n = N_STATES
    k_stack, lo, hi, pz, pw = mpc.fixed_step_terms(0)
    ub = np.zeros((2, 4))
    terms = np.array([1.0, 0.0, 1.0, 1.0, 1.0, 1.0])
    _nb_outer_step(True, _NO_PIECES, ub, 0, np.zeros(n), 100.0, np.zeros(4), np.zeros(4), np.zeros(4, dtype=np.bool_),
                   np.full(4, 0.1), 0.5, False, 1.0,
                   _NO_PIECES, np.zeros(n), ub, 0, k_stack, np.zeros(4), lo, hi, pz, pw, terms, True, np.empty(4),
                   np.empty(n), np.empty(17), np.empty(k_stack.shape[0]), np.empty(7), np.empty(4), _NO_KR, _NO_DELTA)
    _nb_command(np.zeros(4), np.zeros(3), np.zeros(n), terms, True, np.empty(4))
    _nb_detect(np.zeros(4), np.zeros(4), np.zeros(4, dtype=np.bool_), np.full(4, 0.1), 0.5, False)  # separate path
    _WARM[0] = True


class MpcPidController:
    """The paper's MPC-PID (``variant="mpc-pid"``) or MPC torques to the mixer (``variant="mpc"``).

    Switches default to ``params.mpc`` (None = take the configured value); ``input_delay_s`` is the
    configured command latency (``set_input_delay`` replaces it, e.g. with a measured one).
    ``relin_lift_coupling`` (re-linearised mode only): keep the z row's attitude derivatives
    ``dz''/dphi, dz''/dtheta`` in the re-linearised model (the literal Jacobian of eq. 14). Default False:
    the thrust's vertical effectiveness is frozen at the linearisation point (as the fixed model's tilt
    compensation does); with the literal Jacobian and Table III weights the MPC rolls to regulate
    altitude and the loop overshoots / limit-cycles (docs/paper-notes.md).
    ``fused`` (fixed model only; the re-linearised mode always takes the separate steps): run detector, delay
    prediction, unconstrained shortcut, Tm and the command as one compiled call (same numbers, tested). False
    takes the separate Python steps (``predictor.predict``, ``mpc.solve``): set it to replace or wrap them,
    e.g. in a test. ``preview`` (registry switch, default on): ask for the reference over the horizon
    (:attr:`preview_offsets_s`); off: an empty request, the current reference held over the horizon (the
    reading before issue 10). Implements :class:`~sphere_mpc.control.base.Controller`.
    """

    def __init__(self, params: Params, variant: str = "mpc-pid", *, delay_compensation: bool | None = None,
                 suppression: bool | None = None, relinearize: bool | None = None,
                 voltage_compensation: bool | None = None, terminal_cost: bool | None = None,
                 input_delay_s: float = 0.0, label: str | None = None, relin_lift_coupling: bool = False,
                 fused: bool = True, preview: bool = True) -> None:
        if variant not in VARIANTS:
            raise ConfigError(f"unknown MPC variant '{variant}' (known: {', '.join(VARIANTS)})")
        mp = params.mpc
        self.params = params
        self.variant = variant
        self.name = label or variant
        self.delay_compensation = mp.delay_compensation if delay_compensation is None else bool(delay_compensation)
        self.suppression = mp.suppression if suppression is None else bool(suppression)
        self.relinearize = mp.relinearize if relinearize is None else bool(relinearize)
        self.relin_lift_coupling = bool(relin_lift_coupling)
        self.preview = bool(preview)
        self.fused = bool(fused)
        self.voltage_compensation = (mp.voltage_compensation if voltage_compensation is None
                                     else bool(voltage_compensation))
        self.inner_rate_gains = params.pid.mpc_rate_gains if variant == "mpc-pid" else None
        self.mode = CommandMode.RATES if variant == "mpc-pid" else CommandMode.TORQUES
        limit_blas_threads(1)
        self.mpc = LinearMPC(params, terminal_cost=terminal_cost)
        self.period_s = 1.0 / params.timing.outer_rate_hz
        self.step_s = self.mpc.step_s
        self.lookahead = mp.lookahead_steps
        ratio = self.step_s / self.period_s
        self._n_comp = int(round(ratio)) if abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1 else 0
        hm = self.mpc.model
        self._hover_prop = SegmentPropagator(hm.A_c, hm.B_c, hm.continuous_offset())
        self.u_hover = self.mpc.u_ref.copy()
        # the command buffer holds every command still in effect at the largest accepted delay (plus the
        # predictor's 0.1 s of history and a margin), so no accepted delay outruns it
        cap = max(256, int(math.ceil((MAX_INPUT_DELAY_S + 0.2) * params.timing.outer_rate_hz)))
        self.predictor = InputDelayPredictor(0.0, self.u_hover, max_entries=cap)
        th = thresholds(mp.disturbance_threshold_rad_s2, mp.disturbance_threshold_z_m_s2)
        self.detector = DisturbanceDetector(th, mp.disturbance_gain, mp.disturbance_decay, enabled=self.suppression)
        v = params.vehicle
        span = v.rotor_thrust_max_n - v.rotor_thrust_min_n
        k = v.drag_torque_coeff_nm_s2 / v.thrust_coeff_n_s2
        self._torque_limit = (v.arm_length_m * span, v.arm_length_m * span, 2.0 * k * span)
        self._zero4 = np.zeros(4)
        self._tilt = bool(params.pid.tilt_compensation)
        self._thrust_lo, self._thrust_hi = 4 * v.rotor_thrust_min_n, 4 * v.rotor_thrust_max_n
        self._rate_lim = float(params.pid.rate_limit_rad_s)
        # _nb_command's [tilt compensation, thrust limits, setpoint limits]; tilt only with the level (fixed) model
        lims = (self._rate_lim,) * 3 if self.mode is CommandMode.RATES else self._torque_limit
        self._cmd_terms = np.array([float(self._tilt and not self.relinearize), self._thrust_lo, self._thrust_hi,
                                    *lims])
        self.stats = ControllerStats()
        _warm_up_kernels(self.mpc)
        self.input_delay_s = 0.0
        self.set_input_delay(input_delay_s)  # from configuration; set_input_delay() overrides (measured)
        self.reset()

    # ----- contract --------------------------------------------------------------------------------
    def reset(self) -> None:
        self.stats = ControllerStats()
        self.predictor.reset()
        self.detector.reset()
        self.mpc.reset()
        self._prev_x: np.ndarray | None = None
        self._prev_t: float | None = None
        self._prev_tau: np.ndarray | None = None
        self._det_ub = np.empty((8, 4))  # the detector window's inputs (applied torques in place of the plan's)
        self._tau_avg = np.empty(3)
        #: the detector's last residual acceleration [z_dot m/s^2, p, q, r rad/s^2] (NaN before the first)
        self.last_residual = np.full(4, np.nan)
        self._last_t: float | None = None
        self._plan: MpcResult | None = None
        self._plan_t: float = 0.0
        self.last_disturbance = np.zeros(4)
        self._last = self._hover_command()

    def set_input_delay(self, delay_s: float) -> None:
        """Command latency to the flight controller (configured or measured), seconds; checked
        (:func:`~.base.check_input_delay`) before anything changes."""
        self.input_delay_s = check_input_delay(delay_s)
        lead = self.input_delay_s if self.delay_compensation else 0.0
        self.predictor.set_delay(lead)
        # rbar (Algorithm 2 line 14): row k is the reference for x_(k+1), the state one prediction step after
        # the plan's k-th input, which takes effect at t + lead (x_0 = the state then; docs/paper-notes.md)
        self.preview_offsets_s = (lead + self.step_s * np.arange(1, self.mpc.horizon + 1) if self.preview
                                  else NO_PREVIEW)

    def update(self, t_s: float, measurement: Measurement, reference: np.ndarray) -> Command:
        why = time_problem(t_s) or measurement_problem(measurement)
        if why is None:
            ref, why = as_reference(reference, self.preview_offsets_s.size)
        if why is not None:
            self.stats.rejected_measurements += 1
            self.stats.log(t_s, f"measurement rejected: {why}; holding last command")
            return self._last
        t0 = time.perf_counter()
        if self._last_t is not None and t_s < self._last_t:
            self.stats.log(t_s, "time went backwards; command buffer and detector cleared")
            self.predictor.reset()
            self._prev_x = self._prev_t = self._prev_tau = None
        self._last_t = t_s
        traj = ref if ref.ndim == 2 else None  # the preview rbar (r_1..r_N), or None: ref held
        r1 = ref if traj is None else traj[0]
        e0, e1, e2 = measurement.euler_rad.tolist()
        w0, w1, w2 = measurement.rates_rad_s.tolist()
        yaw_ref = float(r1[3])
        x = np.array([measurement.z_m, e0, e1, yaw_ref + wrap_angle(e2 - yaw_ref),  # yaw next to its reference
                      measurement.vz_m_s, w0, w1, w2])
        t_meas = float(measurement.t_s)
        model = None
        u_ref = None
        if self.relinearize:
            # linearised at the measured state with the thrust that holds altitude at this attitude; the input
            # reference is the thrust that holds it at the reference attitude (the steady state the MPC is
            # asked to reach; on the 30 deg step the altitude RMSE is 2.6 mm, against 14 mm with the current
            # attitude's thrust and 83 mm with m g, which the Table III thrust weight pulls the plan towards)
            u_lin = np.array([self.u_hover[0] / max(math.cos(e0) * math.cos(e1), 0.5), 0.0, 0.0, 0.0])
            u_ref = np.array([self.u_hover[0] / max(math.cos(r1[1]) * math.cos(r1[2]), 0.5), 0.0, 0.0, 0.0])
            # Algorithm 2 line 5, Matrixinit(x, dt): one expm at the control period, composed exactly to the
            # prediction step when that is a whole number of periods; the delay pieces reuse it. Without
            # relin_lift_coupling the z row drops dz''/d(phi, theta): with Table III weights (z 8100, angle 4,
            # thrust 25) that derivative makes the attitude a far cheaper altitude actuator than thrust
            lc = self.relin_lift_coupling
            m_p = linearize(self.params, x, u_lin, self.period_s, lift_coupling=lc)
            model = (compose(m_p, self._n_comp) if self._n_comp
                     else linearize(self.params, x, u_lin, self.step_s, lift_coupling=lc))
            prop = SegmentPropagator(m_p.A_c, m_p.B_c, m_p.continuous_offset())
            prop.seed(self.period_s, (m_p.A, m_p.B, m_p.offset))
        else:
            prop = self._hover_prop
        mpc = self.mpc
        detect = self.suppression and self._prev_x is not None and self._prev_t is not None and t_meas > self._prev_t
        tau = applied_torque(measurement)
        res = ur = cmd = None
        if detect:
            dpieces, dub, drow0 = self._detector_window(prop, t_meas, tau)
            inv_win = 1.0 / (t_meas - self._prev_t)
        else:
            dpieces, dub, drow0, inv_win = _NO_PIECES, self.predictor._ub, 0, 0.0
        resid = self.last_residual
        if self.fused and model is None and mpc._fast:
            # fixed model: detector, delay prediction, unconstrained shortcut, Tm and the command in one compiled
            # call (DAQP when a rotor bound is violated); the same numbers as the separate steps below (tested)
            pred = self.predictor
            det = self.detector
            prev_x = self._prev_x if detect else x
            if self.delay_compensation:
                pieces, row0 = pred.window(prop, t_meas, t_s + self.input_delay_s)
            else:
                pieces, row0 = _NO_PIECES, 0
            k_stack, lo, hi, pz, pw = mpc.fixed_step_terms(self.lookahead - 1)
            if traj is None:
                zref, kr, delta, cterms = ref, _NO_KR, _NO_DELTA, None
            else:
                zref, kr, delta = mpc.preview_terms(traj)
                cterms = mpc.preview_cost_terms(traj) if delta.size else None
            d, x0, z, w, ur, cmd = (np.empty(4), np.empty(N_STATES), np.empty(17), np.empty(mpc._nu), np.empty(7),
                                    np.empty(4))
            flags = _nb_outer_step(detect, dpieces, dub, drow0, prev_x, inv_win, resid, det.estimate, det.fired,
                                   det.threshold, det.decay, det.active, det.gain * self.step_s, pieces, x, pred._ub,
                                   row0, k_stack, zref, lo, hi, pz, pw, self._cmd_terms, self.mode is CommandMode.RATES,
                                   d, x0, z, w, ur, cmd, kr, delta)
            flag = flags & 3
            if detect:
                det.note(flags >> 2)
            self.last_disturbance = d if det.active else self._zero4
            res = mpc.finish_fixed_step(flag, z, w, t0, delta, cterms)
            if not (flag == 1 and mpc.unconstrained_shortcut):
                ur = cmd = None
        else:
            # Algorithm 2: residual of the one-step prediction on [z_dot, p, q, r]
            if detect:
                xp = np.empty(N_STATES)
                _nb_propagate(dpieces, self._prev_x, dub, drow0, xp)
                resid[:] = (x[4:8] - xp[4:8]) * inv_win
                self.detector.update(resid)
            if self.detector.active:
                dist = self.detector.prediction_term(self.step_s)
                self.last_disturbance = dist
            else:
                dist = None  # no disturbance term: the plain QP
                self.last_disturbance = self._zero4
            # eq. 8-11: state when the new command takes effect
            if self.delay_compensation:
                x0 = self.predictor.predict(prop, x, t_meas, t_s + self.input_delay_s)
            else:
                x0 = x
            res = self.mpc.solve(x0, ref if traj is None else traj, disturbance=dist,
                                 mode="fixed" if model is None else "relinearised", model=model, u_ref=u_ref)
        self._prev_x, self._prev_t, self._prev_tau = x, t_meas, tau
        step_time = time.perf_counter() - t0
        deadline = self.params.mpc.max_solve_time_s  # None: no wall-clock deadline (simulation)
        if res.ok and deadline is not None and step_time > deadline:
            res = MpcResult(np.full((self.mpc.horizon, 4), np.nan), np.full((self.mpc.horizon, N_STATES), np.nan),
                            QpStatus.TIME_OUT, False, res.solve_time_s, res.iterations,
                            detail=f"{step_time * 1e6:.0f} us")
            ur = cmd = None
        if ur is not None:  # fast path: the plan is fine and its first input and Tm rates are finite
            self._plan, self._plan_t = res, t_s
            u0 = ur[:4]
            cmd = (Command(self.mode, cmd[1:], float(cmd[0])) if cmd is not None
                   else self._command(u0, ur[4:], x0))
        else:
            u0, rates = self._choose(t_s, res)
            cmd = self._command(u0, rates, x0)
        self.predictor.record(t_s, u0)
        self.predictor.prune(t_s)
        self.stats.solve_times_s.append(time.perf_counter() - t0)
        self._last = cmd
        return cmd

    # ----- helpers ---------------------------------------------------------------------------------
    def _detector_window(self, prop: SegmentPropagator, t_meas: float, tau: np.ndarray | None
                         ) -> tuple[np.ndarray, np.ndarray, int]:
        """``(pieces, inputs, row0)`` of the detector's one-step prediction over [previous measurement, now]:
        the command buffer's thrust and, when the flight controller reports them, the torques it applied (mean
        of the previous and the current report) in place of the MPC's planned torques."""
        pred = self.predictor
        pieces, row0 = pred.window(prop, self._prev_t, t_meas)
        if tau is None or self._prev_tau is None or pieces.shape[0] == 0:
            return pieces, pred._ub, row0
        n = pieces.shape[0]
        ub = self._det_ub if n <= self._det_ub.shape[0] else np.empty((n, 4))
        ub[:n] = pred._ub[row0:row0 + n]
        avg = self._tau_avg
        np.add(tau, self._prev_tau, out=avg)
        avg *= 0.5
        ub[:n, 1:4] = avg
        return pieces, ub, 0

    def _choose(self, t_s: float, res: MpcResult) -> tuple[np.ndarray, np.ndarray]:
        """(wrench u0 (4,), desired body rates (3,)) from the solve, the shifted previous plan or hover."""
        la = self.lookahead
        if res.ok:
            ur = res.input_and_rates(la - 1)  # u0 and Tm's rates (eq. 13) in one product
            if math.isfinite(ur.dot(ur)):
                self._plan, self._plan_t = res, t_s
                return ur[:4], ur[4:]
        self.stats.fallbacks += 1
        if self._plan is not None:
            k = int(math.floor((t_s - self._plan_t) / self.step_s + 1e-9))
            n = self._plan.plan.shape[0]
            if 0 <= k < n:
                self.stats.log(t_s, f"mpc fallback: {res.reason}; previous plan shifted by {k} step(s)")
                return self._finite_or_hover(t_s, self._plan.plan[k].copy(),
                                             self._tm_rates(self._plan, min(k + la - 1, n - 1)))
        self.stats.log(t_s, f"mpc fallback: {res.reason}; safe hover")
        return self.u_hover.copy(), np.zeros(3)

    def _finite_or_hover(self, t_s: float, u0: np.ndarray, rates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if math.isfinite(u0.dot(u0) + rates.dot(rates)):
            return u0, rates
        self.stats.log(t_s, "non-finite command replaced by hover")
        return self.u_hover.copy(), np.zeros(3)

    @staticmethod
    def _tm_rates(res: MpcResult, k: int) -> np.ndarray:
        """eq. 13 Tm: body rates the plan's torques reach at prediction step k + 1 (disturbance term excluded:
        Tm converts the MPC's inputs; rejecting the actual disturbance is the inner rate loop's job)."""
        return res.rates_at(k, include_disturbance=False)

    def _command(self, u0: np.ndarray, rates: np.ndarray, x_at: np.ndarray) -> Command:
        """Build an in-limit command from the chosen (finite) wrench and rates (:func:`_nb_command`: tilt
        compensation with the fixed level model, whose thrust is the vertical component, as control.pid does)."""
        out = np.empty(4)
        _nb_command(np.asarray(u0, dtype=float), np.asarray(rates, dtype=float), np.asarray(x_at, dtype=float),
                    self._cmd_terms, self.mode is CommandMode.RATES, out)
        return Command(self.mode, out[1:], float(out[0]))

    def _hover_command(self) -> Command:
        return Command(self.mode, np.zeros(3), float(self.params.vehicle.hover_thrust_n))

    def switches(self) -> dict[str, bool]:
        """The mechanism switches in effect (for the CLI JSON)."""
        return {"delay_compensation": self.delay_compensation, "suppression": self.suppression,
                "preview": self.preview,
                "relinearize": self.relinearize, "voltage_compensation": self.voltage_compensation,
                "terminal_cost": self.mpc.terminal_cost}
