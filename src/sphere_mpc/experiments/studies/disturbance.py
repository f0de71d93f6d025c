"""Figs. 6-7: a sudden body-rate jump during hold; claims: MPC-PID deviates less, suppression helps."""

from __future__ import annotations

import math
from typing import Any

from ...params import Params
from ..report import Figure, Section, Table, figure_png
from ..runner import Trial
from .common import (
    SEED_SINGLE,
    Context,
    ControllerSpec,
    Study,
    _color,
    _plt,
    _series,
    make_trial,
    num,
    paired_claim,
)

#: MPC-PID with Algorithm 2's disturbance suppression off (Fig. 7's mechanism removed)
SUPPRESSION_OFF = ControllerSpec("MPC-PID, suppression off", "mpc-pid", {"suppression": False}, base="MPC-PID",
                                 ablation=True)


class DisturbanceStudy(Study):
    name = "disturbance"
    title = "Disturbance: sudden body-rate jump during hold (paper Figs. 6-7)"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.specs = list(ctx.comparison(params))
        if "mpc-pid" in ctx.available:
            self.specs.append(SUPPRESSION_OFF)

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
            make_trial(self.name, "jump", self.params, s, self.scenario(), SEED_SINGLE + i, series=i == 0)
            for s in self.specs
            for i in range(self.ctx.cfg.claim_seeds)
        ]

    def summary(self, results: list[dict[str, Any]]) -> Section:
        cols = ["controller", "peak_deviation_deg", "recovery_time_s", "rmse_deg"]
        k = self.ctx.cfg.claim_seeds
        for j, s in enumerate(self.specs):
            rs = results[j * k : (j + 1) * k]
            vals = {c: [num(r, c) for r in rs] for c in cols[1:]}
            # a run that never comes back into the band counts with the rest of its flight (a lower bound)
            rest_s = self.ctx.cfg.disturbance_s - self.scenario()["disturbance_time_s"]
            vals["recovery_time_s"] = [rest_s if (r or {}).get("ok", False) and math.isnan(x) else x
                                       for r, x in zip(rs, vals["recovery_time_s"], strict=True)]
            self.numbers[f"{s.label} seeds"] = vals
        results = results[::k]  # table and figure: the first seed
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
                ls = "--" if s.ablation else "-"
                for ax in (a1, a2):
                    ax.plot(ser["t_s"], ser["angle_deg"], ls, label=s.label, color=_color(s.color_label))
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

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        nm = self.numbers
        m, p, off = (nm.get(f"{lab} seeds") for lab in ("MPC-PID", "PID", SUPPRESSION_OFF.label))
        for other, claim, ref, labels in ((p, "MPC-PID deviates less than PID after a disturbance", "IV.B, Fig. 6",
                                           ("MPC-PID", "PID")),
                                          (off, "The disturbance-suppression mechanism reduces the deviation",
                                           "IV.B, Fig. 7", ("on", "off"))):
            if not (m and other):
                continue
            rows.append(paired_claim(f"{claim} (peak deviation)", ref, "yes", set_name, a=m["peak_deviation_deg"],
                                     b=other["peak_deviation_deg"], a_label=labels[0], b_label=labels[1], unit="°",
                                     what="peak deviation"))
            rows.append(paired_claim(f"{claim} (recovery time into ±1°)", ref, "yes", set_name,
                                     a=m["recovery_time_s"], b=other["recovery_time_s"], a_label=labels[0],
                                     b_label=labels[1], unit="s",
                                     what="recovery time (a run that never recovers counts with the rest of the "
                                          "flight)"))
        return rows
