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
    _fmt,
    _plt,
    claim_adder,
    make_trial,
    mean_sd,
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
        self.numbers = {"stats": stats, "labels": [s.label for s in self.specs]}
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
        add = claim_adder(rows)
        stats = self.numbers.get("stats", {})
        labels = self.numbers.get("labels", [])
        paper_rows = f"{paper_table4_rows_mpc_pid_lower()}/{len(PAPER_TABLE4)}"  # the paper's MPC-PID lower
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
                n_all = self.ctx.cfg.table4_trials * len(TABLE4_ROWS)
                failed = {lab: n_all - sum(stats[r][lab][2] for r in TABLE4_ROWS) for lab in ("MPC-PID", pid_label)}
                if any(failed.values()):
                    ours += "; runs that did not complete (excluded from the means): " + ", ".join(
                        f"{lab} {k}" for lab, k in failed.items())
                add(
                    f"MPC-PID has a lower angle RMSE than {pid_label} in every Table IV row",
                    "Table IV, V.F",
                    f"{paper_rows} rows (real flight, vs its PID)" if pid_label == "PID"
                    else f"(the paper has no tuned PID; vs its PID: {paper_rows} rows)",
                    set_name,
                    ours,
                    (len(wins) == len(TABLE4_ROWS)) if fin else None,
                )
            else:
                add(
                    f"MPC-PID has a lower angle RMSE than {pid_label} in every Table IV row",
                    "Table IV",
                    paper_rows,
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
        return rows
