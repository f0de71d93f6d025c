"""Figs. 6-7: a sudden body-rate jump during hold; claims: MPC-PID deviates less, suppression helps."""

from __future__ import annotations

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
    _fmt,
    _plt,
    _series,
    _smaller_or_faster,
    claim_adder,
    make_trial,
    num,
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
        add = claim_adder(rows)
        nm = self.numbers
        m, p, off = nm.get("MPC-PID"), nm.get("PID"), nm.get(SUPPRESSION_OFF.label)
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
        return rows
