"""Figs. 8-9: input delay on the outer link; claims: MPC-PID tracks better, compensation helps, Fig. 9 bound."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...params import Params
from .. import stats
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
    claim_row,
    make_trial,
    num,
    paired_claim,
)
from .paper_values import PAPER_FIG9_OVERSHOOT_BOUND_DEG

#: the smallest angle change that counts as "the state changed" in the first delay window (the attitude
#: estimate's noise is well below it); chosen before the measure was computed
INITIAL_CHANGE_RESOLUTION_DEG = 0.1


def initial_change_deg(r: dict[str, Any] | None, window_s: float, t_step_s: float = 0.5) -> float:
    """How far the angle moved toward the target from the step to ``window_s`` later (deg), from the series."""
    ser = _series(r)
    if ser is None:
        return _nan()
    t, ang, ref = ser["t_s"], ser["angle_deg"], ser["ref_deg"]
    i0 = int(np.searchsorted(t, t_step_s))
    i1 = int(np.searchsorted(t, t_step_s + window_s))
    if i1 >= t.size:
        return _nan()
    direction = np.sign(ref[min(i0 + 1, t.size - 1)] - ang[i0]) or 1.0
    return float(direction * (ang[i1] - ang[i0]))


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
                SEED_SINGLE + i,
                series=True,
            )
            for s in self.fig8_specs
            for i in range(c.claim_seeds)
        ]
        if self.fig9:
            out += [
                make_trial(
                    self.name, f"fig9_d{d}", self.params, MPC_PID, self.scenario(d), SEED_SINGLE + i, series=i == 0
                )
                for d in c.delay_steps
                for i in range(c.claim_seeds)
            ]
        return out

    def summary(self, results: list[dict[str, Any]]) -> Section:
        c = self.ctx.cfg
        k = c.claim_seeds
        n8 = len(self.fig8_specs) * k
        r8_all, r9_all = results[:n8], results[n8:]
        window_s = c.fig8_delay_steps * c.delay_step_s
        for j, s in enumerate(self.fig8_specs):
            rs = r8_all[j * k : (j + 1) * k]
            self.numbers[f"{s.label} seeds"] = {
                "rmse_deg": [num(r, "rmse_deg") for r in rs],
                "initial_change_deg": [initial_change_deg(r, window_s) for r in rs],
            }
        self.numbers["fig9 seeds"] = {
            d: [num(r, "overshoot_deg") for r in r9_all[i * k : (i + 1) * k]] for i, d in enumerate(c.delay_steps)
        }
        r8, r9 = r8_all[::k], r9_all[::k]  # tables and figures: the first seed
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
        nm = self.numbers
        c = self.ctx.cfg
        m, p, nc = (nm.get(f"{lab} seeds") for lab in ("MPC-PID", "PID", NO_DELAY_COMPENSATION.label))
        delay = f"{c.fig8_delay_steps * c.delay_step_s * 1000:g} ms"
        if m and p:
            rows.append(paired_claim(f"Under input delay ({delay}) MPC-PID tracks better than PID", "IV.C, Fig. 8",
                                     "yes", set_name, a=m["rmse_deg"], b=p["rmse_deg"], a_label="MPC-PID",
                                     b_label="PID", unit="°", what="RMSE"))
            rows.append(paired_claim(
                f"Fig. 8 initial moments: MPC-PID changes the state within the first delay window ({delay}) while "
                "PID remains unchanged", "IV.C, Fig. 8", "PID 'remains unchanged initially'; MPC-PID 'controls the "
                "state change during these initial moments'", set_name, a=m["initial_change_deg"],
                b=p["initial_change_deg"], a_label="MPC-PID", b_label="PID", unit="°", lower_is_better=False,
                margin=INITIAL_CHANGE_RESOLUTION_DEG,
                what=f"angle moved toward the target from the step to the step + {delay}",
                reading="measure: angle moved toward the target over the first delay window after the step"))
        if m and nc:
            rows.append(paired_claim("Delay compensation improves MPC-PID under delay", "IV.C, Fig. 8", "yes",
                                     set_name, a=m["rmse_deg"], b=nc["rmse_deg"], a_label="on", b_label="off",
                                     unit="°", what="RMSE"))
        f9 = nm.get("fig9 seeds") or {}
        if f9:
            bound = PAPER_FIG9_OVERSHOOT_BOUND_DEG
            level = stats.family_level(len(f9))
            ivs = {d: stats.mean_interval(v, None, level) for d, v in f9.items()}
            if all(iv.defined and iv.high < bound for iv in ivs.values()):
                verdict = stats.HOLDS
            elif any(iv.defined and iv.low > bound for iv in ivs.values()):
                verdict = stats.DOES_NOT_HOLD
            else:
                verdict = stats.INCONCLUSIVE
            worst = max(ivs, key=lambda d: ivs[d].high if ivs[d].defined else math.inf)
            rows.append(claim_row(
                f"MPC-PID overshoot stays within {bound:g}° for every delay of 0-5 steps", "IV.C, Fig. 9",
                f"< {bound:g}°", set_name,
                "mean overshoot [CI] per delay step: " + ", ".join(
                    f"{d}: {_fmt(iv.mean)} [{_fmt(iv.low)}, {_fmt(iv.high)}]°" for d, iv in ivs.items())
                + f" (Bonferroni {level:.2%} each; holds when every upper bound is below {bound:g}°)",
                verdict=verdict, ci=(ivs[worst].low, ivs[worst].high), unit="°", n=ivs[worst].n,
                comparison=f"worst: {worst} steps", method=stats.METHOD))
        return rows
