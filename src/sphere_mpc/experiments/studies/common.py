"""What every study shares: controller specs, sizes (:class:`StudyConfig`), the :class:`Context`, trials,
result access, plotting helpers, the :class:`Study` base and the claim-row helpers."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...params import Params
from .. import stats
from ..report import Section
from ..runner import Trial
from ..trials import params_as_dict

#: Applied to every trial's parameters. The MPC-PID treats a solve slower than ``mpc.max_solve_time_s``
#: (wall clock) as a time-out and falls back: right in real-time flight, but in a simulation it makes the
#: result depend on the machine's load at that instant (and on the executor), so the study lifts the
#: deadline. Computation time is not part of the simulated loop; fallbacks for other reasons still count.
SIM_OVERRIDES: dict[str, Any] = {"mpc": {"max_solve_time_s": 10.0}}

SEED_TABLE4 = 10_000
SEED_ARPI = 20_000
SEED_SINGLE = 30_000


@dataclass(frozen=True)
class ControllerSpec:
    """A controller as the studies name it: ``make_controller`` kind, switches, parameter overrides."""

    label: str
    kind: str
    switches: Mapping[str, Any] = field(default_factory=dict)
    overrides: Mapping[str, Any] = field(default_factory=dict)  # TOML-form, merged onto the params
    #: the label of the controller this spec varies (its colour in the figures); None: its own label
    base: str | None = None
    #: a mechanism of ``base`` switched off (drawn dashed beside it)
    ablation: bool = False

    @property
    def color_label(self) -> str:
        return self.base or self.label


PID = ControllerSpec("PID", "pid")
MPC_PID = ControllerSpec("MPC-PID", "mpc-pid")
#: the MPC-PID with its reference held over the horizon (the reading before issue 10; Algorithm 2 line 14 off)
MPC_PID_NO_PREVIEW = ControllerSpec("MPC-PID, no preview", "mpc-pid", {"preview": False}, base="MPC-PID",
                                    ablation=True)
#: the Table III PID given what the preview gives the MPC, in a PID's form (registry ``pid-ff``): not the paper's
PID_FF = ControllerSpec("PID, reference feedforward", "pid-ff")
TUNED_LABEL = "PID (tuned)"


@dataclass(frozen=True)
class StudyConfig:
    """Sizes and durations of every study (``--quick`` shrinks them; the studies stay the same)."""

    quick: bool = False
    table4_trials: int = 20
    arpi_trials: int = 50
    tracking_s: float = 12.0
    step_s: float = 3.0
    disturbance_s: float = 4.0
    voltage_s: float = 60.0
    voltage_soc_initial: float = 0.35
    step_deg: float = 30.0
    tracking_deg: float = 30.0  # random-steps profile: targets uniform in +-30 deg (the paper's 30 deg step)
    #: Table IV's trajectory (sim.scenarios: "fixed" = one 10-15 deg profile for every trial, "random-steps")
    tracking_profile: str = "fixed"
    #: seeded initial-state spread of the Table IV trials (SD per axis): the seeds vary it, noise and gusts
    tracking_initial_attitude_sd_deg: float = 1.0
    tracking_initial_rate_sd_deg_s: float = 5.0
    delay_steps: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    delay_step_s: float = 0.010  # one outer-loop control period (100 Hz)
    fig8_delay_steps: int = 5
    disturbance_rate_deg_s: float = 120.0
    tune_budget: int = 48
    tune_batch: int = 4  # fixed (not the worker count): the optimiser's path must not depend on it
    tune_seeds: tuple[int, ...] = (1, 2, 3)
    tune_seed: int = 7
    #: seeds of the single-scenario studies (step, delay, disturbance and the claims' own studies): the first
    #: one is drawn in the figures, all of them give the paired intervals of the claims
    claim_seeds: int = 20
    collision_rate_deg_s: float = 260.0  # Fig. 14: turns the attitude by 30 deg (measured, MPC-PID, paper-corrected)
    collision_s: float = 8.0  # long enough for the slowest (PID under delay, ~4.3 s) to return: no censoring
    loss_rates: tuple[float, ...] = (0.0, 0.1, 0.3, 0.5)
    #: section V (Figs. 12-18) on the contact vehicle (MuJoCo plant); off only where a test of something else
    #: would pay for its ~170 trials
    section_v: bool = True

    def to_dict(self) -> dict[str, Any]:
        from dataclasses import asdict

        return asdict(self)


def make_config(quick: bool, trials: int | None = None) -> StudyConfig:
    if quick:
        cfg = StudyConfig(
            quick=True,
            table4_trials=4,
            arpi_trials=10,
            tracking_s=6.0,
            step_s=2.5,
            disturbance_s=3.0,
            voltage_s=20.0,
            voltage_soc_initial=0.2,
            tune_budget=8,
            tune_seeds=(1, 2),
            claim_seeds=6,
            collision_s=6.0,
            loss_rates=(0.0, 0.3),
        )
    else:
        cfg = StudyConfig()
    if trials is not None:
        from dataclasses import replace

        cfg = replace(cfg, table4_trials=trials, arpi_trials=trials)
    return cfg


@dataclass
class Context:
    cfg: StudyConfig
    sets: list[Params]  # the main set first; Table IV and the claims also run on the others
    available: set[str]  # controller kinds make_controller knows
    tuned: dict[str, dict[str, Any]] = field(default_factory=dict)  # set name -> TOML-form override
    notes: list[str] = field(default_factory=list)

    @property
    def main(self) -> Params:
        return self.sets[0]

    def tuned_spec(self, params: Params) -> ControllerSpec | None:
        ov = self.tuned.get(params.name)
        return ControllerSpec(TUNED_LABEL, "pid", {}, ov) if ov is not None else None

    def comparison(self, params: Params) -> list[ControllerSpec]:
        """PID (Table III), PID (tuned) if tuned, MPC-PID: the three the paper's claims compare."""
        specs = [PID, self.tuned_spec(params), MPC_PID]
        return [s for s in specs if s is not None and s.kind in self.available]


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def make_trial(
    study: str,
    label: str,
    params: Params,
    spec: ControllerSpec,
    scenario: Mapping[str, Any],
    seed: int,
    series: bool = False,
    *,
    plant: str = "rigid",
    scene: str | None = None,
) -> Trial:
    return Trial(
        study=study,
        label=f"{label}|{spec.label}",
        params_name=params.name,
        params=merge(merge(params_as_dict(params), SIM_OVERRIDES), spec.overrides),
        controller=spec.kind,
        switches=dict(spec.switches),
        scenario=dict(scenario),
        seed=seed,
        series=series,
        plant=plant,
        scene=scene,
    )


