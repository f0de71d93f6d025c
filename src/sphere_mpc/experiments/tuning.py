"""A fair baseline: the cascaded PID tuned by an optimiser on training trials, against Table IV's cost.

* Search space: multiplicative factors on the roll axis's Table III gains (the axis every study commands),
  angle loop (kp, ki, kd) and rate loop (kp, ki, kd), each log-uniform in [1/5, 5]. The first candidate is
  Table III itself (all factors 1), so the tuned PID is never worse than the paper's on the training set.
* Cost: mean angle RMSE (deg) of the baseline Table IV tracking scenario over the training seeds
  (``StudyConfig.tune_seeds``, 1-99: disjoint from every evaluation seed, which start at 10000). A failed or
  non-finite run costs ``FAILED_COST``.
* Optimiser: Optuna's TPE sampler with a fixed seed, ``tune_budget`` candidates, asked ``tune_batch`` at a
  time (a constant, not the worker count, so the optimiser's path and result are the same for every
  executor). Every candidate's runs are ordinary trials in the store: a rerun replays the optimisation from
  the cache without simulating anything, and ``DIR/tuning/<params>.json`` records the result.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ..atomic import atomic_write_text
from ..params import Params
from .runner import Trial
from .studies import TABLE4_ROWS, ControllerSpec, StudyConfig, make_trial
from .studies.common import tracking_scenario

FAILED_COST = 90.0  # deg: what a diverged or failed training run costs
FACTOR_RANGE = (0.2, 5.0)
GAIN_NAMES = ("angle_kp", "angle_ki", "angle_kd", "rate_kp", "rate_ki", "rate_kd")
AXIS = 0  # roll


def training_scenario(cfg: StudyConfig) -> dict[str, Any]:
    """The Table IV baseline tracking scenario (the same cost the evaluation reports)."""
    return {**tracking_scenario(cfg), **TABLE4_ROWS["baseline"]}


def gains_override(params: Params, factors: dict[str, float]) -> dict[str, Any]:
    """TOML-form override of pid.angle_gains / pid.rate_gains (Table III scale, x1000) for ``factors``."""
    def scaled(gains, prefix: str) -> list[list[float]]:
        out = []
        for i, g in enumerate(gains):
            row = [g.kp * 1000, g.ki * 1000, g.kd * 1000]
            if i == AXIS:
                row = [row[0] * factors[f"{prefix}_kp"], row[1] * factors[f"{prefix}_ki"],
                       row[2] * factors[f"{prefix}_kd"]]
            out.append([float(f"{x:.10g}") for x in row])
        return out

    return {"pid": {"angle_gains": scaled(params.pid.angle_gains, "angle"),
                    "rate_gains": scaled(params.pid.rate_gains, "rate")}}


@dataclass
class TuningResult:
    params_name: str
    factors: dict[str, float]
    override: dict[str, Any]
    best_cost_deg: float
    table3_cost_deg: float
    history: list[dict[str, Any]]  # per candidate: number, factors, cost
    budget: int
    seeds: list[int]

    def to_dict(self) -> dict[str, Any]:
        return {"params": self.params_name, "factors": self.factors, "override": self.override,
                "best_cost_deg": self.best_cost_deg, "table3_cost_deg": self.table3_cost_deg,
                "budget": self.budget, "training_seeds": self.seeds, "history": self.history,
                "search_space": {n: list(FACTOR_RANGE) for n in GAIN_NAMES}, "sampler": "optuna TPESampler"}


def _cost(results: Sequence[dict[str, Any]]) -> float:
    vals = []
    for r in results:
        v = r.get("rmse_deg") if r.get("ok", True) else None
        vals.append(float(v) if isinstance(v, int | float) and math.isfinite(v) else FAILED_COST)
    return float(sum(vals) / len(vals)) if vals else FAILED_COST


def tune_pid(sets: Sequence[Params], cfg: StudyConfig,
             evaluate: Callable[[list[Trial], str], list[dict[str, Any]]]) -> dict[str, TuningResult]:
    """Tune the PID for every parameter set. ``evaluate(trials, desc)`` runs trials (through the store).

    The sets are tuned side by side: each round asks every set's study for ``tune_batch`` candidates and
    evaluates all their trials in one parallel batch.
    """
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    studies = {}
    for p in sets:
        sampler = optuna.samplers.TPESampler(seed=cfg.tune_seed)
        st = optuna.create_study(direction="minimize", sampler=sampler)
        st.enqueue_trial({n: 1.0 for n in GAIN_NAMES})  # Table III itself first
        studies[p.name] = (p, st)
    history: dict[str, list[dict[str, Any]]] = {p.name: [] for p in sets}
    scenario = training_scenario(cfg)
    done = 0
    while done < cfg.tune_budget:
        batch = min(cfg.tune_batch, cfg.tune_budget - done)
        asked: list[tuple[str, Any, dict[str, float], list[Trial]]] = []
        for name, (p, st) in studies.items():
            for _ in range(batch):
                ot = st.ask()
                factors = {n: float(ot.suggest_float(n, *FACTOR_RANGE, log=True)) for n in GAIN_NAMES}
                spec = ControllerSpec("PID (candidate)", "pid", {}, gains_override(p, factors))
                trials = [make_trial("tuning", f"cand{ot.number}", p, spec, scenario, s)
                          for s in cfg.tune_seeds]
                asked.append((name, ot, factors, trials))
        flat = [t for a in asked for t in a[3]]
        res = evaluate(flat, f"tuning PID ({done + batch}/{cfg.tune_budget})")
        k = 0
        for name, ot, factors, trials in asked:
            c = _cost(res[k:k + len(trials)])
            k += len(trials)
            studies[name][1].tell(ot, c)
            history[name].append({"number": ot.number, "cost_deg": c, **factors})
        done += batch
    out = {}
    for name in studies:
        p = studies[name][0]
        best = min(history[name], key=lambda h: (h["cost_deg"], h["number"]))
        factors = {n: best[n] for n in GAIN_NAMES}
        out[name] = TuningResult(name, factors, gains_override(p, factors), best["cost_deg"],
                                 history[name][0]["cost_deg"], history[name], cfg.tune_budget,
                                 list(cfg.tune_seeds))
    return out


def save_tuning(result: TuningResult, path) -> None:
    atomic_write_text(path, json.dumps(result.to_dict(), indent=1) + "\n")
