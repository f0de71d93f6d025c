"""Fig. 5: state convergence on a 30° roll step; claims: faster, less overshoot, gentler body rate."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...params import Params
from ..report import Figure, Section, Table, figure_png
from ..runner import Trial
from .common import (
    MPC_PID,
    MPC_PID_NO_PREVIEW,
    SEED_SINGLE,
    Context,
    ControllerSpec,
    Study,
    _color,
    _fmt,
    _nan,
    _plt,
    _series,
    claim_adder,
    make_trial,
    num,
)

#: eq. 13 read as the rate the plan reaches one prediction step ahead (DESIGN.md's first reading)
LOOKAHEAD_1 = ControllerSpec("MPC-PID, Tm look-ahead 1 step", "mpc-pid", {}, {"mpc": {"lookahead_steps": 1}})


class StepStudy(Study):
    name = "step"
    title = "State convergence: 30° roll step (paper Fig. 5)"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.specs = ctx.comparison(params)
        if MPC_PID in self.specs:  # eq. 13 reading: DESIGN.md's first reading (1 step) beside our default (2)
            self.specs.append(LOOKAHEAD_1)
            self.specs.append(MPC_PID_NO_PREVIEW)  # Algorithm 2 line 14 read as a held reference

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

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        add = claim_adder(rows)
        nm = self.numbers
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
        return rows
