"""``sphere-mpc reproduce``: tune the fair baseline, run every study's trials, write the report.

Order: (1) the PID tuning rounds (their trials go through the same store); (2) all studies' trials in one
parallel batch; (3) the summaries, the claims table and the report, read from the stored results only.
"""

from __future__ import annotations

import os
import platform
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..control.mpc import qp_solver_build
from ..errors import PhysicsWarning
from ..params import Params, load_params, params_to_toml
from .report import Figure, Report, Section, Table, claims_section, figure_png, git_commit, write_report
from .runner import Executor, RunStats, Trial, TrialStore, code_fingerprint, run_trials
from .studies import (
    ARPI_DEFINITION,
    SECTION_V,
    SEED_ARPI,
    SEED_SECTION_V,
    SEED_SINGLE,
    SEED_TABLE4,
    SIM_OVERRIDES,
    TUNED_LABEL,
    ArpiStudy,
    CollisionStudy,
    Context,
    DelayStudy,
    DisturbanceStudy,
    LossStudy,
    StepStudy,
    Study,
    StudyConfig,
    SuppressionStudy,
    Table4Study,
    VoltageStudy,
    claims_rows,
)
from .tuning import GAIN_NAMES, TuningResult, save_tuning, tune_pid

COMPARISON_SET = "paper-table2"
#: the controllers the paper compares (registry names): each must build, or the run fails (a comparison with one
#: side missing is not the paper's)
KINDS = ("pid", "mpc-pid", "pid-ff", "mpc", "mpc-offset-free")


@dataclass
class Outcome:
    out: Path
    wall_s: float
    stats: RunStats
    report: Report
    claims: list[dict[str, Any]] = field(default_factory=list)


def probe_controllers(params: Params) -> set[str]:
    """Build every compared controller once, before any trial runs; one that cannot be built raises
    (:class:`~sphere_mpc.errors.ControllerError`, one line at the CLI) instead of leaving its claims untested."""
    from ..control import registry

    for kind in KINDS:
        registry.make_controller(kind, params)
    return set(KINDS)


def load_sets(spec: str | None) -> tuple[list[Params], list[str]]:
    notes = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PhysicsWarning)
        main = load_params(spec)
        sets = [main]
        if main.name != COMPARISON_SET:
            sets.append(load_params(COMPARISON_SET))
    notes += [str(w.message) for w in caught if issubclass(w.category, PhysicsWarning)]
    return sets, notes


