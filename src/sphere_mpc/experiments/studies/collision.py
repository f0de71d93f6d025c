"""Figs. 14-15: a collision in free air large enough to turn the attitude by about 30°, without and with input
delay; claims: MPC-PID remains convergent with overshoot after convergence (Fig. 14), and under delay returns
to the initial angle about 1.5 s sooner than PID (Fig. 15)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...params import Params
from .. import stats
from ..report import Figure, Section, Table, figure_png
from ..runner import Trial
from ..trials import RECOVERY_BAND_DEG
from .common import (
    SEED_SINGLE,
    Context,
    Study,
    _color,
    _fmt,
    _nan,
    _plt,
    _series,
    claim_row,
    make_trial,
    mean_sd,
    num,
    paired_claim,
)

DISTURBANCE_TIME_S = 1.0
#: Fig. 15's "about 1.5 s" read as 1.0-2.0 s: holds when the interval lies inside, fails when it lies outside
FIG15_SOONER_S = 1.5
FIG15_TOLERANCE_S = 0.5
#: an overshoot (excursion past the initial angle after the first return) counts when it exceeds this many
#: times the RMS error of the undisturbed hold before the collision (the flight's own fluctuation)
OVERSHOOT_NOISE_FACTOR = 3.0


def return_numbers(r: dict[str, Any] | None, duration_s: float, t_d: float = DISTURBANCE_TIME_S) -> dict[str, float]:
    """Per run: peak deviation, time to return into ±band of the initial angle (censored at the end of the run
    when it never returns: then a lower bound), converged (inside the band at the end), overshoot past the
    initial angle after the first return, and the RMS error of the hold before the collision."""
    ser = _series(r)
    out = {"peak_deviation_deg": num(r, "peak_deviation_deg"), "return_time_s": num(r, "recovery_time_s"),
           "converged": 0.0 if r is None or not r.get("ok", True) else 1.0,
           "overshoot_deg": _nan(), "hold_rms_deg": _nan(), "censored": 0.0}
    if not math.isfinite(out["return_time_s"]):
        out["return_time_s"], out["censored"], out["converged"] = duration_s - t_d, 1.0, 0.0
    if ser is None:
        return out
    t, err = ser["t_s"], ser["angle_deg"] - ser["ref_deg"]
    before = (t < t_d) & (t > 0.2)
    out["hold_rms_deg"] = float(np.sqrt(np.nanmean(err[before] ** 2))) if np.any(before) else _nan()
    after = t >= t_d
    e = err[after]
    if e.size == 0:
        return out
    i_peak = int(np.nanargmax(np.abs(e)))
    sgn = np.sign(e[i_peak]) or 1.0
    crossed = np.nonzero(sgn * e[i_peak:] <= 0)[0]
    out["overshoot_deg"] = float(np.nanmax(-sgn * e[i_peak + crossed[0]:])) if crossed.size else 0.0
    return out


class CollisionStudy(Study):
    name = "collision"
    title = "Large disturbance in free air, without and with input delay (paper Figs. 14-15)"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.specs = ctx.comparison(params)

    def scenario(self, latency_s: float) -> dict[str, Any]:
        c = self.ctx.cfg
        return {"kind": "disturbance", "axis": "roll", "duration_s": c.collision_s,
                "disturbance_time_s": DISTURBANCE_TIME_S, "disturbance_rate_deg_s": c.collision_rate_deg_s,
                "latency_s": latency_s}

    @property
    def cases(self) -> dict[str, float]:
        c = self.ctx.cfg
        return {"free air (Fig. 14)": 0.0,
                "input delay (Fig. 15)": round(c.fig8_delay_steps * c.delay_step_s, 9)}

    def trials(self) -> list[Trial]:
        k = self.ctx.cfg.claim_seeds
        return [make_trial(self.name, f"collision_{lat * 1000:g}ms", self.params, s, self.scenario(lat),
                           SEED_SINGLE + i, series=True)
                for lat in self.cases.values() for s in self.specs for i in range(k)]

    def summary(self, results: list[dict[str, Any]]) -> Section:
        c = self.ctx.cfg
        k = c.claim_seeds
        it = iter(results)
        rows, first = [], {}
        for case in self.cases:
            for s in self.specs:
                rs = [next(it) for _ in range(k)]
                per = [return_numbers(r, c.collision_s) for r in rs]
                vals = {m: [x[m] for x in per] for m in per[0]}
                self.numbers[(case, s.label)] = vals
                first[(case, s.label)] = rs[0]
                rows.append({"case": case, "controller": s.label,
                             **{m: mean_sd(vals[m])[0] for m in ("peak_deviation_deg", "return_time_s",
                                                                 "overshoot_deg", "hold_rms_deg")},
                             "converged": f"{int(sum(vals['converged']))}/{k}",
                             "never returned": f"{int(sum(vals['censored']))}/{k}"})
        suffix = "" if self.params is self.ctx.main else f"_{self.params.name}"
        sec = Section(f"{self.title} [{self.params.name}]", [
            f"Level hold; at t = {DISTURBANCE_TIME_S:g} s a collision makes the roll rate jump by "
            f"{c.collision_rate_deg_s:g} deg/s (about a 30° attitude change, the paper's Fig. 14), in free air and "
            f"with {self.cases['input delay (Fig. 15)'] * 1000:g} ms input delay (Fig. 15). {k} seeds per "
            f"controller (the same for each). Return time: from the collision until the error last leaves "
            f"±{RECOVERY_BAND_DEG:g}° of the initial angle; a run that never returns counts with the rest of the "
            "flight (a lower bound). Overshoot: the largest excursion past the initial angle after the first "
            "return."])
        sec.tables.append(Table(f"fig14_15_collision{suffix}", f"Large collision, {self.params.name}",
                                list(rows[0]) if rows else ["case"], rows, "Means over the seeds."))
        if self.params is self.ctx.main:
            plt = _plt()
            fig, axes = plt.subplots(1, len(self.cases), figsize=(10, 3.8))
            for ax, case in zip(np.atleast_1d(axes), self.cases, strict=True):
                for s in self.specs:
                    ser = _series(first[(case, s.label)])
                    if ser is not None:
                        ax.plot(ser["t_s"], ser["angle_deg"], label=s.label, color=_color(s.color_label))
                ax.set_title(case)
                ax.set_xlabel("time (s)")
                ax.set_ylabel("roll (deg)")
                ax.grid(alpha=0.3)
                ax.legend(fontsize=7)
            sec.figures.append(Figure("fig14_15_collision", "Large collision: roll", figure_png(fig),
                                      "First seed per controller."))
        return sec

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        k = self.ctx.cfg.claim_seeds
        free, late = self.cases
        m = self.numbers.get((free, "MPC-PID"))
        if m:
            conv = int(sum(m["converged"]))
            lo, hi = stats.clopper_pearson(conv, k)
            rows.append(claim_row(
                "Fig. 14: after a disturbance that turns the attitude by about 30°, MPC-PID remains convergent",
                "V.B, Fig. 14", "remains convergent", set_name,
                f"peak deviation {_fmt(mean_sd(m['peak_deviation_deg'])[0])}°; back inside ±{RECOVERY_BAND_DEG:g}° "
                f"by the end in {conv}/{k} seeds, proportion 95% CI [{_fmt(lo)}, {_fmt(hi)}] (Clopper-Pearson); "
                "holds when every seed converges", verdict=stats.HOLDS if conv == k else stats.DOES_NOT_HOLD,
                ci=(lo, hi), unit="proportion of seeds", n=k, method="exact binomial interval (Clopper-Pearson)"))
            band = [OVERSHOOT_NOISE_FACTOR * x for x in m["hold_rms_deg"]]
            rows.append(paired_claim(
                "Fig. 14: MPC-PID overshoots after converging from the 30° disturbance", "V.B, Fig. 14",
                "overshooting occurs after convergence", set_name, a=m["overshoot_deg"], b=band,
                a_label="overshoot", b_label=f"{OVERSHOOT_NOISE_FACTOR:g} x hold RMS error", unit="°",
                lower_is_better=False, margin=0.0, what="overshoot past the initial angle vs the hold's fluctuation"))
        md, pd = self.numbers.get((late, "MPC-PID")), self.numbers.get((late, "PID"))
        if md and pd:
            rows.append(paired_claim(
                "Fig. 15: under input delay MPC-PID returns to the initial angle sooner than PID", "IV.C, Fig. 15",
                "sooner", set_name, a=md["return_time_s"], b=pd["return_time_s"], a_label="MPC-PID",
                b_label="PID", unit="s",
                what="return time (a run that never returns counts with the rest of the flight)"))
            iv = stats.mean_interval(pd["return_time_s"], md["return_time_s"])
            lo_ok, hi_ok = FIG15_SOONER_S - FIG15_TOLERANCE_S, FIG15_SOONER_S + FIG15_TOLERANCE_S
            cens = int(sum(pd["censored"]) + sum(md["censored"]))
            if not iv.defined:
                verdict = stats.INCONCLUSIVE
            elif iv.low > hi_ok or (not cens and iv.high < lo_ok):
                verdict = stats.DOES_NOT_HOLD
            elif not cens and lo_ok <= iv.low and iv.high <= hi_ok:
                verdict = stats.HOLDS
            else:  # censored runs make the difference a bound, not a value: only "more than 2 s" is decidable
                verdict = stats.INCONCLUSIVE
            rows.append(claim_row(
                f"Fig. 15: MPC-PID returns to the initial angle about {FIG15_SOONER_S:g} s sooner than PID under "
                "input delay", "IV.C, Fig. 15", f"{FIG15_SOONER_S:g} s sooner", set_name,
                f"PID minus MPC-PID return time {_fmt(iv.mean)} s, {iv.level:.0%} CI [{_fmt(iv.low)}, "
                f"{_fmt(iv.high)}] s (n = {iv.n}; runs that never returned: PID {int(sum(pd['censored']))}/{k}, "
                f"MPC-PID {int(sum(md['censored']))}/{k}, counted with the rest of the flight); holds when the "
                f"interval lies within {lo_ok:g}-{hi_ok:g} s, fails when outside it"
                + ("; with runs that never returned the difference is only bounded, so only a failure is decidable"
                   if cens else ""),
                verdict=verdict, ci=(iv.low, iv.high), unit="s", n=iv.n, method=stats.METHOD,
                reading=f"'about {FIG15_SOONER_S:g} s' read as {lo_ok:g}-{hi_ok:g} s"))
        return rows
