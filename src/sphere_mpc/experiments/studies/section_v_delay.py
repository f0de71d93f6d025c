"""Figs. 15-16 (section V.C), simulated on the contact vehicle: input delay while rolling on the ground. The roll
target steps to 12° and back to level; Fig. 15 compares the controllers under one delay (the time to return to
the initial angle: "about 1.5 s sooner" for MPC-PID), Fig. 16 runs MPC-PID under several delays (converges
under every one, with a lag early on)."""

from __future__ import annotations

from typing import Any

from ...params import Params
from .. import stats
from ..report import Section
from ..runner import Trial
from ..trials import RECOVERY_BAND_DEG
from .common import MPC_PID, MPC_PID_NO_PREVIEW, PID, Context, _fmt, _series, claim_row, mean_sd, num, paired_claim
from .paper_values import PAPER_FIG15_SOONER_S
from .section_v import (
    DEFAULT_SCENE,
    SectionVStudy,
    onset_s,
    return_time_s,
    runs_figure,
    runs_ok,
    segments,
    table,
    vs_baselines,
)

GO_TIME_S = 0.5
BACK_TIME_S = 2.0
TARGET_DEG = 12.0
#: the target and back: level, 12° from GO_TIME_S, level again from BACK_TIME_S
GO_AND_BACK = segments(("hold", GO_TIME_S, 0.0), ("hold", BACK_TIME_S - GO_TIME_S, TARGET_DEG), ("hold", 0.1, 0.0))
#: Fig. 15's delay (the Fig. 8 study's 5 steps of 10 ms) and Fig. 16's delays, s
FIG15_LATENCY_S = 0.05
FIG16_LATENCIES_S = (0.0, 0.02, 0.05, 0.1)
#: "about 1.5 s" read as 1.0-2.0 s (as the free-air collision study reads it)
SOONER_TOLERANCE_S = 0.5
#: "a lag in the state change" early on: the time until the angle has moved this share of the step
ONSET_FRACTION = 0.1


def about_verdict(iv: stats.Interval, value: float, tolerance: float, censored: int) -> str:
    """"About ``value``": holds when the interval lies within value +- tolerance, does not hold when it lies
    wholly outside; with censored runs (a difference that is only a bound) only "wholly above" is decidable."""
    lo_ok, hi_ok = value - tolerance, value + tolerance
    if not iv.defined:
        return stats.INCONCLUSIVE
    if iv.low > hi_ok or (not censored and iv.high < lo_ok):
        return stats.DOES_NOT_HOLD
    if not censored and lo_ok <= iv.low and iv.high <= hi_ok:
        return stats.HOLDS
    return stats.INCONCLUSIVE