def _tuning_section(ctx: Context, tuned: dict[str, TuningResult]) -> Section:
    cfg = ctx.cfg
    sec = Section(
        "Fair baseline: PID tuned by an optimiser",
        [
            f"Optuna TPE sampler (seed {cfg.tune_seed}), budget {cfg.tune_budget} candidates per "
            "parameter set, "
            f"asked {cfg.tune_batch} at a time. Cost: mean roll RMSE of the Table IV baseline tracking "
            "scenario "
            f"over training seeds {list(cfg.tune_seeds)} (disjoint from the evaluation seeds, which start at "
            f"{SEED_TABLE4}). Search: factors in [0.2, 5] (log scale) on the roll axis's Table III "
            "angle-loop and "
            "rate-loop kp, ki, kd; the first candidate is Table III itself. The MPC-PID keeps the paper's "
            "settings (it is not re-tuned)."
        ],
    )
    rows = []
    for name, r in tuned.items():
        rows.append(
            {
                "params": name,
                "training cost Table III (deg)": r.table3_cost_deg,
                "training cost tuned (deg)": r.best_cost_deg,
                **{f"x {n}": r.factors[n] for n in GAIN_NAMES},
                "tuned roll angle gains (x1000)": str(r.override["pid"]["angle_gains"][0]),
                "tuned roll rate gains (x1000)": str(r.override["pid"]["rate_gains"][0]),
            }
        )
    if rows:
        sec.tables.append(
            Table(
                "tuned_pid",
                "Tuned PID gains",
                list(rows[0]),
                rows,
                "Factors multiply Table III's roll gains; gains printed at Table III scale.",
            )
        )
        plt = _plt()
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for name, r in tuned.items():
            c = np.array([h["cost_deg"] for h in r.history])
            ax.plot(np.arange(1, c.size + 1), c, "o", ms=3, alpha=0.5, label=f"{name}: candidates")
            ax.plot(np.arange(1, c.size + 1), np.minimum.accumulate(c), "-", label=f"{name}: best so far")
        ax.set_xlabel("candidate")
        ax.set_ylabel("training cost: mean RMSE (deg)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        sec.figures.append(
            Figure(
                "tuning_pid",
                "PID tuning progress",
                figure_png(fig),
                "Each dot is one candidate's mean RMSE over the training seeds.",
            )
        )
    return sec


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def run_pipeline(
    out: Path,
    cfg: StudyConfig,
    params_spec: str | None,
    executor: Executor,
    *,
    progress: bool = True,
    command: dict[str, Any] | None = None,
) -> Outcome:
    t0 = time.perf_counter()
    out = Path(out)
    store = TrialStore(out)
    stats = RunStats()
    sets, notes = load_sets(params_spec)
    notes += list(getattr(executor, "warnings", []))
    available = probe_controllers(sets[0])
    ctx = Context(cfg=cfg, sets=sets, available=available, notes=notes)

    def evaluate(trials: list[Trial], desc: str) -> list[dict[str, Any]]:
        return run_trials(trials, store, executor, progress=progress, desc=desc, stats=stats)

    tuned: dict[str, TuningResult] = tune_pid(sets, cfg, evaluate)
    for name, r in tuned.items():
        ctx.tuned[name] = r.override
        save_tuning(r, out / "tuning" / f"{name}.json")

    per_set: dict[str, dict[str, Study]] = {}
    ordered: list[Study] = []
    for p in sets:
        st: dict[str, Study] = {
            "table4": Table4Study(ctx, p),
            "step": StepStudy(ctx, p),
            "disturbance": DisturbanceStudy(ctx, p),
            "delay": DelayStudy(ctx, p),
            "arpi": ArpiStudy(ctx, p),
        }
        if p is ctx.main:
            st["collision"] = CollisionStudy(ctx, p)
            st["loss"] = LossStudy(ctx, p)
            st["voltage"] = VoltageStudy(ctx, p)
            st["suppression"] = SuppressionStudy(ctx, p)
            for cls in SECTION_V if cfg.section_v else ():  # section V on the contact vehicle (MuJoCo plant)
                st[cls.name] = cls(ctx, p)
        per_set[p.name] = st
        ordered += list(st.values())
    trial_lists = [s.trials() for s in ordered]
    flat = [t for tl in trial_lists for t in tl]
    results = evaluate(flat, "study trials")
    sections_by: dict[int, Section] = {}
    k = 0
    for i, (s, tl) in enumerate(zip(ordered, trial_lists, strict=True)):
        sections_by[i] = s.summary(results[k : k + len(tl)])
        k += len(tl)
    claims = claims_rows(per_set)
    wall = time.perf_counter() - t0

    main = ctx.main
    order = ["step", "disturbance", "suppression", "collision", "delay", "loss", "table4", "arpi", "voltage",
             *(cls.name for cls in SECTION_V)]
    sections: list[Section] = []
    claims_sec = claims_section(claims)
    sections.append(claims_sec)
    for name in order:
        for p in sets:
            if name in per_set[p.name]:
                sections.append(sections_by[ordered.index(per_set[p.name][name])])
    sections.append(_tuning_section(ctx, tuned))

    seeds = {
        "table4": [SEED_TABLE4, SEED_TABLE4 + cfg.table4_trials - 1],
        "arpi": [SEED_ARPI, SEED_ARPI + cfg.arpi_trials - 1],
        "single_trial_figures": SEED_SINGLE,
        "claim_studies": [SEED_SINGLE, SEED_SINGLE + cfg.claim_seeds - 1],
        "section_v": SEED_SECTION_V,
        "tuning_training": list(cfg.tune_seeds),
        "optuna_sampler": cfg.tune_seed,
    }
    manifest = {
        "package": "sphere-mpc",
        "version": __version__,
        "git_commit": git_commit(),
        "code_fingerprint": code_fingerprint(),
        "qp_solver": qp_solver_build(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "command": command or {},
        "executor": executor.description,
        "wall_time_s": round(wall, 3),
        "trials": {
            "total_unique": len({t.key for t in flat}),
            "computed": stats.computed,
            "loaded": stats.loaded,
            "compute_wall_s_summed": round(stats.compute_wall_s, 3),
        },
        "study_config": cfg.to_dict(),
        "seeds": seeds,
        "parameter_sets": [p.name for p in sets],
        "params": {p.name: params_to_toml(p) for p in sets},
        "tuned_pid": {n: r.to_dict() for n, r in tuned.items()},
        "controllers_available": sorted(available),
        "notes": notes,
        "interpretations": {
            "latency": "on the link between the outer (PC) loop and the 200 Hz flight-controller loop, "
            "the same "
            "for every controller; one delay step = one 10 ms outer-loop period",
            "table4": "plant-only scaling of drag (all drag coefficients) and mass; controllers keep the "
            "nominal model",
            "arpi": ARPI_DEFINITION,
            "sim_overrides": SIM_OVERRIDES,
        },
    }
    intro = [
        f"sphere-mpc {__version__} reproduction of the simulation study of the paper (sections IV-V, "
        "Figs. 5-9 "
        "and 18, Table IV) and of its real-world experiments (section V: Fig. 12, Fig. 13, Fig. 14, Fig. 15, "
        "Fig. 16, Fig. 17 and Fig. 18, simulated on the contact vehicle: the caged body on the MuJoCo plant "
        f"backend, rolling on hardwood, lawn and gravel) on parameter set '{main.name}'"
        + (
            f", with Table IV and the claims also on '{sets[1].name}' (Table II as printed)"
            if len(sets) > 1
            else ""
        )
        + ".",
        (
            "Quick run: fewer trials and shorter flights than the full study; the studies are the same. "
            if cfg.quick
            else ""
        )
        + f"{cfg.table4_trials} trials per Table IV row and controller, "
        f"{cfg.arpi_trials} ARPI trials per controller. Wall time {wall:.1f} s on {executor.description}; "
        f"{stats.computed} trials computed, {stats.loaded} loaded from earlier runs.",
        "Every number below comes from this run's stored trials (trials/ under the output folder). The only "
        "other numbers are the paper's own, in columns labelled 'paper (real flight)'. Those are real-flight "
        "results; ours are simulation, so agreement of magnitudes is not expected, only of direction.",
        f"Controllers: PID = the dual-loop cascaded PID with Table III gains; {TUNED_LABEL} = the same "
        "PID with "
        "gains tuned by Optuna on disjoint training seeds; MPC-PID = the paper's MPC-PID with delay "
        "compensation, disturbance suppression (Algorithm 2, threshold in rad/s^2 from the residual's noise) and "
        "the reference over its horizon (Algorithm 2 line 14). Beside them, labelled as ours, not the paper's: "
        "MPC-PID, no preview (the current reference held over the horizon: the other reading of line 14); PID, "
        "reference feedforward (the PID given the same knowledge of the future reference, in a PID's form); the "
        "torque MPC and an offset-free MPC with a disturbance observer (disturbance suppression section).",
        "Simulation choices (see docs/paper-notes.md): latency sits on the link between the outer loop and the "
        "flight controller for every controller (one delay step = one 10 ms control period); Table IV scales the "
        "simulated plant only; no trial has a wall-clock solve deadline (computation time is not part of a "
        "simulation, so results do not depend on the machine's load: mpc.max_solve_time_s = "
        f"{SIM_OVERRIDES['mpc']['max_solve_time_s']:g} s in every trial, whatever the parameter file says); "
        "eq. 13's Tm takes the rate the MPC plan reaches mpc.lookahead_steps prediction steps ahead (default 2; "
        "Fig. 5 also shows 1; the manifest has the value of this run).",
        *notes,
    ]
    report = Report(
        title="sphere-mpc: does the paper's claim hold?", intro=intro, sections=sections, manifest=manifest
    )
    write_report(report, out)
    return Outcome(out=out, wall_s=wall, stats=stats, report=report, claims=claims)