def _nan() -> float:
    return float("nan")


def num(r: Mapping[str, Any] | None, key: str) -> float:
    """A number from a result, NaN if the run failed or did not report it."""
    if not r or not r.get("ok", True):
        return _nan()
    v = r.get(key)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else _nan()


def mean_sd(xs: Sequence[float]) -> tuple[float, float, int]:
    a = np.array([x for x in xs if math.isfinite(x)])
    if a.size == 0:
        return _nan(), _nan(), 0
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0, int(a.size)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


COLORS = {"PID": "tab:red", TUNED_LABEL: "tab:orange", "MPC-PID": "tab:blue",
          "MPC-PID, Tm look-ahead 1 step": "tab:purple", "MPC-PID, no preview": "tab:cyan",
          "PID, reference feedforward": "tab:brown"}


def _color(label: str) -> str | None:
    return COLORS.get(label)


def arpi_boxplot(specs: Sequence[Any], vals: Mapping[str, Sequence[float]], title: str):
    """The ARPI figure of the free-air and the ground study: a box per controller with its trials as dots."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    data = [[v for v in vals[s.label] if math.isfinite(v)] for s in specs]
    ax.boxplot(data, tick_labels=[s.label for s in specs], showmeans=True)
    rng = np.random.default_rng(0)  # horizontal jitter of the dots only
    for j, d in enumerate(data):
        ax.scatter(j + 1 + rng.uniform(-0.12, 0.12, len(d)), d, s=10, alpha=0.6, color=_color(specs[j].label))
    ax.set_ylabel("ARPI = amplitude / IAE (1/s)")
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    return fig


def _series(r: Mapping[str, Any] | None) -> dict[str, np.ndarray] | None:
    if not r or not r.get("ok", True) or "series" not in r:
        return None
    return {k: np.array([np.nan if x is None else x for x in v], dtype=float) for k, v in r["series"].items()}


class Study:
    """Base: a named study with its trials, its summary (tables, figures) and its claims; ``numbers`` holds
    what :meth:`summary` measured for :meth:`claims`."""

    name = "study"
    title = "study"

    def __init__(self, ctx: Context) -> None:
        self.ctx = ctx
        self.numbers: dict[str, Any] = {}

    def trials(self) -> list[Trial]:
        raise NotImplementedError

    def summary(self, results: list[dict[str, Any]]) -> Section:
        raise NotImplementedError

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        """The claims this study tests, from ``numbers`` (filled by :meth:`summary`), as claim rows."""
        return []


#: the resolution of a comparison: a difference whose whole interval lies within +-this fraction of the
#: reference value is no effect worth the name (a claimed improvement "does not hold"; a claimed effect of a
#: plant factor is "not testable" in this model). Chosen before the interval verdicts were computed.
MATERIAL_FRACTION = 0.02

DEFAULT_READING = "default"
#: a row's verdict without the resolution rule (significance only): :func:`expand_readings` adds it as a second
#: row where it differs. The resolution rule (a difference wholly within +-2 % is no effect) was made the
#: default after seeing a 5 ms "improvement" in recovery time hold on significance alone, so both are shown.
ALT_KEY = "_without_resolution"
READING_RESOLUTION = "with the 2 % resolution (default)"
READING_SIGNIFICANCE = "significance only (no resolution; the first rule, shown because it moves this verdict)"


def expand_readings(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows with their significance-only twin where that reading gives another verdict (the helper key is
    dropped from every row)."""
    out = []
    for r in rows:
        r = dict(r)
        alt = r.pop(ALT_KEY, None)
        if alt and alt.get("verdict") != r.get("verdict"):
            base = r.get("reading", DEFAULT_READING)
            r["reading"] = f"{base}; {READING_RESOLUTION}"
            out += [r, {**r, **alt, "reading": f"{base}; {READING_SIGNIFICANCE}"}]
        else:
            out.append(r)
    return out


