"""The paper's simulation study (sections IV-V, Figs. 5-9, 18, Table IV) as seeded trials, figures and tables.

Each study is two functions: ``*_trials(ctx)`` lists its :class:`~.runner.Trial` objects (plain data) and
``*_summary(ctx, results)`` turns the stored results (in trial order) into a report section: figures,
tables and the numbers the claims table reads. Nothing here computes a result outside a trial, and no
number in a summary comes from anywhere but the trials' saved data, except the paper's own numbers
(``PAPER_TABLE4``, ``PAPER_ARPI``), which are shown in columns labelled as the paper's real-flight results.

Seeds: evaluation seeds (Table IV from 10000, ARPI from 20000, single-trial figures 30000) are disjoint
from the tuning seeds (1-99, see :mod:`.tuning`). Every row of Table IV and every controller uses the
same seeds (common random numbers: the comparison is paired).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..params import Params
from .report import Figure, Section, Table, figure_png
from .runner import Trial
from .trials import params_as_dict

# ---- the paper's own numbers (real flight, Table IV; Fig. 18) --------------------------------------
#: Table IV, angle RMSE [deg] mean and SD over 20 real-flight tracking experiments: (MPC-PID, PID)
PAPER_TABLE4: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "baseline": ((1.01, 0.58), (2.75, 1.02)),
    "+50% drag": ((2.61, 1.24), (3.94, 1.69)),
    "+100% drag": ((4.87, 3.56), (6.11, 2.32)),
    "-30% mass": ((0.81, 0.61), (1.76, 1.10)),
    "+30% mass": ((1.49, 0.64), (3.57, 1.12)),
    "10 ms latency": ((2.15, 0.26), (3.09, 0.11)),
    "30 ms latency": ((2.89, 0.16), (3.98, 0.89)),
    "50 ms latency": ((3.09, 0.69), (4.87, 1.66)),
}
#: Fig. 18 text: "consistently averaging approximately 13" (MPC-PID), "around 9" (PID); no definition given
PAPER_ARPI = {"MPC-PID": 13.0, "PID": 9.0}

#: Table IV conditions: plant-only changes (the controllers keep the nominal model)
TABLE4_ROWS: dict[str, dict[str, float]] = {
    "baseline": {},
    "+50% drag": {"drag_scale": 1.5},
    "+100% drag": {"drag_scale": 2.0},
    "-30% mass": {"mass_scale": 0.7},
    "+30% mass": {"mass_scale": 1.3},
    "10 ms latency": {"latency_s": 0.010},
    "30 ms latency": {"latency_s": 0.030},
    "50 ms latency": {"latency_s": 0.050},
}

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


PID = ControllerSpec("PID", "pid")
MPC_PID = ControllerSpec("MPC-PID", "mpc-pid")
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
    tracking_deg: float = 30.0  # tracking targets uniform in +-30 deg (the paper's 30 deg step)
    delay_steps: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    delay_step_s: float = 0.010  # one outer-loop control period (100 Hz)
    fig8_delay_steps: int = 5
    disturbance_rate_deg_s: float = 120.0
    tune_budget: int = 48
    tune_batch: int = 4  # fixed (not the worker count): the optimiser's path must not depend on it
    tune_seeds: tuple[int, ...] = (1, 2, 3)
    tune_seed: int = 7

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
          "MPC-PID, Tm look-ahead 1 step": "tab:purple"}


def _color(label: str) -> str | None:
    return COLORS.get(label)


def _series(r: Mapping[str, Any] | None) -> dict[str, np.ndarray] | None:
    if not r or not r.get("ok", True) or "series" not in r:
        return None
    return {k: np.array([np.nan if x is None else x for x in v], dtype=float) for k, v in r["series"].items()}


class Study:
    """Base: a named study with trials and a summary. ``numbers`` feeds the claims table."""

    name = "study"
    title = "study"

    def __init__(self, ctx: Context) -> None:
        self.ctx = ctx
        self.numbers: dict[str, Any] = {}

    def trials(self) -> list[Trial]:
        raise NotImplementedError

    def summary(self, results: list[dict[str, Any]]) -> Section:
        raise NotImplementedError


# ---- Fig. 5: state convergence ----------------------------------------------------------------------
class StepStudy(Study):
    name = "step"
    title = "State convergence: 30° roll step (paper Fig. 5)"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.specs = ctx.comparison(params)
        if MPC_PID in self.specs:  # eq. 13 reading: DESIGN.md's first reading (1 step) beside our default (2)
            self.specs.append(ControllerSpec("MPC-PID, Tm look-ahead 1 step", "mpc-pid", {},
                                             {"mpc": {"lookahead_steps": 1}}))

    def scenario(self) -> dict[str, Any]:
        c = self.ctx.cfg
        return {"kind": "step", "axis": "roll", "angle_deg": c.step_deg, "duration_s": c.step_s}

    def trials(self) -> list[Trial]:
        return [
            make_trial(self.name, "step30", self.params, s, self.scenario(), SEED_SINGLE, series=True)
            for s in self.specs
        ]

    def summary(self, results: list[dict[str, Any]]) -> Section:
        cols = [
            "controller",
            "rise_time_s",
            "overshoot_deg",
            "settling_time_s",
            "rmse_deg",
            "peak_rate_deg_s",
        ]
        rows = []
        for s, r in zip(self.specs, results, strict=True):
            ser = _series(r)
            peak_rate = float(np.nanmax(np.abs(ser["rate_deg_s"]))) if ser else _nan()
            rows.append(
                {
                    "controller": s.label,
                    "rise_time_s": num(r, "rise_time_s"),
                    "overshoot_deg": num(r, "overshoot_deg"),
                    "settling_time_s": num(r, "settling_time_s"),
                    "rmse_deg": num(r, "rmse_deg"),
                    "peak_rate_deg_s": peak_rate,
                }
            )
            self.numbers[s.label] = rows[-1]
        suffix = "" if self.params is self.ctx.main else f"_{self.params.name}"
        sec = Section(f"{self.title} [{self.params.name}]")
        sec.tables.append(
            Table(
                f"fig5_step{suffix}",
                f"30° roll step, {self.params.name}",
                cols,
                rows,
                "Rise time 10-90 %, overshoot beyond the target, settling into ±2 % (from the "
                "run's metrics). 'Tm look-ahead 1 step' is eq. 13 read as the rate the plan reaches one "
                "prediction step ahead; the default takes two (40 ms: the rate loop and filter lag), chosen "
                "after the one-step reading overshot.",
            )
        )
        if self.params is self.ctx.main:
            plt = _plt()
            fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
            for s, r in zip(self.specs, results, strict=True):
                ser = _series(r)
                if ser is None:
                    continue
                a1.plot(ser["t_s"], ser["angle_deg"], label=s.label, color=_color(s.label))
                a2.plot(ser["t_s"], ser["rate_deg_s"], label=s.label, color=_color(s.label))
            ser0 = next((x for x in map(_series, results) if x is not None), None)
            if ser0 is not None:
                a1.plot(ser0["t_s"], ser0["ref_deg"], "k--", lw=1, label="reference")
            a1.set_ylabel("roll (deg)")
            a2.set_ylabel("roll rate (deg/s)")
            a2.set_xlabel("time (s)")
            a1.legend()
            a1.grid(alpha=0.3)
            a2.grid(alpha=0.3)
            a1.set_title("(a) attitude angle")
            a2.set_title("(b) body rate")
            sec.figures.append(
                Figure(
                    "fig5_step",
                    "30° roll step: angle and body rate",
                    figure_png(fig),
                    f"Parameter set {self.params.name}; one seeded run per controller.",
                )
            )
        return sec


# ---- Figs. 6-7: disturbance --------------------------------------------------------------------------
class DisturbanceStudy(Study):
    name = "disturbance"
    title = "Disturbance: sudden body-rate jump during hold (paper Figs. 6-7)"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.specs = list(ctx.comparison(params))
        if "mpc-pid" in ctx.available:
            self.specs.append(ControllerSpec("MPC-PID, suppression off", "mpc-pid", {"suppression": False}))

    def scenario(self) -> dict[str, Any]:
        c = self.ctx.cfg
        return {
            "kind": "disturbance",
            "axis": "roll",
            "duration_s": c.disturbance_s,
            "disturbance_time_s": 1.0,
            "disturbance_rate_deg_s": c.disturbance_rate_deg_s,
        }

    def trials(self) -> list[Trial]:
        return [
            make_trial(self.name, "jump", self.params, s, self.scenario(), SEED_SINGLE, series=True)
            for s in self.specs
        ]

    def summary(self, results: list[dict[str, Any]]) -> Section:
        cols = ["controller", "peak_deviation_deg", "recovery_time_s", "rmse_deg"]
        rows = []
        for s, r in zip(self.specs, results, strict=True):
            rows.append(
                {
                    "controller": s.label,
                    "peak_deviation_deg": num(r, "peak_deviation_deg"),
                    "recovery_time_s": num(r, "recovery_time_s"),
                    "rmse_deg": num(r, "rmse_deg"),
                }
            )
            self.numbers[s.label] = rows[-1]
        c = self.ctx.cfg
        suffix = "" if self.params is self.ctx.main else f"_{self.params.name}"
        sec = Section(
            f"{self.title} [{self.params.name}]",
            [
                f"Level hold; at t = 1 s the roll rate jumps by {c.disturbance_rate_deg_s:g} deg/s (a "
                "collision). "
                "Peak deviation: largest |roll - reference| after the jump; recovery time: from the "
                "jump until the "
                "error last leaves ±1°."
            ],
        )
        sec.tables.append(
            Table(f"fig6_disturbance{suffix}", f"Body-rate jump, {self.params.name}", cols, rows)
        )
        if self.params is self.ctx.main:
            plt = _plt()
            fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
            for s, r in zip(self.specs, results, strict=True):
                ser = _series(r)
                if ser is None:
                    continue
                ls = "--" if "off" in s.label else "-"
                for ax in (a1, a2):
                    ax.plot(
                        ser["t_s"], ser["angle_deg"], ls, label=s.label, color=_color(s.label.split(",")[0])
                    )
            a2.set_xlim(0.9, 2.0)
            a1.set_title("(Fig. 6) response to the jump")
            a2.set_title("(Fig. 7) detail")
            for ax in (a1, a2):
                ax.set_xlabel("time (s)")
                ax.set_ylabel("roll (deg)")
                ax.grid(alpha=0.3)
            a1.legend(fontsize=8)
            sec.figures.append(
                Figure(
                    "fig6_7_disturbance",
                    "Disturbance: roll after a body-rate jump",
                    figure_png(fig),
                    "Suppression on (solid) and off (dashed) for MPC-PID.",
                )
            )
        return sec


# ---- Figs. 8-9: input delay --------------------------------------------------------------------------
class DelayStudy(Study):
    name = "delay"
    title = "Input delay (paper Figs. 8-9)"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.fig8_specs = list(ctx.comparison(params))
        if "mpc-pid" in ctx.available:
            self.fig8_specs.append(
                ControllerSpec("MPC-PID, no delay compensation", "mpc-pid", {"delay_compensation": False})
            )
        self.fig9 = "mpc-pid" in ctx.available

    def scenario(self, steps: int) -> dict[str, Any]:
        c = self.ctx.cfg
        return {
            "kind": "step",
            "axis": "roll",
            "angle_deg": c.step_deg,
            "duration_s": c.step_s,
            "latency_s": round(steps * c.delay_step_s, 9),
        }

    def trials(self) -> list[Trial]:
        c = self.ctx.cfg
        out = [
            make_trial(
                self.name,
                f"fig8_d{c.fig8_delay_steps}",
                self.params,
                s,
                self.scenario(c.fig8_delay_steps),
                SEED_SINGLE,
                series=True,
            )
            for s in self.fig8_specs
        ]
        if self.fig9:
            out += [
                make_trial(
                    self.name, f"fig9_d{d}", self.params, MPC_PID, self.scenario(d), SEED_SINGLE, series=True
                )
                for d in c.delay_steps
            ]
        return out

    def summary(self, results: list[dict[str, Any]]) -> Section:
        c = self.ctx.cfg
        n8 = len(self.fig8_specs)
        r8, r9 = results[:n8], results[n8:]
        suffix = "" if self.params is self.ctx.main else f"_{self.params.name}"
        delay_ms = c.fig8_delay_steps * c.delay_step_s * 1000
        sec = Section(
            f"{self.title} [{self.params.name}]",
            [
                f"One delay step is one outer-loop control period ({c.delay_step_s * 1000:g} ms); the "
                "latency sits on "
                "the link between the outer loop and the flight controller, the same for every controller."
            ],
        )
        cols = ["controller", "rmse_deg", "overshoot_deg", "rise_time_s", "settling_time_s"]
        rows = []
        for s, r in zip(self.fig8_specs, r8, strict=True):
            rows.append({"controller": s.label, **{k: num(r, k) for k in cols[1:]}})
            self.numbers[s.label] = rows[-1]
        sec.tables.append(
            Table(
                f"fig8_delay{suffix}",
                f"30° step with {delay_ms:g} ms input delay, {self.params.name}",
                cols,
                rows,
            )
        )
        rows9 = []
        for d, r in zip(c.delay_steps, r9, strict=False):
            rows9.append(
                {
                    "delay_steps": d,
                    "delay_ms": d * c.delay_step_s * 1000,
                    "overshoot_deg": num(r, "overshoot_deg"),
                    "rise_time_s": num(r, "rise_time_s"),
                    "settling_time_s": num(r, "settling_time_s"),
                    "rmse_deg": num(r, "rmse_deg"),
                }
            )
        self.numbers["fig9"] = rows9
        if rows9:
            sec.tables.append(
                Table(
                    f"fig9_delay_overshoot{suffix}",
                    f"MPC-PID, 30° step, delays 0-5 steps, {self.params.name}",
                    list(rows9[0]),
                    rows9,
                    "The paper: overshoot 'within 1 degree' for every delay (Fig. 9).",
                )
            )
        if self.params is self.ctx.main:
            plt = _plt()
            fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
            for s, r in zip(self.fig8_specs, r8, strict=True):
                ser = _series(r)
                if ser is not None:
                    a1.plot(
                        ser["t_s"],
                        ser["angle_deg"],
                        "--" if "no delay" in s.label else "-",
                        label=s.label,
                        color=_color(s.label.split(",")[0]),
                    )
            a1.set_title(f"(Fig. 8) {delay_ms:g} ms delay")
            cmap = plt.get_cmap("viridis")
            for i, (d, r) in enumerate(zip(c.delay_steps, r9, strict=False)):
                ser = _series(r)
                if ser is not None:
                    a2.plot(
                        ser["t_s"],
                        ser["angle_deg"],
                        color=cmap(i / max(1, len(c.delay_steps) - 1)),
                        label=f"τ = {d}",
                    )
            a2.axhline(c.step_deg + 1, color="k", lw=0.8, ls=":", label="target + 1°")
            a2.set_title("(Fig. 9) MPC-PID, delays of τ steps")
            for ax in (a1, a2):
                ax.set_xlabel("time (s)")
                ax.set_ylabel("roll (deg)")
                ax.grid(alpha=0.3)
                ax.legend(fontsize=7)
            sec.figures.append(
                Figure(
                    "fig8_9_delay",
                    "Input delay: comparison and MPC-PID for 0-5 steps",
                    figure_png(fig),
                    f"Delay step = {c.delay_step_s * 1000:g} ms.",
                )
            )
        return sec


# ---- Table IV -----------------------------------------------------------------------------------------
class Table4Study(Study):
    name = "table4"
    title = "Model uncertainty (paper Table IV)"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.specs = ctx.comparison(params)

    def scenario(self, row: str) -> dict[str, Any]:
        c = self.ctx.cfg
        return {
            "kind": "tracking",
            "axis": "roll",
            "angle_deg": c.tracking_deg,
            "duration_s": c.tracking_s,
            **TABLE4_ROWS[row],
        }

    def trials(self) -> list[Trial]:
        n = self.ctx.cfg.table4_trials
        return [
            make_trial(self.name, row, self.params, s, self.scenario(row), SEED_TABLE4 + i)
            for row in TABLE4_ROWS
            for s in self.specs
            for i in range(n)
        ]

    def summary(self, results: list[dict[str, Any]]) -> Section:
        n = self.ctx.cfg.table4_trials
        it = iter(results)
        stats: dict[str, dict[str, tuple[float, float, int]]] = {}
        raw: dict[str, dict[str, list[float]]] = {}
        for row in TABLE4_ROWS:
            stats[row], raw[row] = {}, {}
            for s in self.specs:
                raw[row][s.label] = [num(next(it), "rmse_deg") for _ in range(n)]
                stats[row][s.label] = mean_sd(raw[row][s.label])
        labels = [s.label for s in self.specs]
        paired = [lab for lab in labels if lab != "MPC-PID"] if "MPC-PID" in labels else []
        cols = ["condition"]
        for s in self.specs:
            cols += [f"{s.label} mean", f"{s.label} SD", f"{s.label} n"]
        for lab in paired:
            cols += [f"MPC-PID minus {lab}: paired mean", f"MPC-PID minus {lab}: paired SD",
                     f"MPC-PID lower than {lab} (trials)"]
        cols += [
            "lowest (ours)",
            "paper (real flight) MPC-PID mean",
            "paper (real flight) MPC-PID SD",
            "paper (real flight) PID mean",
            "paper (real flight) PID SD",
        ]
        rows = []
        for row in TABLE4_ROWS:
            d: dict[str, Any] = {"condition": row}
            for s in self.specs:
                m, sd, k = stats[row][s.label]
                d.update({f"{s.label} mean": m, f"{s.label} SD": sd, f"{s.label} n": k})
            means = {
                s.label: stats[row][s.label][0] for s in self.specs if math.isfinite(stats[row][s.label][0])
            }
            d["lowest (ours)"] = min(means, key=means.get) if means else ""
            for lab in paired:  # same seeds, so the per-seed difference removes the reference's spread
                diffs = [a - b for a, b in zip(raw[row]["MPC-PID"], raw[row][lab], strict=True)]
                m, sd, _ = mean_sd(diffs)
                wins = sum(1 for x in diffs if math.isfinite(x) and x < 0)
                d.update({f"MPC-PID minus {lab}: paired mean": m, f"MPC-PID minus {lab}: paired SD": sd,
                          f"MPC-PID lower than {lab} (trials)": f"{wins}/{len(diffs)}"})
            (pm, psd), (qm, qsd) = PAPER_TABLE4[row]
            d.update(
                {
                    "paper (real flight) MPC-PID mean": pm,
                    "paper (real flight) MPC-PID SD": psd,
                    "paper (real flight) PID mean": qm,
                    "paper (real flight) PID SD": qsd,
                }
            )
            rows.append(d)
        self.numbers = {"stats": stats, "labels": [s.label for s in self.specs]}
        fmts = {c: ".2f" for c in cols if c.endswith(("mean", "SD"))}
        fmts.update({c: ".3f" for c in cols if "paired" in c})
        suffix = "" if self.params is self.ctx.main else f"_{self.params.name}"
        name = f"table4_model_uncertainty{suffix}"
        c = self.ctx.cfg
        sec = Section(
            f"{self.title} [{self.params.name}]",
            [
                f"{n} seeded tracking trials per row and controller (seeded random roll steps within ±"
                f"{c.tracking_deg:g}°, {c.tracking_s:g} s each; the same seeds in every row and for "
                "every controller). "
                "Angle RMSE in degrees, mean ± SD over the trials (the SD is mostly the spread of the seeded "
                "references; the paired columns take the per-seed difference, which removes it). Only the "
                "plant changes: drag and mass scale the "
                "simulated vehicle, latency sits on the outer-loop link; the controllers keep the "
                "nominal model. "
                "The paper's columns are its real-flight numbers, not simulation, shown for reference only."
            ],
        )
        sec.tables.append(
            Table(
                name,
                f"Table IV: angle RMSE [deg], {self.params.name}",
                cols,
                rows,
                "ours: simulation (n = trials that completed; a run that stopped, e.g. diverged, is excluded "
                "and so counted); paper (real flight): Table IV of the paper.",
                fmts,
            )
        )
        plt = _plt()
        fig, ax = plt.subplots(figsize=(10, 4))
        x = np.arange(len(TABLE4_ROWS))
        w = 0.8 / (len(self.specs) + 2)
        for j, s in enumerate(self.specs):
            m = [stats[r][s.label][0] for r in TABLE4_ROWS]
            sd = [stats[r][s.label][1] for r in TABLE4_ROWS]
            ax.bar(
                x + (j - 1) * w,
                m,
                w,
                yerr=sd,
                capsize=2,
                label=f"{s.label} (ours, sim)",
                color=_color(s.label),
            )
        for j, (lab, idx) in enumerate((("MPC-PID", 0), ("PID", 1))):
            m = [PAPER_TABLE4[r][idx][0] for r in TABLE4_ROWS]
            ax.bar(
                x + (len(self.specs) - 1 + j) * w,
                m,
                w,
                label=f"{lab} (paper, real flight)",
                color=_color(lab),
                alpha=0.35,
                hatch="//",
                edgecolor="k",
                lw=0.3,
            )
        ax.set_xticks(x + w * (len(self.specs) - 1) / 2, list(TABLE4_ROWS), rotation=20)
        ax.set_ylabel("angle RMSE (deg)")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        ax.set_title(f"Table IV, {self.params.name}")
        sec.figures.append(
            Figure(
                f"table4_{self.params.name}",
                f"Table IV as bars, {self.params.name}",
                figure_png(fig),
                "Error bars: SD over the seeded trials. Hatched: the paper's real-flight numbers.",
            )
        )
        return sec


# ---- Fig. 18: ARPI ------------------------------------------------------------------------------------
ARPI_DEFINITION = (
    "ARPI = step amplitude / IAE, where IAE is the integral of |angle - reference| over the "
    "trial (deg s) and the amplitude is in deg: units 1/s, larger is better (a faster, more "
    "precise response integrates less error). The paper gives no formula for ARPI; this "
    "definition is ours."
)


class ArpiStudy(Study):
    name = "arpi"
    title = "ARPI distribution (paper Fig. 18)"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.specs = ctx.comparison(params)

    def amplitude_deg(self, i: int) -> float:
        """Seeded step amplitude of ARPI trial i, 10-30 deg (a fixed function of the seed)."""
        rng = np.random.default_rng(np.random.SeedSequence([SEED_ARPI + i, 0xA2B1]))
        return round(float(rng.uniform(10.0, 30.0)), 6)

    def trials(self) -> list[Trial]:
        c = self.ctx.cfg
        out = []
        for s in self.specs:
            for i in range(c.arpi_trials):
                sc = {
                    "kind": "step",
                    "axis": "roll",
                    "angle_deg": self.amplitude_deg(i),
                    "duration_s": c.step_s,
                }
                out.append(make_trial(self.name, f"arpi{i}", self.params, s, sc, SEED_ARPI + i))
        return out

    def summary(self, results: list[dict[str, Any]]) -> Section:
        n = self.ctx.cfg.arpi_trials
        vals: dict[str, list[float]] = {}
        for j, s in enumerate(self.specs):
            vals[s.label] = [num(r, "arpi") for r in results[j * n : (j + 1) * n]]
        rows = []
        for s in self.specs:
            a = np.array([v for v in vals[s.label] if math.isfinite(v)])
            m, sd, k = mean_sd(vals[s.label])
            rows.append(
                {
                    "controller": s.label,
                    "mean": m,
                    "SD": sd,
                    "median": float(np.median(a)) if a.size else _nan(),
                    "min": float(a.min()) if a.size else _nan(),
                    "max": float(a.max()) if a.size else _nan(),
                    "n": k,
                    "paper (real flight, approx.)": PAPER_ARPI.get(s.label, _nan()),
                }
            )
        self.numbers = {r["controller"]: r for r in rows}
        suffix = "" if self.params is self.ctx.main else f"_{self.params.name}"
        sec = Section(
            f"{self.title} [{self.params.name}]",
            [
                ARPI_DEFINITION,
                f"{n} seeded step trials per controller, amplitudes drawn from 10-30° by the seed (the "
                "same for every "
                "controller). Because the paper does not define ARPI, its values (about 13 and 9) and "
                "ours are not "
                "on a known common scale; only the ordering is comparable.",
            ],
        )
        sec.tables.append(
            Table(
                f"fig18_arpi{suffix}",
                f"ARPI [1/s], {self.params.name}",
                list(rows[0]) if rows else ["controller"],
                rows,
                "",
                {"mean": ".2f", "SD": ".2f", "median": ".2f", "min": ".2f", "max": ".2f"},
            )
        )
        if self.params is self.ctx.main and rows:
            plt = _plt()
            fig, ax = plt.subplots(figsize=(6.5, 4))
            data = [[v for v in vals[s.label] if math.isfinite(v)] for s in self.specs]
            ax.boxplot(data, tick_labels=[s.label for s in self.specs], showmeans=True)
            rng = np.random.default_rng(0)  # horizontal jitter of the dots only
            for j, d in enumerate(data):
                ax.scatter(
                    j + 1 + rng.uniform(-0.12, 0.12, len(d)),
                    d,
                    s=10,
                    alpha=0.6,
                    color=_color(self.specs[j].label),
                )
            ax.set_ylabel("ARPI = amplitude / IAE (1/s)")
            ax.set_title(f"ARPI over {n} trials per controller ({self.params.name})")
            ax.grid(axis="y", alpha=0.3)
            sec.figures.append(
                Figure(
                    "fig18_arpi",
                    "ARPI distribution",
                    figure_png(fig),
                    "Definition ours (the paper gives none): amplitude / IAE.",
                )
            )
        return sec


# ---- supply-voltage compensation ---------------------------------------------------------------------
class VoltageStudy(Study):
    name = "voltage"
    title = "Supply-voltage compensation with a sagging battery (eq. 12)"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.specs = []
        for base in (PID, MPC_PID):
            if base.kind in ctx.available:
                for on in (True, False):
                    self.specs.append(
                        ControllerSpec(
                            f"{base.label}, compensation {'on' if on else 'off'}",
                            base.kind,
                            {"voltage_compensation": on},
                        )
                    )

    def scenario(self) -> dict[str, Any]:
        c = self.ctx.cfg
        return {
            "kind": "tracking",
            "axis": "roll",
            "angle_deg": 10.0,
            "duration_s": c.voltage_s,
            "tracking_hold_s": [2.0, 4.0],
            "battery_soc_initial": c.voltage_soc_initial,
        }

    def trials(self) -> list[Trial]:
        return [
            make_trial(self.name, "sag", self.params, s, self.scenario(), SEED_SINGLE, series=True)
            for s in self.specs
        ]

    def summary(self, results: list[dict[str, Any]]) -> Section:
        c = self.ctx.cfg
        cols = [
            "controller",
            "rmse_deg",
            "max_error_deg",
            "altitude_drift_m",
            "voltage_start_v",
            "voltage_end_v",
        ]
        rows = [
            {"controller": s.label, **{k: num(r, k) for k in cols[1:]}}
            for s, r in zip(self.specs, results, strict=True)
        ]
        self.numbers = {r["controller"]: r for r in rows}
        sec = Section(
            f"{self.title} [{self.params.name}]",
            [
                f"A {c.voltage_s:g} s tracking flight (roll steps within ±10°) starting at state of charge "
                f"{c.voltage_soc_initial:g}: the pack's terminal voltage sags under load. With "
                "compensation the "
                "flight controller maps rotor speed to ESC duty through eq. 12 with the measured "
                "voltage; without, "
                "with the fixed calibration voltage."
            ],
        )
        sec.tables.append(
            Table(
                "voltage_compensation",
                f"Sagging battery, {self.params.name}",
                cols,
                rows,
                formats={"altitude_drift_m": ".3f", "voltage_start_v": ".2f", "voltage_end_v": ".2f"},
            )
        )
        plt = _plt()
        fig, (a1, a3, a2) = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for s, r in zip(self.specs, results, strict=True):
            ser = _series(r)
            if ser is None:
                continue
            col = _color(s.label.split(",")[0])
            ls = "-" if s.label.endswith("on") else "--"
            a1.plot(ser["t_s"], ser["angle_deg"] - ser["ref_deg"], ls, color=col, lw=0.8, label=s.label)
            if "voltage_v" in ser:
                a2.plot(ser["t_s"], ser["voltage_v"], ls, color=col, lw=0.8, label=s.label)
            if "z_m" in ser:
                a3.plot(ser["t_s"], ser["z_m"], ls, color=col, lw=0.8, label=s.label)
        a1.set_ylabel("roll error (deg)")
        a2.set_ylabel("battery voltage (V)")
        a3.set_ylabel("altitude (m)")
        a2.set_xlabel("time (s)")
        a1.legend(fontsize=7)
        for ax in (a1, a3, a2):
            ax.grid(alpha=0.3)
        sec.figures.append(
            Figure(
                "voltage_compensation",
                "Sagging battery, voltage compensation on/off",
                figure_png(fig),
                "Solid: compensation on; dashed: off.",
            )
        )
        return sec


# ---- claims ---------------------------------------------------------------------------------------------
#: A "reduces"/"less than" claim holds only when the difference exceeds this fraction: a 0.4 % change in a
#: peak is within what a different noise seed moves, not a mechanism's effect.
MATERIAL_FRACTION = 0.02


def _clearly_less(a: float, b: float) -> bool:
    return a < b * (1.0 - MATERIAL_FRACTION)


def _smaller_or_faster(peak_a: float, peak_b: float, rec_a: float, rec_b: float) -> bool | None:
    """A deviates less than B: a clearly smaller peak, or no larger peak and a clearly faster recovery."""
    if not all(map(math.isfinite, (peak_a, peak_b))):
        return None
    faster = math.isfinite(rec_a) and (not math.isfinite(rec_b) or _clearly_less(rec_a, rec_b))
    return _clearly_less(peak_a, peak_b) or (peak_a <= peak_b and faster)


def _verdict(ok: bool | None) -> str:
    return "not tested" if ok is None else ("holds" if ok else "does not hold")


def _fmt(x: float, spec: str = ".2f") -> str:
    return format(x, spec) if math.isfinite(x) else "n/a"


def claims_rows(per_set: Mapping[str, Mapping[str, Study]]) -> list[dict[str, Any]]:
    """One row per (claim, parameter set): the paper's statement, our number, holds / does not hold."""
    rows: list[dict[str, Any]] = []

    def add(claim: str, ref: str, paper: str, set_name: str, ours: str, ok: bool | None) -> None:
        rows.append(
            {
                "claim": claim,
                "paper ref": ref,
                "paper says": paper,
                "params": set_name,
                "ours": ours,
                "verdict": _verdict(ok),
            }
        )

    for set_name, st in per_set.items():
        t4: Table4Study = st["table4"]  # type: ignore[assignment]
        stats = t4.numbers.get("stats", {})
        labels = t4.numbers.get("labels", [])
        for pid_label in ("PID", TUNED_LABEL):
            if "MPC-PID" in labels and pid_label in labels:
                wins = [r for r in TABLE4_ROWS if stats[r]["MPC-PID"][0] < stats[r][pid_label][0]]
                fin = all(
                    math.isfinite(stats[r]["MPC-PID"][0]) and math.isfinite(stats[r][pid_label][0])
                    for r in TABLE4_ROWS
                )
                lost = [r for r in TABLE4_ROWS if r not in wins]
                ours = f"lower in {len(wins)}/{len(TABLE4_ROWS)} rows" + (
                    f"; not in: {', '.join(lost)}" if lost else ""
                )
                n_all = t4.ctx.cfg.table4_trials * len(TABLE4_ROWS)
                failed = {lab: n_all - sum(stats[r][lab][2] for r in TABLE4_ROWS) for lab in ("MPC-PID", pid_label)}
                if any(failed.values()):
                    ours += "; runs that did not complete (excluded from the means): " + ", ".join(
                        f"{lab} {k}" for lab, k in failed.items())
                add(
                    f"MPC-PID has a lower angle RMSE than {pid_label} in every Table IV row",
                    "Table IV, V.F",
                    "8/8 rows (real flight, vs its PID)" if pid_label == "PID"
                    else "(the paper has no tuned PID; vs its PID: 8/8 rows)",
                    set_name,
                    ours,
                    (len(wins) == 8) if fin else None,
                )
            else:
                add(
                    f"MPC-PID has a lower angle RMSE than {pid_label} in every Table IV row",
                    "Table IV",
                    "8/8",
                    set_name,
                    "controller not available",
                    None,
                )
        def paper_seq(lab: str, conds: Sequence[str]) -> str:
            idx = {"MPC-PID": 0, "PID": 1}.get(lab)
            if idx is None:
                return "yes (no tuned PID in the paper)"
            return "yes (" + " -> ".join(f"{PAPER_TABLE4[c][idx][0]:g}" for c in conds) + " deg)"

        for lab in labels:
            b = stats["baseline"][lab][0]
            d1, d2 = stats["+50% drag"][lab][0], stats["+100% drag"][lab][0]
            l1, l3, l5 = (stats[f"{x} ms latency"][lab][0] for x in (10, 30, 50))
            ok = (d1 > b and d2 > b) if all(map(math.isfinite, (b, d1, d2))) else None
            add(f"Drag increases the RMSE ({lab})", "V.F text",
                paper_seq(lab, ("baseline", "+50% drag", "+100% drag")), set_name,
                f"baseline {_fmt(b)}, +50% {_fmt(d1)}, +100% {_fmt(d2)} deg", ok)
            ok = (l1 > b and l3 > b and l5 > b) if all(map(math.isfinite, (b, l1, l3, l5))) else None
            add(f"Latency increases the RMSE ({lab})", "V.F text",
                paper_seq(lab, ("baseline", "10 ms latency", "30 ms latency", "50 ms latency")), set_name,
                f"baseline {_fmt(b)}, 10 ms {_fmt(l1)}, 30 ms {_fmt(l3)}, 50 ms {_fmt(l5)} deg", ok)
            m7 = stats["-30% mass"][lab][0]
            ok = (m7 < b) if all(map(math.isfinite, (b, m7))) else None
            add(
                f"Reducing the mass improves tracking ({lab})",
                "V.F text",
                paper_seq(lab, ("baseline", "-30% mass")),
                set_name,
                f"-30% mass {_fmt(m7)} vs baseline {_fmt(b)} deg",
                ok,
            )
        step = st.get("step")
        if step is not None:
            nm = step.numbers
            m, p = nm.get("MPC-PID"), nm.get("PID")
            if m and p:
                ok = (
                    m["rise_time_s"] < p["rise_time_s"]
                    if all(map(math.isfinite, (m["rise_time_s"], p["rise_time_s"])))
                    else None
                )
                add(
                    "MPC-PID reaches the 30° target more rapidly than PID",
                    "IV.A, Fig. 5",
                    "yes",
                    set_name,
                    f"rise time {_fmt(m['rise_time_s'], '.3f')} s vs {_fmt(p['rise_time_s'], '.3f')} s",
                    ok,
                )
                ok = (
                    m["overshoot_deg"] < p["overshoot_deg"]
                    if all(map(math.isfinite, (m["overshoot_deg"], p["overshoot_deg"])))
                    else None
                )
                add(
                    "MPC-PID is smoother: less overshoot than PID on the 30° step",
                    "IV.A, Fig. 5",
                    "no overshoot for MPC-PID",
                    set_name,
                    f"overshoot {_fmt(m['overshoot_deg'])}° vs {_fmt(p['overshoot_deg'])}°",
                    ok,
                )
                a, b = m["peak_rate_deg_s"], p["peak_rate_deg_s"]
                add("MPC-PID's body rate changes more gradually than PID's (lower peak rate, 30° step)",
                    "IV.A, Fig. 5(b)", "yes", set_name, f"peak roll rate {_fmt(a, '.0f')} vs {_fmt(b, '.0f')} deg/s",
                    (a < b) if all(map(math.isfinite, (a, b))) else None)
        dist = st.get("disturbance")
        if dist is not None:
            nm = dist.numbers
            m, p, off = nm.get("MPC-PID"), nm.get("PID"), nm.get("MPC-PID, suppression off")
            if m and p:
                a, b = m["peak_deviation_deg"], p["peak_deviation_deg"]
                add(
                    "MPC-PID deviates less than PID after a disturbance",
                    "IV.B, Fig. 6",
                    "yes",
                    set_name,
                    f"peak {_fmt(a)}° vs {_fmt(b)}°; recovery {_fmt(m['recovery_time_s'])} s vs "
                    f"{_fmt(p['recovery_time_s'])} s",
                    _smaller_or_faster(a, b, m["recovery_time_s"], p["recovery_time_s"]),
                )
            if m and off:
                a, b = m["peak_deviation_deg"], off["peak_deviation_deg"]
                ra, rb = m["recovery_time_s"], off["recovery_time_s"]
                ok = _smaller_or_faster(a, b, ra, rb)
                add(
                    "The disturbance-suppression mechanism reduces the deviation",
                    "IV.B, Fig. 7",
                    "yes",
                    set_name,
                    f"suppression on: peak {_fmt(a)}°, recovery {_fmt(ra)} s; off: {_fmt(b)}°, {_fmt(rb)} s",
                    ok,
                )
        dl = st.get("delay")
        if dl is not None:
            nm = dl.numbers
            m, p, nc = nm.get("MPC-PID"), nm.get("PID"), nm.get("MPC-PID, no delay compensation")
            if m and p:
                a, b = m["rmse_deg"], p["rmse_deg"]
                add(
                    "Under input delay MPC-PID tracks better than PID",
                    "IV.C, Fig. 8",
                    "yes",
                    set_name,
                    f"RMSE {_fmt(a)}° vs {_fmt(b)}°",
                    (a < b) if all(map(math.isfinite, (a, b))) else None,
                )
            if m and nc:
                a, b = m["rmse_deg"], nc["rmse_deg"]
                oa, ob = m["overshoot_deg"], nc["overshoot_deg"]
                add(
                    "Delay compensation improves MPC-PID under delay",
                    "IV.C, Fig. 8",
                    "yes",
                    set_name,
                    f"RMSE {_fmt(a)}° (on) vs {_fmt(b)}° (off); overshoot {_fmt(oa)}° vs {_fmt(ob)}°",
                    (a < b) if all(map(math.isfinite, (a, b))) else None,
                )
            f9 = nm.get("fig9") or []
            if f9:
                ov = [r["overshoot_deg"] for r in f9]
                fin = all(map(math.isfinite, ov))
                worst = max(ov) if fin else _nan()
                add(
                    "MPC-PID overshoot stays within 1° for every delay of 0-5 steps",
                    "IV.C, Fig. 9",
                    "< 1°",
                    set_name,
                    "overshoot " + ", ".join(f"{r['delay_steps']}: {_fmt(r['overshoot_deg'])}°" for r in f9),
                    (worst < 1.0) if fin else None,
                )
        ar = st.get("arpi")
        if ar is not None:
            nm = ar.numbers
            m = nm.get("MPC-PID", {}).get("mean", _nan())
            for lab in ("PID", TUNED_LABEL):
                if lab in nm:
                    p = nm[lab]["mean"]
                    add(
                        f"MPC-PID has a higher ARPI than {lab}",
                        "V.E, Fig. 18",
                        "about 13 vs about 9",
                        set_name,
                        f"mean {_fmt(m)} vs {_fmt(p)} 1/s",
                        (m > p) if all(map(math.isfinite, (m, p))) else None,
                    )
            p = nm.get("PID", {}).get("mean", _nan())
            ok = None
            if all(map(math.isfinite, (m, p))):
                ok = abs(m / 13.0 - 1) <= 0.25 and abs(p / 9.0 - 1) <= 0.25
            add(
                "ARPI about 13 (MPC-PID) and about 9 (PID)",
                "V.E, Fig. 18",
                "13 vs 9 (no definition given)",
                set_name,
                f"{_fmt(m)} vs {_fmt(p)} 1/s with our definition (within ±25 % counts as holds)",
                ok,
            )
        vs = st.get("voltage")
        if vs is not None:
            nm = vs.numbers
            for base in ("PID", "MPC-PID"):
                on, off = nm.get(f"{base}, compensation on"), nm.get(f"{base}, compensation off")
                if on and off:
                    a, b = on["altitude_drift_m"], off["altitude_drift_m"]
                    ea, eb = on["rmse_deg"], off["rmse_deg"]
                    add(
                        f"Voltage compensation keeps the flight steadier as the battery sags ({base})",
                        "III, eq. 12",
                        "yes (design claim)",
                        set_name,
                        f"altitude drift {_fmt(a, '.3f')} m (on) vs {_fmt(b, '.3f')} m (off); RMSE "
                        f"{_fmt(ea)}° vs "
                        f"{_fmt(eb)}°",
                        (a < b) if all(map(math.isfinite, (a, b))) else None,
                    )
    return rows