class GroundDelayStudy(SectionVStudy):
    name = "fig15_16"
    figure = "Figs. 15-16"
    title = "Figs. 15-16 (section V.C): input delay while rolling on the ground, contact vehicle"
    durations_s = (4.5, 6.0)

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx, params)
        self.fig15 = f"{FIG15_LATENCY_S * 1000:g} ms (Fig. 15)"
        self.fig16 = {f"MPC-PID, {lat * 1000:g} ms": lat for lat in FIG16_LATENCIES_S}
        self.mpc = [s for s in self.specs if s.label == MPC_PID.label]
        # the lag early on depends on the reference preview (Algorithm 2 line 14): the other reading, the
        # reference held over the horizon, at the smallest and the largest delay
        lats = (FIG16_LATENCIES_S[0], FIG16_LATENCIES_S[-1])
        self.fig16_np = {f"{MPC_PID_NO_PREVIEW.label}, {lat * 1000:g} ms": lat for lat in lats} if self.mpc else {}

    def scenario(self, latency_s: float) -> tuple[str, dict[str, Any]]:
        return DEFAULT_SCENE, self.ground(self.duration_s, reference=GO_AND_BACK, latency_s=latency_s)

    def trials(self) -> list[Trial]:
        # Fig. 16's 50 ms MPC-PID runs are Fig. 15's (the same key): the store computes them once
        return (self.grid({self.fig15: self.scenario(FIG15_LATENCY_S)})
                + self.grid({c: self.scenario(lat) for c, lat in self.fig16.items()}, self.mpc)
                + self.grid({c: self.scenario(lat) for c, lat in self.fig16_np.items()}, [MPC_PID_NO_PREVIEW]))

    def _per_run(self, r: dict[str, Any] | None) -> dict[str, float]:
        ser = _series(r)
        if ser is None or not (r or {}).get("ok", True):
            # a failed run never returned: the rest of the flight, a lower bound
            return {"return_time_s": self.duration_s - BACK_TIME_S, "censored": 1.0, "onset_s": float("nan"),
                    "returned": 0.0}
        t, a = ser["t_s"], ser["angle_deg"]
        rt, cens = return_time_s(t, a, BACK_TIME_S, 0.0, RECOVERY_BAND_DEG)
        return {"return_time_s": rt, "censored": float(cens), "onset_s": onset_s(t, a, GO_TIME_S, TARGET_DEG,
                                                                                  ONSET_FRACTION),
                "returned": 0.0 if cens else 1.0}

    def summary(self, results: list[dict[str, Any]]) -> Section:
        n15 = len(self.specs) * len(self.seeds)
        n16 = len(self.fig16) * len(self.mpc) * len(self.seeds)
        runs = self.split(results[:n15], [self.fig15])
        runs.update(self.split(results[n15:n15 + n16], list(self.fig16), self.mpc))
        runs.update(self.split(results[n15 + n16:], list(self.fig16_np), [MPC_PID_NO_PREVIEW]))
        rows = []
        keys = ([(self.fig15, s.label) for s in self.specs] + [(c, MPC_PID.label) for c in self.fig16 if self.mpc]
                + [(c, MPC_PID_NO_PREVIEW.label) for c in self.fig16_np])
        for case, label in keys:
            rs = runs[(case, label)]
            per = [self._per_run(r) for r in rs]
            vals = {m: [x[m] for x in per] for m in per[0]}
            self.numbers[(case, label)] = vals
            rows.append({"case": case, "controller": label, "return_time_s": mean_sd(vals["return_time_s"])[0],
                         "never returned": f"{int(sum(vals['censored']))}/{len(rs)}",
                         "onset_s": mean_sd(vals["onset_s"])[0],
                         "rmse_deg": mean_sd([num(r, "rmse_deg") for r in rs])[0], "runs ok": runs_ok(rs)})
        sec = Section(self.title, [
            f"The cage starts at rest on {DEFAULT_SCENE} (thrust 80 % of the weight); the roll target steps to "
            f"{TARGET_DEG:g}° at {GO_TIME_S:g} s and back to level at {BACK_TIME_S:g} s, the cage rolling meanwhile. "
            f"The input delay sits on the outer link (as in Figs. 8-9). Fig. 15: every controller under "
            f"{FIG15_LATENCY_S * 1000:g} ms; Fig. 16: MPC-PID under "
            f"{', '.join(f'{x * 1000:g}' for x in FIG16_LATENCIES_S)} ms. {self.seeds_text()}. Return time (defined "
            f"before the runs): from the target's return at {BACK_TIME_S:g} s until |roll| is below "
            f"{RECOVERY_BAND_DEG:g}° and stays there to the end (a run that ends outside counts with the rest of the "
            f"flight: a lower bound); onset: the time from the step until the roll has moved "
            f"{ONSET_FRACTION:.0%} of the way to the target (the lag 'early on')."])
        sec.tables.append(table("fig15_16_ground_delay", "Figs. 15-16: delay while rolling", rows,
                                "Means over seeds."))
        cols = [s.label for s in self.specs]
        sec.figures.append(runs_figure("fig15_ground_delay",
                                       f"Fig. 15: target and back under {FIG15_LATENCY_S * 1000:g} ms input delay",
                                       "All seeds (the first bold).", runs, [self.fig15], cols))
        if self.mpc:  # one panel per delay, side by side; below, the no-preview reading
            per_delay = {(MPC_PID.label, c.split(", ")[-1]): runs[(c, MPC_PID.label)] for c in self.fig16}
            per_delay.update({(MPC_PID_NO_PREVIEW.label, c.split(", ")[-1]): runs[(c, MPC_PID_NO_PREVIEW.label)]
                              for c in self.fig16_np})
            sec.figures.append(runs_figure("fig16_delays", "Fig. 16: MPC-PID under different delays",
                                           "All seeds (the first bold). Below: MPC-PID with the reference held over "
                                           "its horizon (no preview), at the smallest and the largest delay.",
                                           per_delay, [MPC_PID.label, MPC_PID_NO_PREVIEW.label],
                                           [f"{x * 1000:g} ms" for x in FIG16_LATENCIES_S]))
        return sec

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        for a, b in vs_baselines():
            ma, mb = self.numbers.get((self.fig15, a)), self.numbers.get((self.fig15, b))
            if not (ma and mb):
                continue
            rows.append(paired_claim(
                f"Fig. 15: under input delay, rolling on the ground, MPC-PID returns to the initial angle sooner "
                f"than {b}", "V.C, Fig. 15", "sooner", set_name, a=ma["return_time_s"], b=mb["return_time_s"],
                a_label=a, b_label=b, unit="s",
                what="return time (a run that never returns counts with the rest of the flight)"))
        md, pd = self.numbers.get((self.fig15, MPC_PID.label)), self.numbers.get((self.fig15, PID.label))
        if md and pd:
            iv = stats.mean_interval(pd["return_time_s"], md["return_time_s"])
            cens = int(sum(pd["censored"]) + sum(md["censored"]))
            lo_ok, hi_ok = PAPER_FIG15_SOONER_S - SOONER_TOLERANCE_S, PAPER_FIG15_SOONER_S + SOONER_TOLERANCE_S
            rows.append(claim_row(
                f"Fig. 15: MPC-PID returns to the initial angle about {PAPER_FIG15_SOONER_S:g} s sooner than PID "
                "under input delay, rolling on the ground", "V.C, Fig. 15", f"{PAPER_FIG15_SOONER_S:g} s sooner",
                set_name,
                f"PID minus MPC-PID return time {_fmt(iv.mean)} s, {iv.level:.0%} CI [{_fmt(iv.low)}, "
                f"{_fmt(iv.high)}] s (n = {iv.n}; runs that never returned: PID {int(sum(pd['censored']))}, MPC-PID "
                f"{int(sum(md['censored']))}); holds when the interval lies within {lo_ok:g}-{hi_ok:g} s, fails "
                "when outside it",
                verdict=about_verdict(iv, PAPER_FIG15_SOONER_S, SOONER_TOLERANCE_S, cens), ci=(iv.low, iv.high),
                unit="s", n=iv.n, method=stats.METHOD,
                reading=f"'about {PAPER_FIG15_SOONER_S:g} s' read as {lo_ok:g}-{hi_ok:g} s"))
        fig16 = [self.numbers.get((c, MPC_PID.label)) for c in self.fig16]
        if all(fig16):
            k = sum(len(v["returned"]) for v in fig16)
            ret = int(sum(sum(v["returned"]) for v in fig16))
            lo, hi = stats.clopper_pearson(ret, k)
            per = ", ".join(f"{c.split(', ')[1]} {int(sum(v['returned']))}/{len(v['returned'])}"
                            for c, v in zip(self.fig16, fig16, strict=True))
            rows.append(claim_row(
                "Fig. 16: MPC-PID converges (returns to the initial angle) under every delay, rolling on the ground",
                "V.C, Fig. 16", "good convergence under different delay conditions", set_name,
                f"back inside ±{RECOVERY_BAND_DEG:g}° for good by the end: {per}; {ret}/{k} runs, proportion 95% CI "
                f"[{_fmt(lo)}, {_fmt(hi)}] (Clopper-Pearson); holds when every run returns",
                verdict=stats.HOLDS if ret == k else stats.DOES_NOT_HOLD, ci=(lo, hi), unit="proportion of runs",
                n=k, method="exact binomial interval (Clopper-Pearson)"))
            first, last = (f"{x * 1000:g} ms" for x in (FIG16_LATENCIES_S[0], FIG16_LATENCIES_S[-1]))
            np0, np1 = (self.numbers.get((c, MPC_PID_NO_PREVIEW.label)) for c in self.fig16_np)
            for label, lo_d, hi_d, reading in (
                    (MPC_PID.label, fig16[0], fig16[-1], "with the reference preview (Algorithm 2 line 14, default)"),
                    (MPC_PID_NO_PREVIEW.label, np0, np1, "no preview: the reference held over the horizon")):
                if not (lo_d and hi_d):
                    continue
                rows.append(paired_claim(
                    f"Fig. 16: the delay causes a lag in the state change early on (onset under {last} later than "
                    f"under {first})", "V.C, Fig. 16", "initially, the delays cause a lag", set_name,
                    a=hi_d["onset_s"], b=lo_d["onset_s"], a_label=last, b_label=first, unit="s",
                    lower_is_better=False, spec=".3f", reading=reading,
                    what=f"{label} onset (time to {ONSET_FRACTION:.0%} of the step)"))
        return rows
