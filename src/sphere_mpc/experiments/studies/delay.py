"""Figs. 8-9: input delay on the outer link; claims: MPC-PID tracks better, compensation helps, Fig. 9 bound."""

from __future__ import annotations

import math
from typing import Any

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
from .paper_values import PAPER_FIG9_OVERSHOOT_BOUND_DEG

#: MPC-PID without the input-delay compensation of eq. 8-11
NO_DELAY_COMPENSATION = ControllerSpec("MPC-PID, no delay compensation", "mpc-pid", {"delay_compensation": False},
                                       base="MPC-PID", ablation=True)


class DelayStudy(Study):
    name = "delay"
    title = "Input delay (paper Figs. 8-9)"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.fig8_specs = list(ctx.comparison(params))
        if "mpc-pid" in ctx.available:
            self.fig8_specs.append(NO_DELAY_COMPENSATION)
            self.fig8_specs.append(MPC_PID_NO_PREVIEW)  # Fig. 8's "initial moments" need the preview: both readings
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
                        "--" if s.ablation else "-",
                        label=s.label,
                        color=_color(s.color_label),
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

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        add = claim_adder(rows)
        nm = self.numbers
        m, p, nc = nm.get("MPC-PID"), nm.get("PID"), nm.get(NO_DELAY_COMPENSATION.label)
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
                f"MPC-PID overshoot stays within {PAPER_FIG9_OVERSHOOT_BOUND_DEG:g}° for every delay of 0-5 steps",
                "IV.C, Fig. 9",
                f"< {PAPER_FIG9_OVERSHOOT_BOUND_DEG:g}°",
                set_name,
                "overshoot " + ", ".join(f"{r['delay_steps']}: {_fmt(r['overshoot_deg'])}°" for r in f9),
                (worst < PAPER_FIG9_OVERSHOOT_BOUND_DEG) if fin else None,
            )
        return rows
