"""Table IV: model uncertainty (drag, mass, latency) over seeded tracking trials, beside the paper's numbers;
claims: MPC-PID lower in every row, drag and latency raise the RMSE, less mass lowers it."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ...params import Params
from ..report import Figure, Section, Table, figure_png
from ..runner import Trial
from .common import (
    MPC_PID,
    MPC_PID_NO_PREVIEW,
    PID_FF,
    SEED_TABLE4,
    TUNED_LABEL,
    Context,
    Study,
    _color,
    _plt,
    factor_claim,
    family_claim,
    make_trial,
    mean_sd,
    not_testable_row,
    num,
    tracking_scenario,
)
from .paper_values import PAPER_TABLE4, paper_table4_rows_mpc_pid_lower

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


class Table4Study(Study):
    name = "table4"
    title = "Model uncertainty (paper Table IV)"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.specs = ctx.comparison(params)
        if any(s.label == MPC_PID.label for s in self.specs):  # both readings of Algorithm 2 line 14
            self.specs.append(MPC_PID_NO_PREVIEW)
        if PID_FF.kind in ctx.available:  # the PID with the same knowledge of the future reference
            self.specs.append(PID_FF)

    def scenario(self, row: str) -> dict[str, Any]:
        return {**tracking_scenario(self.ctx.cfg), **TABLE4_ROWS[row]}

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
        self.numbers = {"stats": stats, "raw": raw, "labels": [s.label for s in self.specs]}
        fmts = {c: ".2f" for c in cols if c.endswith(("mean", "SD"))}
        fmts.update({c: ".3f" for c in cols if "paired" in c})
        suffix = "" if self.params is self.ctx.main else f"_{self.params.name}"
        name = f"table4_model_uncertainty{suffix}"
        c = self.ctx.cfg
        sec = Section(
            f"{self.title} [{self.params.name}]",
            [
                f"{n} seeded tracking trials per row and controller, {c.tracking_s:g} s each; the same seeds "
                "in every row and for every controller. "
                + (f"One fixed roll profile in every trial (10-15° steps, holds and ramps, as the paper's Figs. 12 "
                   f"and 17); the seeds vary sensor noise, gusts and the initial state (attitude SD "
                   f"{c.tracking_initial_attitude_sd_deg:g}°, rate SD {c.tracking_initial_rate_sd_deg_s:g}°/s "
                   "per axis). " if c.tracking_profile == "fixed" else
                   f"Seeded random roll steps within ±{c.tracking_deg:g}° (a different reference per seed). ")
                + "'MPC-PID' sees the reference over its horizon (Algorithm 2 line 14); 'MPC-PID, no preview' "
                "holds the current reference over the horizon (the other reading); 'PID, reference feedforward' is the "
                "Table III PID given the future reference in a PID's form (setpoint advanced by the latency, the "
                "reference's rate as a rate feedforward; not in the paper). "
                "Angle RMSE in degrees, mean ± SD over the trials (the paired columns take the per-seed "
                "difference, which removes what the seeds share). Only the "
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

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        raw = self.numbers.get("raw", {})
        labels = self.numbers.get("labels", [])
        paper_rows = f"{paper_table4_rows_mpc_pid_lower()}/{len(PAPER_TABLE4)}"  # the paper's MPC-PID lower
        # both readings of Algorithm 2 line 14 (issue 10): the MPC-PID with the reference over its horizon
        # (default) and with the current reference held over it (the reading before issue 10)
        mpc_readings = (("MPC-PID", "reference preview over the horizon (default: Algorithm 2 line 14)"),
                        (MPC_PID_NO_PREVIEW.label, "no preview: the current reference held over the horizon"))
        for mpc_label, reading in mpc_readings:
            if mpc_label not in labels:
                continue
            for pid_label in ("PID", TUNED_LABEL, PID_FF.label):
                if pid_label == PID_FF.label and pid_label not in labels:
                    continue  # the feedforward PID is an addition of ours: no row when a study leaves it out
                claim = f"MPC-PID has a lower angle RMSE than {pid_label} in every Table IV row"
                paper = (f"{paper_rows} rows (real flight, vs its PID)" if pid_label == "PID"
                         else f"(the paper has no {pid_label}; vs its PID: {paper_rows} rows)")
                if pid_label in labels:
                    pairs = {r: (raw[r][mpc_label], raw[r][pid_label]) for r in TABLE4_ROWS}
                    rows.append(family_claim(claim, "Table IV, V.F", paper, set_name, pairs=pairs, unit="°",
                                             reading=reading, what=f"{mpc_label} minus {pid_label} RMSE"))
                else:
                    rows.append(not_testable_row(claim, "Table IV", paper, set_name, "controller not available",
                                                 f"a build of {pid_label} and MPC-PID", reading=reading))

        def paper_seq(lab: str, conds: Sequence[str]) -> str:
            idx = {"MPC-PID": 0, "PID": 1}.get(lab)
            if idx is None:
                return "yes (no tuned PID in the paper)"
            return "yes (" + " -> ".join(f"{PAPER_TABLE4[c][idx][0]:g}" for c in conds) + " deg)"

        factors = (
            ("RMSE rises monotonically with drag", "V.F text, Table IV", ("baseline", "+50% drag", "+100% drag"),
             "drag"),
            ("RMSE rises monotonically with latency", "V.F text, Table IV",
             ("baseline", "10 ms latency", "30 ms latency", "50 ms latency"), "latency"),
            ("Reducing the mass improves tracking (-30 % mass)", "V.F text, Table IV", ("-30% mass", "baseline"),
             "mass"),
            ("+30 % mass worsens tracking", "Table IV", ("baseline", "+30% mass"), "mass"),
        )
        for lab in labels:
            for claim, ref, conds, factor in factors:
                rows.append(factor_claim(f"{claim} ({lab})", ref, paper_seq(lab, conds), set_name,
                                         levels={c: raw[c][lab] for c in conds}, unit="°", factor=factor))
        return rows
