"""``sphere-mpc bench``: speed of one full MPC step against references measured in the same run.

What is timed (wall clock, ``time.perf_counter``, one core, OpenBLAS limited to one thread):

``mpc_fixed``      one whole outer-loop step of :class:`~sphere_mpc.control.mpc_pid.MpcPidController`
                   (measurement check, disturbance detector, delay prediction at 30 ms latency, condensed
                   QP with N = 20 and the per-rotor limits, Tm, command) with the fixed hover model, over
                   a few hundred states: the inputs a closed-loop 30 deg step and tracking run fed the
                   controller, then the same with random perturbations (angles, rates, kicks that fire
                   the detector). The QP goes to DAQP whenever the unconstrained minimiser violates a rotor
                   limit (``qp_constrained_fraction`` of the cycles), else that minimiser is the optimum.
``mpc_fixed_daqp`` the same with DAQP called every cycle (no unconstrained shortcut).
``mpc_fixed_qp``   the QP alone inside those steps (``LinearMPC.solve``: f, unconstrained check or DAQP).
``mpc_relin``      the same step re-linearised at the measured state every cycle (Algorithm 2 line 5).
``cvxpy``          the same QP (same H, f, bounds, captured from the fixed-model steps) through CVXPY +
                   OSQP, compiled once with ``cp.Parameter`` and warm-started; its solutions are checked
                   against DAQP's (``cvxpy_max_plan_diff``).
``osqp_direct``    the same QP through OSQP's own interface (set up once, ``q`` updated): the other compiled
                   solver considered; DAQP was chosen by this measurement.
``closed_form``    the unconstrained first move ``K z`` (one matrix-vector product): the floor.
``sim_*_rtf``      real-time factor of a 10 s closed-loop tracking simulation (PID, MPC-PID) on the rigid body.
``sim_mujoco_*``   the same on the contact backend (``sim.mujoco_plant``): ``*_rtf_flat`` / ``*_rtf_gravel`` a 10 s
                   ``ground-roll`` (10 deg roll step, the cage on the hardwood / gravel floor), ``pid_rtf_air`` the
                   tracking flight in the ``air`` scene (the backend's own cost, no contact);
                   ``*_ratio_to_rigid`` each over the same controller's rigid figure from this run;
                   ``*_contact_fraction`` the share of plant steps in contact (the run did touch the floor).

Statistics. The run is 7 rounds; each round times one pass of every controller over the same states (re-linearised:
the first 3 rounds), a seventh of the reference QPs, the closed form and one simulation of each kind (rigid and
contact backends side by side: their ratio is taken within one run), so every quantity is sampled across the whole
run. ``*_us_median`` and ``*_us_p99`` are over the states of each state's median over its passes: the cost
distribution over states, with short bursts of load from other processes rejected. The same over every sample
pooled is reported beside them (``*_pooled``). On this shared 2-core VM other tenants also make whole stretches of
seconds to minutes 1.3-1.7x slower; no statistic rejects a stretch that covers the whole run: rerun, and read
``machine.load_average_*``.

``machine.daqp_build`` says which DAQP binary ran: ``make`` rebuilds it from source for x86-64-v3 (AVX2,
FMA) when the CPU has it (``tools/build-daqp-for-host``), 1.6x faster per active-set iteration than
PyPI's baseline-x86-64 wheel; ``pip install`` alone keeps the generic wheel.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import sys
import time
from dataclasses import replace

import numpy as np

from ..control.base import Measurement
from ..control.mpc import daqp_build, limit_blas_threads
from ..control.mpc_pid import MpcPidController
from ..params import Params, load_params

LATENCY_S = 0.030


class _Recorder:
    """Controller proxy that records what the simulator feeds the controller."""

    def __init__(self, inner: MpcPidController) -> None:
        self.inner = inner
        self.name = inner.name
        self.inner_rate_gains = inner.inner_rate_gains
        self.voltage_compensation = inner.voltage_compensation
        self.stats = inner.stats
        self.calls: list[tuple[float, Measurement, np.ndarray]] = []

    def reset(self) -> None:
        self.inner.reset()
        self.stats = self.inner.stats

    def set_input_delay(self, delay_s: float) -> None:
        self.inner.set_input_delay(delay_s)

    def update(self, t_s, measurement, reference):
        self.calls.append((t_s, measurement, np.array(reference, dtype=float)))
        return self.inner.update(t_s, measurement, reference)


def _closed_loop_inputs(params: Params, n_per_run: int) -> list[tuple[float, Measurement, np.ndarray]]:
    from ..sim import Scenario, simulate

    out = []
    for sc in (Scenario(kind="step", axis="roll", angle_deg=30.0, duration_s=3.0, latency_s=LATENCY_S, seed=0),
               Scenario(kind="tracking", axis="pitch", angle_deg=30.0, duration_s=6.0, latency_s=LATENCY_S,
                        seed=1)):
        rec = _Recorder(MpcPidController(params))
        simulate(params, rec, sc)
        off = out[-1][0] + 1.0 if out else 0.0  # one increasing clock over both runs
        out.extend(_shift(c, off) for c in rec.calls[:n_per_run])
    return out


def _shift(call: tuple[float, Measurement, np.ndarray], dt_s: float) -> tuple[float, Measurement, np.ndarray]:
    t, m, ref = call
    return (t + dt_s, m._replace(t_s=m.t_s + dt_s), ref)


def _perturbed(calls, rng: np.random.Generator) -> list[tuple[float, Measurement, np.ndarray]]:
    """The same sequence with random perturbations and occasional kicks.

    The perturbation is a first-order (AR(1)) random process with a 0.1 s correlation time, as tracking
    errors and estimation errors of a disturbed flight are: attitude 1-sigma 0.05 rad (3 deg), body rates
    0.15 rad/s, altitude 3 cm, vertical rate 0.1 m/s. In 5 % of the cycles a 2 rad/s (1-sigma) rate kick is
    added on top, which fires the disturbance detector and drives the rotors into their limits.
    """
    out = []
    t_off = calls[-1][0] + 1.0
    sigma = np.array([0.05, 0.05, 0.05, 0.15, 0.15, 0.15, 0.03, 0.1])
    a = math.exp(-0.01 / 0.1)
    e = rng.normal(0.0, 1.0, 8) * sigma
    for t, m, ref in calls:
        e = a * e + math.sqrt(1.0 - a * a) * rng.normal(0.0, 1.0, 8) * sigma
        kick = rng.normal(0.0, 2.0, 3) if rng.random() < 0.05 else 0.0
        out.append((t + t_off, Measurement(t_s=m.t_s + t_off, euler_rad=m.euler_rad + e[0:3],
                                           rates_rad_s=m.rates_rad_s + e[3:6] + kick, z_m=m.z_m + e[6],
                                           vz_m_s=m.vz_m_s + e[7], voltage_v=m.voltage_v), ref))
    return out


def _time_pass(ctrl: MpcPidController, calls) -> np.ndarray:
    """Wall time of each step of one pass over ``calls`` from a reset controller (s)."""
    times = np.empty(len(calls))
    ctrl.reset()
    ctrl.set_input_delay(LATENCY_S)
    for i, (t, m, ref) in enumerate(calls):
        t0 = time.perf_counter()
        ctrl.update(t, m, ref)
        times[i] = time.perf_counter() - t0
    return times


def _per_state_us(t: np.ndarray, per_state: np.ndarray) -> tuple[float, float, float, float]:
    """``(median, p99)`` over states of ``per_state`` (each state's median over its passes ``t``), then the
    same pooled over every sample (us)."""
    return (float(np.median(per_state) * 1e6), float(np.percentile(per_state, 99) * 1e6),
            float(np.median(t) * 1e6), float(np.percentile(t, 99) * 1e6))


def _qp_instances(params: Params, calls):
    """(x0, ref, d) of every fixed-model solve in the replay, and DAQP's first moves for them."""
    ctrl = MpcPidController(params, fused=False)  # the separate steps: every solve goes through mpc.solve
    ctrl.set_input_delay(LATENCY_S)
    captured = []
    real = ctrl.mpc.solve

    def solve(x, reference, **kw):
        res = real(x, reference, **kw)
        d = kw.get("disturbance")
        captured.append((np.array(x), np.array(reference), np.zeros(4) if d is None else np.array(d),
                         res.plan.copy() if res.ok else None, res.solve_time_s))
        return res

    ctrl.mpc.solve = solve
    for t, m, ref in calls:
        ctrl.update(t, m, ref)
    return ctrl.mpc, captured


class _CvxpyQP:
    """CVXPY + OSQP on the captured QPs, compiled once with a ``cp.Parameter``. ``tight``: solved to the
    accuracy DAQP gives (eps 1e-7, polished); otherwise OSQP's defaults (eps 1e-3: faster, but plans differ
    from the optimum by ~1e-2 N)."""

    def __init__(self, mpc, tight: bool = True) -> None:
        import cvxpy as cp

        self.cp, self.mpc, self.tight = cp, mpc, tight
        g = mpc._g_stack  # f = G [x; r; d; 1]
        h = mpc._fixed["H"]
        lh = np.linalg.cholesky(h)
        self.w = cp.Variable(h.shape[0])
        self.zpar = cp.Parameter(g.shape[1])
        # 0.5 w'Hw + f'w with H = L L'
        self.prob = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(lh.T @ self.w) + (g @ self.zpar) @ self.w),
                               [self.w >= mpc._f_lo, self.w <= mpc._f_hi])

    def prepare(self, z: np.ndarray) -> None:
        self.zpar.value = z

    def solve(self) -> np.ndarray | None:
        if self.tight:
            self.prob.solve(solver=self.cp.OSQP, warm_start=True, eps_abs=1e-7, eps_rel=1e-7, max_iter=20000,
                            polishing=True)
        else:
            self.prob.solve(solver=self.cp.OSQP, warm_start=True)
        return self.w.value


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level prints to stdout (OSQP's polish messages) so ``--json`` stays one JSON object."""
    sys.stdout.flush()
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


class _OsqpQP:
    """The same QP straight through OSQP's own interface (set up once, q updated, warm-started)."""

    def __init__(self, mpc) -> None:
        import osqp
        import scipy.sparse as sp

        self.mpc = mpc
        h = sp.csc_matrix(np.triu(mpc._fixed["H"]))
        nu = h.shape[0]
        self.solver = osqp.OSQP()
        self.solver.setup(P=h, q=np.zeros(nu), A=sp.identity(nu, format="csc"), l=mpc._f_lo, u=mpc._f_hi,
                          verbose=False, eps_abs=1e-7, eps_rel=1e-7, polishing=True, warm_starting=True,
                          max_iter=20000)

    def prepare(self, z: np.ndarray) -> None:
        self.solver.update(q=self.mpc._g_stack.dot(z))

    def solve(self) -> np.ndarray | None:
        return self.solver.solve(raise_error=False).x


def _time_reference(solver, mpc, instances) -> tuple[list[float], list[float]]:
    """Wall time of ``solver.solve()`` on each captured QP (its data set by ``solver.prepare(z)`` outside the
    clock) and each plan's largest difference from DAQP's (N)."""
    times, diffs = [], []
    for x, ref, d, plan, _ in instances:
        solver.prepare(np.concatenate([x, ref, d, [1.0]]))
        t0 = time.perf_counter()
        w = solver.solve()
        times.append(time.perf_counter() - t0)
        if plan is not None and w is not None:
            diffs.append(float(np.max(np.abs(w.reshape(-1, 4) @ mpc.M.T - plan))))
    return times, diffs


def _closed_form_times(mpc, instances, repeats: int) -> np.ndarray:
    k_first, _ = mpc.unconstrained_gain()
    k_first = np.ascontiguousarray(k_first)
    zs = [np.concatenate([x, ref, d, [1.0]]) for x, ref, d, _, _ in instances]
    times = []
    for _ in range(repeats):
        for z in zs:
            t0 = time.perf_counter()
            k_first.dot(z)
            times.append(time.perf_counter() - t0)
    return np.asarray(times)


class _SimRun:
    """A closed-loop simulation with one controller on one plant backend, to be timed (JIT and the scene's
    compilation warmed up here). ``scene`` None: the compiled rigid body flying the 10 s tracking profile;
    otherwise the contact backend in that scene flying ``kind`` (``ground-roll``: a 10 deg roll step while the
    cage rests on the floor, in contact the whole run). A new backend per run, made outside the clock (what
    ``simulate`` times includes binding it: the scene's data and the placement ray casts)."""

    def __init__(self, params: Params, controller: str, duration_s: float, scene: str | None = None,
                 kind: str = "tracking") -> None:
        from ..control import make_controller
        from ..sim import Scenario, simulate
        from ..sim.backends import make_plant_backend

        self.params, self.controller, self.duration_s, self.scene = params, controller, duration_s, scene
        self._make, self._simulate = make_controller, simulate
        self._plant = (lambda: None) if scene is None else (lambda: make_plant_backend("mujoco", params, scene))
        extra = {"angle_deg": 10.0} if kind == "ground-roll" else {}
        self.scenario = Scenario(kind=kind, duration_s=duration_s, seed=0, **extra)
        simulate(params, make_controller(controller, params), replace(self.scenario, duration_s=0.2),
                 plant=self._plant())  # JIT warm-up (and the scene compiled once, cached)
        self.last = None

    def wall_s(self) -> float:
        plant = self._plant()
        self.last = self._simulate(self.params, self._make(self.controller, self.params), self.scenario, plant=plant)
        return self.last.wall_time_s


#: the contact backend's runs (key suffix -> controller, scene, scenario kind)
CONTACT_SIMS = {"mujoco_pid_rtf_flat": ("pid", "hardwood", "ground-roll"),
                "mujoco_pid_rtf_gravel": ("pid", "gravel", "ground-roll"),
                "mujoco_mpc_pid_rtf_flat": ("mpc-pid", "hardwood", "ground-roll"),
                "mujoco_pid_rtf_air": ("pid", "air", "tracking")}


def _machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {}
    for mod in ("numpy", "scipy", "cvxpy", "osqp", "numba"):
        try:
            versions[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - a missing optional module is reported, not fatal
            versions[mod] = None
    try:
        from importlib.metadata import version

        versions["daqp"] = version("daqp")
    except Exception:  # noqa: BLE001
        versions["daqp"] = None
    try:  # other processes on this machine inflate every time measured here: report how busy it was
        load = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        load = None
    return {"platform": platform.platform(), "python": platform.python_version(), "cpu": cpu,
            "cpu_count": os.cpu_count(), "load_average_1_5_15min": load, "versions": versions,
            "daqp_build": daqp_build()}


def _us(a: np.ndarray) -> tuple[float, float]:
    return float(np.median(a) * 1e6), float(np.percentile(a, 99) * 1e6)


def run_bench(quick: bool = False, params: Params | None = None, samples: dict | None = None) -> dict:
    """Run the benchmark; returns the JSON-able result dict (see the module docstring). ``samples``: filled
    with the per-state step times (s) and the reference solves, for :func:`plot_bench`."""
    try:
        load0 = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        load0 = None
    limit_blas_threads(1)
    params = load_params() if params is None else params
    n_per_run = 60 if quick else 150
    repeats = 1 if quick else 7
    rng = np.random.default_rng(0)
    calls = _closed_loop_inputs(params, n_per_run)
    calls = calls + _perturbed(calls, rng)
    fixed = MpcPidController(params)
    daqp_every = MpcPidController(params)
    daqp_every.mpc.unconstrained_shortcut = False
    relin = MpcPidController(params, relinearize=True)
    mpc, instances = _qp_instances(params, calls)  # the fixed-model QPs of these steps, for the references
    inst_cvx = instances[: (40 if quick else len(instances))]
    sim_s = 2.0 if quick else 10.0
    with _quiet_stdout():
        refs = {"cvxpy": (_CvxpyQP(mpc), inst_cvx), "cvxpy_default": (_CvxpyQP(mpc, tight=False), instances),
                "osqp": (_OsqpQP(mpc), instances)}
    sims = {name: _SimRun(params, name, sim_s) for name in ("pid", "mpc-pid")}
    sims.update({key: _SimRun(params, ctrl, sim_s, scene, kind) for key, (ctrl, scene, kind) in CONTACT_SIMS.items()})
    # Round robin: every quantity is sampled in every round, so a burst of load from other processes (on this
    # VM up to seconds long, 1.3-1.7x slower) biases all of them alike and few of any one's samples.
    steps: dict[str, list[np.ndarray]] = {"fixed": [], "daqp": [], "relin": []}
    ref_t: dict[str, list[float]] = {k: [] for k in refs}
    ref_diff: dict[str, list[float]] = {k: [] for k in refs}
    sim_walls: dict[str, list[float]] = {k: [] for k in sims}
    t_cf = []
    for r in range(repeats):
        with _quiet_stdout():
            for name, (solver, inst) in refs.items():
                # a consecutive stretch of the QPs: the references warm-start as they would in flight
                lo, hi = len(inst) * r // repeats, len(inst) * (r + 1) // repeats
                times, diffs = _time_reference(solver, mpc, inst[lo:hi])
                ref_t[name] += times
                ref_diff[name] += diffs
        t_cf.append(_closed_form_times(mpc, instances, 1))
        for name, sim in sims.items():
            sim_walls[name] += [sim.wall_s() for _ in range(3 if quick else 1)]
        # one untimed pass first: the work above leaves the caches cold, a control loop runs with them warm
        _time_pass(fixed, calls)
        for name, ctrl, n_pass in (("fixed", fixed, repeats), ("daqp", daqp_every, repeats),
                                   ("relin", relin, 1 if quick else 3)):
            if r < n_pass:
                steps[name].append(_time_pass(ctrl, calls))
    t_fixed, t_daqp, t_relin = (np.vstack(steps[k]) for k in ("fixed", "daqp", "relin"))
    per_state = {k: np.median(t, axis=0) for k, t in (("fixed", t_fixed), ("daqp", t_daqp), ("relin", t_relin))}
    n_shortcut = fixed.mpc.counts["shortcut"]
    n_daqp = fixed.mpc.counts["daqp"]
    t_cvx, t_cvx_default, t_osqp = (np.asarray(ref_t[k]) for k in ("cvxpy", "cvxpy_default", "osqp"))
    cvx_diff, cvx_default_diff, osqp_diff = (max(ref_diff[k]) if ref_diff[k] else math.nan
                                             for k in ("cvxpy", "cvxpy_default", "osqp"))
    t_cf = np.concatenate(t_cf)
    out: dict = {}
    # per state: the median of its passes (other processes' interference rejected); pooled: every sample
    (out["mpc_fixed_us_median"], out["mpc_fixed_us_p99"], out["mpc_fixed_us_median_pooled"],
     out["mpc_fixed_us_p99_pooled"]) = _per_state_us(t_fixed, per_state["fixed"])
    (out["mpc_fixed_daqp_us_median"], out["mpc_fixed_daqp_us_p99"], out["mpc_fixed_daqp_us_median_pooled"],
     out["mpc_fixed_daqp_us_p99_pooled"]) = _per_state_us(t_daqp, per_state["daqp"])
    # the QP alone (LinearMPC.solve: f, unconstrained check or DAQP, result), from the capture pass
    out["mpc_fixed_qp_us_median"], out["mpc_fixed_qp_us_p99"] = _us(np.array([i[4] for i in instances]))
    (out["mpc_relin_us_median"], out["mpc_relin_us_p99"], out["mpc_relin_us_median_pooled"],
     out["mpc_relin_us_p99_pooled"]) = _per_state_us(t_relin, per_state["relin"])
    out["cvxpy_us_median"], out["cvxpy_us_p99"] = _us(t_cvx)
    # the same reference at OSQP's default tolerances: a lower bound on what CVXPY costs, stated beside it
    out["cvxpy_default_tol_us_median"], _ = _us(t_cvx_default)
    out["cvxpy_default_tol_max_plan_diff"] = cvx_default_diff
    out["speedup_vs_cvxpy_default_tol"] = out["cvxpy_default_tol_us_median"] / out["mpc_fixed_us_median"]
    out["osqp_direct_us_median"], out["osqp_direct_us_p99"] = _us(t_osqp)
    out["osqp_direct_max_plan_diff"] = osqp_diff
    n_cl = len(calls) // 2  # first half: closed-loop inputs, second half: perturbed
    out["mpc_fixed_closed_loop_us_median"] = float(np.median(per_state["fixed"][:n_cl]) * 1e6)
    out["mpc_fixed_perturbed_us_median"] = float(np.median(per_state["fixed"][n_cl:]) * 1e6)
    out["timing_passes"] = {"fixed": int(t_fixed.shape[0]), "relin": int(t_relin.shape[0])}
    out["closed_form_us_median"], _ = _us(t_cf)
    out["speedup_vs_cvxpy"] = out["cvxpy_us_median"] / out["mpc_fixed_us_median"]
    out["speedup_vs_cvxpy_daqp_every_cycle"] = out["cvxpy_us_median"] / out["mpc_fixed_daqp_us_median"]
    out["fixed_over_closed_form"] = out["mpc_fixed_us_median"] / out["closed_form_us_median"]
    out["qp_constrained_fraction"] = n_daqp / max(1, n_daqp + n_shortcut)
    out["detector_fired_cycles"] = int(fixed.detector.fire_count)
    out["fallbacks"] = int(fixed.stats.fallbacks + relin.stats.fallbacks)
    out["cvxpy_max_plan_diff"] = cvx_diff
    out["states"] = len(calls)
    out["horizon"] = params.mpc.horizon
    out["latency_ms"] = LATENCY_S * 1000.0
    # best run of each (the work is deterministic: other processes only ever add time)
    out["sim_pid_rtf"] = sim_s / min(sim_walls["pid"])
    out["sim_mpc_pid_rtf"] = sim_s / min(sim_walls["mpc-pid"])
    # the contact backend, in the same rounds as the rigid runs above (so the same load biases both)
    for key in CONTACT_SIMS:
        out[f"sim_{key}"] = sim_s / min(sim_walls[key])
        out[f"sim_{key}_contact_fraction"] = sims[key].last.counters.get("contact_fraction", 0.0)
    # each controller's contact-backend speed over its rigid speed in this run (the rigid body flies the
    # tracking profile, which it can; the contact runs roll on the floor): the cost of the cage
    out["sim_mujoco_pid_ratio_to_rigid"] = out["sim_mujoco_pid_rtf_flat"] / out["sim_pid_rtf"]
    out["sim_mujoco_pid_gravel_ratio_to_rigid"] = out["sim_mujoco_pid_rtf_gravel"] / out["sim_pid_rtf"]
    out["sim_mujoco_mpc_pid_ratio_to_rigid"] = out["sim_mujoco_mpc_pid_rtf_flat"] / out["sim_mpc_pid_rtf"]
    # the same tracking flight on both backends (air scene: no contact possible): the backend alone
    out["sim_mujoco_pid_air_ratio_to_rigid"] = out["sim_mujoco_pid_rtf_air"] / out["sim_pid_rtf"]
    out["sim_duration_s"] = sim_s
    out["quick"] = quick
    out["machine"] = _machine()
    out["machine"]["load_average_at_start"] = load0  # before this run added its own process
    if samples is not None:
        samples.update(per_state, cvxpy=t_cvx, closed_form=t_cf)
    return out


TARGETS_US = {"fixed median": 25.0, "fixed p99": 150.0, "re-linearised median": 250.0}


def plot_bench(res: dict, samples: dict, path) -> None:
    """Distribution (ECDF, log time axis) of each state's step time per mode, the CVXPY solves and the closed
    form, with the issue's targets marked; written to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..atomic import atomic_write_bytes

    fig, ax = plt.subplots(figsize=(8.0, 4.8))
    series = [("fixed model (shortcut + DAQP)", "fixed", "C0"), ("fixed model, DAQP every cycle", "daqp", "C1"),
              ("re-linearised every cycle", "relin", "C2"), ("CVXPY + OSQP, same QP", "cvxpy", "C3"),
              ("closed form K z (floor)", "closed_form", "C7")]
    for label, key, color in series:
        v = np.sort(np.asarray(samples[key]) * 1e6)
        if v.size:
            ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", color=color, label=label)
    for (name, us), ls in zip(TARGETS_US.items(), (":", "--", "-."), strict=True):
        ax.axvline(us, color="k", lw=0.8, ls=ls, label=f"target: {name} <= {us:g} us")
    ax.axhline(0.5, color="0.7", lw=0.5)
    ax.axhline(0.99, color="0.7", lw=0.5)
    ax.set_xscale("log")
    ax.set_xlabel("time per step / solve (us)")
    ax.set_ylabel("fraction of states")
    m = res["machine"]
    ax.set_title(f"MPC step: fixed {res['mpc_fixed_us_median']:.1f} / {res['mpc_fixed_us_p99']:.0f} us "
                 f"(median / p99), x{res['speedup_vs_cvxpy']:.0f} vs CVXPY\n{m['cpu']}, DAQP {m['daqp_build']}, "
                 f"load {m['load_average_at_start']}", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def add_arguments(parser) -> None:
    """Arguments of ``sphere-mpc bench``."""
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quick", action="store_true", help="fewer states and a 2 s simulation (smoke run)")
    parser.add_argument("--out", metavar="DIR", help="also write bench.json and bench.png (step-time distributions) "
                                                     "to DIR")


def main(args) -> int:
    """Entry point of ``sphere-mpc bench``; returns the exit status."""
    out_dir = getattr(args, "out", None)
    if out_dir:
        from ..atomic import atomic_write_text, ensure_output_dir

        out_dir = ensure_output_dir(out_dir)  # before the run: a bad folder must not cost a whole benchmark
    samples: dict = {}
    res = run_bench(quick=bool(getattr(args, "quick", False)), samples=samples)
    if out_dir:
        atomic_write_text(out_dir / "bench.json", json.dumps(res, indent=2) + "\n")
        plot_bench(res, samples, out_dir / "bench.png")
        print(f"bench: {out_dir / 'bench.json'}, {out_dir / 'bench.png'}", file=sys.stderr)
    if getattr(args, "json", False):
        print(json.dumps(res))
        return 0
    rows = [("MPC step, fixed model (median / p99)", f"{res['mpc_fixed_us_median']:.1f} / "
                                                      f"{res['mpc_fixed_us_p99']:.1f} us"),
            ("  same, DAQP every cycle", f"{res['mpc_fixed_daqp_us_median']:.1f} / "
                                         f"{res['mpc_fixed_daqp_us_p99']:.1f} us"),
            ("MPC step, re-linearised", f"{res['mpc_relin_us_median']:.1f} / {res['mpc_relin_us_p99']:.1f} us"),
            ("CVXPY + OSQP, same QP", f"{res['cvxpy_us_median']:.0f} us"),
            ("OSQP direct, same QP", f"{res['osqp_direct_us_median']:.0f} us"),
            ("closed-form gain (floor)", f"{res['closed_form_us_median']:.2f} us"),
            ("speed-up vs CVXPY", f"x{res['speedup_vs_cvxpy']:.0f} (DAQP every cycle "
                                  f"x{res['speedup_vs_cvxpy_daqp_every_cycle']:.0f})"),
            ("cycles with active rotor limits", f"{100 * res['qp_constrained_fraction']:.0f} %"),
            ("simulation RTF, PID / MPC-PID", f"{res['sim_pid_rtf']:.0f}x / {res['sim_mpc_pid_rtf']:.0f}x"),
            ("  contact backend, PID hardwood / gravel", f"{res['sim_mujoco_pid_rtf_flat']:.0f}x / "
                                                         f"{res['sim_mujoco_pid_rtf_gravel']:.0f}x (x"
                                                         f"{res['sim_mujoco_pid_ratio_to_rigid']:.2f} of rigid)"),
            ("  contact backend, MPC-PID hardwood", f"{res['sim_mujoco_mpc_pid_rtf_flat']:.0f}x (x"
                                                    f"{res['sim_mujoco_mpc_pid_ratio_to_rigid']:.2f} of rigid)"),
            ("  contact backend, PID tracking in air", f"{res['sim_mujoco_pid_rtf_air']:.0f}x (x"
                                                       f"{res['sim_mujoco_pid_air_ratio_to_rigid']:.2f} of rigid)"),
            ("machine", f"{res['machine']['cpu']}, load average {res['machine']['load_average_at_start']}"),
            ("DAQP build", res["machine"]["daqp_build"])]
    width = max(len(r[0]) for r in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}", file=sys.stdout)
    return 0