def _combine(verdicts: Sequence[str]) -> str:
    """A family's verdict: holds when every member holds, does not hold when any does not, else inconclusive."""
    if verdicts and all(v == stats.HOLDS for v in verdicts):
        return stats.HOLDS
    if stats.DOES_NOT_HOLD in verdicts:
        return stats.DOES_NOT_HOLD
    return stats.INCONCLUSIVE


def _clearly_less(a: float, b: float) -> bool:
    return a < b * (1.0 - MATERIAL_FRACTION)


def _smaller_or_faster(peak_a: float, peak_b: float, rec_a: float, rec_b: float) -> bool | None:
    """A deviates less than B: a clearly smaller peak, or no larger peak and a clearly faster recovery
    (one-seed comparisons only; paired claims use :func:`paired_claim`)."""
    if not all(map(math.isfinite, (peak_a, peak_b))):
        return None
    faster = math.isfinite(rec_a) and (not math.isfinite(rec_b) or _clearly_less(rec_a, rec_b))
    return _clearly_less(peak_a, peak_b) or (peak_a <= peak_b and faster)


def _verdict(ok: bool | None) -> str:
    return stats.INCONCLUSIVE if ok is None else (stats.HOLDS if ok else stats.DOES_NOT_HOLD)


def _fmt(x: float, spec: str = ".2f") -> str:
    return format(x, spec) if math.isfinite(x) else "n/a"


