"""Fig. 5: state convergence on a 30° roll step; claims: faster, less overshoot, gentler body rate."""

from __future__ import annotations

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
    _nan,
    _plt,
    _series,
    make_trial,
    mean_sd,
    num,
    paired_claim,
)

STEP_TIME_S = 0.5  # the step scenario's default step time
#: rate reversals count sign changes of the body rate outside this band (the rate noise is well inside it)
REVERSAL_BAND_DEG_S = 5.0
#: the late window of a step trial where the fluctuation after settling is measured
FLUCTUATION_WINDOW_S = 1.0
MEASURES = ("rise_time_s", "overshoot_deg", "settling_time_s", "rmse_deg", "peak_rate_deg_s", "rate_reversals",
            "late_rms_error_deg")
READING_TM2 = "Tm look-ahead 2 steps (default, chosen after seeing look-ahead 1 overshoot)"
READING_TM1 = "Tm look-ahead 1 step (DESIGN.md's first reading of eq. 13)"


def rate_reversals(t_s: np.ndarray, rate_deg_s: np.ndarray, t0_s: float, band: float = REVERSAL_BAND_DEG_S) -> int:
    """Sign changes of the rate after ``t0_s``, counting only excursions beyond ±``band`` (hysteresis)."""
    sign = 0
    n = 0
    for x in rate_deg_s[t_s >= t0_s]:
        if not np.isfinite(x) or abs(x) <= band:
            continue
        s = 1 if x > 0 else -1
        if sign and s != sign:
            n += 1
        sign = s
    return n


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
        # every spec on the same claim_seeds seeds (the first one is drawn); series for the rate measures
        return [
            make_trial(self.name, "step30", self.params, s, self.scenario(), SEED_SINGLE + i, series=True)
            for s in self.specs
            for i in range(self.ctx.cfg.claim_seeds)
        ]

    def per_seed(self, r: dict[str, Any] | None) -> dict[str, float]:
        """The numbers of one run: its metrics, the peak rate, the rate reversals and the late fluctuation."""
        ser = _series(r)
        out = {k: num(r, k) for k in ("rise_time_s", "overshoot_deg", "settling_time_s", "rmse_deg")}
        if ser is None:
            return {**out, "peak_rate_deg_s": _nan(), "rate_reversals": _nan(), "late_rms_error_deg": _nan()}
        t, rate = ser["t_s"], ser["rate_deg_s"]
        after = t >= self.scenario()["duration_s"] - FLUCTUATION_WINDOW_S
        err = ser["angle_deg"] - ser["ref_deg"]
        out["peak_rate_deg_s"] = float(np.nanmax(np.abs(rate)))
        out["rate_reversals"] = float(rate_reversals(t, rate, STEP_TIME_S))
        out["late_rms_error_deg"] = float(np.sqrt(np.nanmean(err[after] ** 2))) if np.any(after) else _nan()
        return out

    def summary(self, results: list[dict[str, Any]]) -> Section:
        cols = ["controller", *MEASURES, "n"]
        rows = []
        k = self.ctx.cfg.claim_seeds
        for j, s in enumerate(self.specs):
            seeds = [self.per_seed(r) for r in results[j * k : (j + 1) * k]]
            self.numbers[s.label] = {m: [x[m] for x in seeds] for m in MEASURES}
            rows.append({"controller": s.label, **{m: mean_sd(self.numbers[s.label][m])[0] for m in MEASURES},
                         "n": k})
        results = results[::k]  # the figure draws the first seed
        suffix = "" if self.params is self.ctx.main else f"_{self.params.name}"
        sec = Section(f"{self.title} [{self.params.name}]")
        sec.tables.append(
            Table(
                f"fig5_step{suffix}",
                f"30° roll step, {self.params.name}",
                cols,
                rows,
                f"Means over {k} seeds (the same for every controller). "
                "Rise time 10-90 %, overshoot beyond the target, settling into ±2 % (from the "
                "run's metrics); rate reversals: sign changes of the body rate after the step, outside a "
                f"±{REVERSAL_BAND_DEG_S:g} deg/s band; late RMS error: over the last {FLUCTUATION_WINDOW_S:g} s. "
                "'Tm look-ahead 1 step' is eq. 13 read as the rate the plan reaches one "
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
        nm = self.numbers
        p = nm.get("PID")
        # Tm look-ahead 2 (default) was chosen after look-ahead 1 overshot: both readings' verdicts are shown
        for label, reading in (("MPC-PID", READING_TM2), (LOOKAHEAD_1.label, READING_TM1)):
            m = nm.get(label)
            if not (m and p):
                continue

            def pc(claim: str, measure: str, unit: str, paper: str = "yes", rd: str = reading,
                   ref: str = "IV.A, Fig. 5", m=m) -> None:
                rows.append(paired_claim(claim, ref, paper, set_name, a=m[measure], b=p[measure], a_label="MPC-PID",
                                         b_label="PID", unit=unit, reading=rd,
                                         what=measure))

            pc("MPC-PID reaches the 30° target more rapidly than PID (rise time)", "rise_time_s", "s")
            pc("MPC-PID is smoother: less overshoot than PID on the 30° step", "overshoot_deg", "°",
               "no overshoot for MPC-PID")
            pc("MPC-PID's body rate changes more gradually than PID's: fewer rate reversals (30° step)",
               "rate_reversals", "reversals", "without overshoot or repeated regulation",
               f"{reading}; Fig. 5(b) read as rate reversals (default: closest to 'without overshoot or "
               "repeated regulation')", "IV.A, Fig. 5(b)")
            pc("MPC-PID's body rate changes more gradually than PID's: lower peak rate (30° step)",
               "peak_rate_deg_s", "deg/s", "'more gradual change'",
               f"{reading}; Fig. 5(b) read as a lower peak rate (contradicts 'more rapidly' beside it)",
               "IV.A, Fig. 5(b)")
            pc("MPC-PID fluctuates less than PID after settling (RMS error, last "
               f"{FLUCTUATION_WINDOW_S:g} s of the 30° step)", "late_rms_error_deg", "°",
               "a performance metric of the paper (fluctuation after stabilisation)", ref="II.F, Fig. 5")
        return rows