def _null(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def claim_row(claim: str, ref: str, paper: str, set_name: str, ours: str, ok: bool | None = None, *,
              verdict: str | None = None, ci: tuple[float, float] | None = None, unit: str = "",
              reading: str = DEFAULT_READING, testable_if: str = "", comparison: str = "", n: int | None = None,
              method: str = "") -> dict[str, Any]:
    """One row of the claims table. ``verdict`` (one of :data:`~..stats.VERDICTS`) wins over ``ok`` (the old
    boolean form: True holds, False does not hold, None inconclusive); ``ci`` is the interval of the compared
    difference in ``unit`` (None: no interval applies); ``testable_if`` says what would make a not-testable
    claim testable."""
    v = verdict if verdict is not None else _verdict(ok)
    if v not in stats.VERDICTS:
        raise ValueError(f"unknown verdict {v!r}")
    lo, hi = ci if ci is not None else (math.nan, math.nan)
    return {"claim": claim, "paper ref": ref, "paper says": paper, "params": set_name, "ours": ours,
            "verdict": v, "ci_low": _null(lo), "ci_high": _null(hi), "unit": unit, "comparison": comparison,
            "n": n, "reading": reading, "method": method, "testable_if": testable_if}


def claim_adder(rows: list[dict[str, Any]]):
    """``add(claim, ref, paper, set_name, ours, ok, **kw)``: append one :func:`claim_row` to ``rows``."""

    def add(claim: str, ref: str, paper: str, set_name: str, ours: str, ok: bool | None = None, **kw: Any) -> None:
        rows.append(claim_row(claim, ref, paper, set_name, ours, ok, **kw))

    return add


def _iv_text(iv: stats.Interval, unit: str, spec: str) -> str:
    u = f" {unit}" if unit and not unit.startswith("°") else unit
    if not iv.defined:
        return f"{_fmt(iv.mean, spec)}{u} (n = {iv.n}: no interval below {stats.MIN_N} pairs)"
    return (f"{_fmt(iv.mean, spec)}{u}, {iv.level:.1%} CI [{_fmt(iv.low, spec)}, {_fmt(iv.high, spec)}] "
            f"(n = {iv.n})")


def paired_claim(claim: str, ref: str, paper: str, set_name: str, *, a: Sequence[float], b: Sequence[float],
                 a_label: str, b_label: str, unit: str, lower_is_better: bool = True,
                 reading: str = DEFAULT_READING, margin: float | None = None, spec: str = ".2f",
                 level: float = stats.LEVEL, what: str = "") -> dict[str, Any]:
    """The row of "A is better than B" from per-seed values ``a`` and ``b`` (same seeds, same order).

    The interval is of mean(a - b) in ``unit``; better means lower when ``lower_is_better``. The verdict
    (:func:`~..stats.claim_verdict`): does not hold when the interval lies within +-``margin`` (the resolution,
    default :data:`MATERIAL_FRACTION` of |mean(b)|) or when worse, holds when better, inconclusive otherwise."""
    iv = stats.mean_interval(a, b, level)
    sign = -1.0 if lower_is_better else 1.0
    fav = stats.Interval(sign * iv.mean, *sorted((sign * iv.low, sign * iv.high)), iv.n, iv.level)
    if margin is None:
        mb = mean_sd(b)[0]
        margin = MATERIAL_FRACTION * abs(mb) if math.isfinite(mb) else 0.0
    verdict = stats.claim_verdict(fav, margin)
    comp = fav.outcome() or "no interval"
    if fav.within(margin):
        comp += ", within the resolution"
    ma, mb = mean_sd(a)[0], mean_sd(b)[0]
    ours = (f"{what + ': ' if what else ''}{a_label} {_fmt(ma, spec)} vs {b_label} {_fmt(mb, spec)} {unit}; "
            f"{a_label} minus {b_label} {_iv_text(iv, unit, spec)}: {comp} (margin ±{_fmt(margin, '.3g')} {unit})")
    row = claim_row(claim, ref, paper, set_name, ours, verdict=verdict, ci=(iv.low, iv.high), unit=unit,
                    reading=reading, comparison=comp, n=iv.n, method=stats.METHOD)
    row[ALT_KEY] = {"verdict": stats.claim_verdict(fav, 0.0)}
    return row


def family_claim(claim: str, ref: str, paper: str, set_name: str, *,
                 pairs: Mapping[str, tuple[Sequence[float], Sequence[float]]], unit: str,
                 lower_is_better: bool = True, reading: str = DEFAULT_READING, spec: str = ".2f",
                 what: str = "") -> dict[str, Any]:
    """"A is better than B in every condition": one paired comparison per condition (``pairs``: condition ->
    (a, b)) at the Bonferroni level; holds when every one holds, does not hold when any does not, else
    inconclusive. The interval shown is, among the conditions that decide the verdict, the one whose favourable
    bound is weakest."""
    level = stats.family_level(len(pairs))
    sub = {c: paired_claim(claim, ref, paper, set_name, a=a, b=b, a_label="a", b_label="b", unit=unit,
                           lower_is_better=lower_is_better, level=level, spec=spec)
           for c, (a, b) in pairs.items()}
    verdict = _combine([r["verdict"] for r in sub.values()])
    alt = _combine([r[ALT_KEY]["verdict"] for r in sub.values()])

    def weakness(r: dict[str, Any]) -> float:  # the favourable end nearest to (or beyond) zero
        bound = r["ci_high"] if lower_is_better else r["ci_low"]
        if bound is None:
            return math.inf
        return bound if lower_is_better else -bound

    deciding = [c for c in sub if sub[c]["verdict"] == verdict]  # the members that give the family its verdict
    worst = max(deciding, key=lambda c: weakness(sub[c])) if deciding else None
    parts = []
    for c, r in sub.items():
        lo, hi = r["ci_low"], r["ci_high"]
        iv = f"[{_fmt(lo if lo is not None else math.nan, spec)}, {_fmt(hi if hi is not None else math.nan, spec)}]"
        parts.append(f"{c} {iv} {r['comparison']}")
    ours = (f"{what + ': ' if what else ''}difference per condition ({unit}, Bonferroni {level:.2%} each): "
            + "; ".join(parts))
    w = sub[worst] if worst is not None else {"ci_low": None, "ci_high": None, "n": 0, "comparison": ""}
    ci = tuple(math.nan if x is None else x for x in (w["ci_low"], w["ci_high"]))
    row = claim_row(claim, ref, paper, set_name, ours, verdict=verdict, ci=ci, unit=unit, reading=reading,
                    comparison=f"weakest: {worst} {w['comparison']}" if worst else "", n=w["n"],
                    method=stats.METHOD)
    alt_deciding = [c for c in sub if sub[c][ALT_KEY]["verdict"] == alt]
    aw = sub[max(alt_deciding, key=lambda c: weakness(sub[c]))] if alt_deciding else w
    row[ALT_KEY] = {"verdict": alt, "ci_low": aw["ci_low"], "ci_high": aw["ci_high"], "n": aw["n"]}
    return row


def factor_claim(claim: str, ref: str, paper: str, set_name: str, *, levels: Mapping[str, Sequence[float]],
                 unit: str, rises: bool = True, reading: str = DEFAULT_READING, spec: str = ".2f",
                 factor: str = "the factor") -> dict[str, Any]:
    """"The quantity rises (falls) monotonically with a plant factor": ``levels`` in increasing order of the
    factor, each with per-seed values on the same seeds. Not testable when the effect of the whole range (last
    level minus first) has its interval within +-:data:`MATERIAL_FRACTION` of the first level's mean: the model
    barely responds to the factor, so it cannot test the claim. Otherwise every consecutive step is a paired
    comparison at the Bonferroni level (the interval shown is the weakest step's)."""
    names = list(levels)
    base = mean_sd(levels[names[0]])[0]
    resolution = MATERIAL_FRACTION * abs(base) if math.isfinite(base) else 0.0
    whole = stats.mean_interval(levels[names[-1]], levels[names[0]])
    means = " -> ".join(f"{_fmt(mean_sd(levels[c])[0], spec)}" for c in names)
    steps = {f"{names[i]} -> {names[i + 1]}": (levels[names[i + 1]], levels[names[i]]) for i in range(len(names) - 1)}
    row = family_claim(claim, ref, paper, set_name, pairs=steps, unit=unit, lower_is_better=not rises,
                       reading=reading, spec=spec)
    row["ours"] = f"{' -> '.join(names)}: {means} {unit}; consecutive steps: " + row["ours"].split(": ", 1)[1]
    if whole.within(resolution):  # the significance-only reading has no "not testable": it keeps the steps' verdict
        ours = (f"{' -> '.join(names)}: {means} {unit}; {names[-1]} minus {names[0]} {_iv_text(whole, unit, spec)}, "
                f"within the resolution ±{_fmt(resolution, '.3g')} {unit}")
        nt = claim_row(claim, ref, paper, set_name, ours, verdict=stats.NOT_TESTABLE, ci=(whole.low, whole.high),
                       unit=unit, reading=reading, comparison=stats.INDISTINGUISHABLE, n=whole.n,
                       method=stats.METHOD,
                       testable_if=f"a plant in which {factor} moves the measured quantity by more than "
                                   f"{MATERIAL_FRACTION:.0%} (e.g. a translational-rotational coupling of drag, "
                                   "or a flight with larger speeds)")
        alt = row[ALT_KEY]
        nt[ALT_KEY] = {**alt, "ours": row["ours"], "testable_if": "", "comparison": row["comparison"]}
        return nt
    return row


def not_testable_row(claim: str, ref: str, paper: str, set_name: str, why: str, testable_if: str,
                     reading: str = DEFAULT_READING) -> dict[str, Any]:
    """A claim this model or study cannot test: ``why`` in the row, and what would make it testable."""
    return claim_row(claim, ref, paper, set_name, why, verdict=stats.NOT_TESTABLE, reading=reading,
                     testable_if=testable_if)


def tracking_scenario(cfg: StudyConfig) -> dict[str, Any]:
    """Table IV's baseline tracking scenario (TOML form): the configured profile on roll, seeded initial state."""
    return {"kind": "tracking", "axis": "roll", "angle_deg": cfg.tracking_deg, "duration_s": cfg.tracking_s,
            "tracking_profile": cfg.tracking_profile,
            "initial_attitude_sd_deg": cfg.tracking_initial_attitude_sd_deg,
            "initial_rate_sd_deg_s": cfg.tracking_initial_rate_sd_deg_s}
