"""Figs. 17-18 (sections V.D-E) on the contact vehicle: attitude targets on lawn, hardwood and gravel, and ARPI over
many ground runs; and the sustained contact torque of a skidding cage, on which the paper's disturbance
suppression and an offset-free observer are compared (issue 11: not an experiment of the paper)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...params import Params
from .. import stats
from ..report import Figure, Section, figure_png
from ..runner import Trial
from .arpi import READING_ARPI
from .common import (
    ALT_KEY,
    MPC_PID,
    PID,
    Context,
    _fmt,
    _series,
    arpi_boxplot,
    claim_row,
    make_trial,
    mean_sd,
    num,
    paired_claim,
)
from .paper_values import PAPER_ARPI, PAPER_FIG17_TARGETS_DEG, PAPER_FIG18_EXPERIMENTS
from .section_v import (
    DEFAULT_SCENE,
    PLANT,
    SEED_SECTION_V,
    SectionVStudy,
    ground_speed_m_s,
    runs_figure,
    runs_ok,
    table,
    vs_baselines,
    window_errors,
)
from .suppression import OFFSET_FREE, OFFSET_REMOVED_DEG, PLAIN_MPC, SUPPRESSION_OFF

STEP_TIME_S = 0.5
#: "good attitude tracking" (Fig. 17), fixed before any run: the run completes and, from GOOD_AFTER_S after the
#: step to the end, the roll error's RMS is at most GOOD_RMS_DEG and its largest |.| at most GOOD_MAX_DEG (the
#: attitude is never lost), in every seed
GOOD_AFTER_S = 1.0
GOOD_RMS_DEG = 2.0
GOOD_MAX_DEG = 5.0
#: Fig. 18 on the ground: step targets drawn from the section's 10-15° by the seed
ARPI_TARGETS_DEG = (10.0, 15.0)
SEED_GROUND_ARPI = SEED_SECTION_V + 1000
#: the sustained contact torque: the target held while the cage skids; the steady offset is the mean roll error
#: over the last OFFSET_WINDOW_S
SKID_TARGET_DEG = 10.0
SKID_SCENES = ("lawn", "hardwood")
OFFSET_WINDOW_S = 1.5
#: a run whose |roll error| after the step exceeds this lost its attitude (the cage rolls over)
LOST_DEG = 30.0


class SurfacesStudy(SectionVStudy):
    name = "fig17"
    figure = "Fig. 17"
    title = "Fig. 17 (section V.D): attitude targets on lawn, hardwood and gravel, contact vehicle"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx, params)
        self.cases = {f"{scene} {deg:g}°": (scene, deg) for scene, deg in PAPER_FIG17_TARGETS_DEG.items()}

    def trials(self) -> list[Trial]:
        return self.grid({c: (scene, self.ground(self.duration_s, angle_deg=deg, step_time_s=STEP_TIME_S))
                          for c, (scene, deg) in self.cases.items()})

    def summary(self, results: list[dict[str, Any]]) -> Section:
        runs = self.split(results, list(self.cases))
        rows = []
        for case in self.cases:
            for s in self.specs:
                rs = runs[(case, s.label)]
                w = [window_errors(_series(r), STEP_TIME_S + GOOD_AFTER_S) for r in rs]
                good = [bool(r.get("ok", True)) and x["rms_deg"] <= GOOD_RMS_DEG and x["max_abs_deg"] <= GOOD_MAX_DEG
                        for r, x in zip(rs, w, strict=True)]
                self.numbers[(case, s.label)] = {"good": good, "rms": [x["rms_deg"] for x in w]}
                rows.append({"surface, target": case, "controller": s.label,
                             "settled_rms_error_deg": mean_sd([x["rms_deg"] for x in w])[0],
                             "settled_max_error_deg": mean_sd([x["max_abs_deg"] for x in w])[0],
                             "good": f"{sum(good)}/{len(good)}",
                             "contact_fraction": mean_sd([num(r, "contact_fraction") for r in rs])[0],
                             "distance_m": mean_sd([num(r, "ground_distance_m") for r in rs])[0],
                             "runs ok": runs_ok(rs)})
        sec = Section(self.title, [
            "The paper's targets per surface (lawn 12°, hardwood 10°, gravel 15°) as roll steps at "
            f"{STEP_TIME_S:g} s from rest on the floor, thrust 80 % of the weight; the scenes' friction and rolling "
            f"resistance from params [contact] (gravel: a bumpy relief). {self.seeds_text()}. 'Good attitude "
            f"tracking' was defined before the runs: the run completes and from {GOOD_AFTER_S:g} s after the step "
            f"to the end the roll error has RMS <= {GOOD_RMS_DEG:g}° and never exceeds {GOOD_MAX_DEG:g}° (the "
            "attitude is never lost). Settled errors: over that window; contact fraction: the share of plant steps "
            "with the cage touching the floor (below 1: it hops)."])
        sec.tables.append(table("fig17_surfaces", "Fig. 17: three surfaces", rows, "Means over seeds."))
        sec.figures.append(runs_figure("fig17_surfaces", "Fig. 17: attitude targets on three surfaces",
                                       "A row per surface, a column per controller; all seeds (the first bold).",
                                       runs, list(self.cases), [s.label for s in self.specs]))
        return sec

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows = []
        for case in self.cases:
            m = self.numbers.get((case, MPC_PID.label))
            if not m:
                continue
            k, g = len(m["good"]), int(sum(m["good"]))
            lo, hi = stats.clopper_pearson(g, k)
            rows.append(claim_row(
                f"Fig. 17: MPC-PID keeps good attitude tracking on {case.split()[0]} ({case.split()[1]} target)",
                "V.D, Fig. 17", "good attitude tracking in different scenarios", set_name,
                f"good in {g}/{k} seeds (settled RMS {_fmt(mean_sd(m['rms'])[0])}°), proportion 95% CI "
                f"[{_fmt(lo)}, {_fmt(hi)}] (Clopper-Pearson); holds when every seed is good",
                verdict=stats.HOLDS if g == k else stats.DOES_NOT_HOLD, ci=(lo, hi), unit="proportion of seeds",
                n=k, method="exact binomial interval (Clopper-Pearson)",
                reading=f"good: settled RMS <= {GOOD_RMS_DEG:g}° and |error| <= {GOOD_MAX_DEG:g}° from "
                        f"{GOOD_AFTER_S:g} s after the step (defined before the runs)"))
        return rows


class GroundArpiStudy(SectionVStudy):
    name = "fig18"
    figure = "Fig. 18"
    title = "Fig. 18 (section V.E): ARPI over ground runs, contact vehicle"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx, params)
        self.n = min(ctx.cfg.arpi_trials, PAPER_FIG18_EXPERIMENTS)

    def amplitude_deg(self, i: int) -> float:
        rng = np.random.default_rng(np.random.SeedSequence([SEED_GROUND_ARPI + i, 0xA2B2]))
        return round(float(rng.uniform(*ARPI_TARGETS_DEG)), 6)

    def trials(self) -> list[Trial]:
        return [make_trial(self.name, f"ground arpi{i}", self.params, s,
                           self.ground(self.ctx.cfg.step_s, angle_deg=self.amplitude_deg(i), step_time_s=STEP_TIME_S),
                           SEED_GROUND_ARPI + i, plant=PLANT, scene=DEFAULT_SCENE)
                for s in self.specs for i in range(self.n)]

    def summary(self, results: list[dict[str, Any]]) -> Section:
        vals = {s.label: [num(r, "arpi") for r in results[j * self.n:(j + 1) * self.n]]
                for j, s in enumerate(self.specs)}
        self.numbers["raw"] = vals
        rows = [{"controller": s.label, "mean": mean_sd(vals[s.label])[0], "SD": mean_sd(vals[s.label])[1],
                 "n": mean_sd(vals[s.label])[2], "paper (real flight, approx.)": PAPER_ARPI.get(s.label, math.nan)}
                for s in self.specs]
        sec = Section(self.title, [
            f"ARPI as in the free-air ARPI study (amplitude / IAE, 1/s; our definition), over {self.n} roll steps "
            f"per controller from rest on {DEFAULT_SCENE}, targets drawn from {ARPI_TARGETS_DEG[0]:g}-"
            f"{ARPI_TARGETS_DEG[1]:g}° by the seed (the same for every controller), {self.ctx.cfg.step_s:g} s each; "
            f"the paper: about {PAPER_FIG18_EXPERIMENTS} experiments."])
        sec.tables.append(table("fig18_ground_arpi", "Fig. 18: ARPI on the ground [1/s]", rows))
        fig = arpi_boxplot(self.specs, vals, f"ARPI over {self.n} ground runs per controller")
        sec.figures.append(Figure("fig18_ground_arpi", "Fig. 18: ARPI on the ground", figure_png(fig),
                                  "Definition ours (the paper gives none): amplitude / IAE."))
        return sec

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        raw = self.numbers.get("raw", {})
        paper = f"about {PAPER_ARPI['MPC-PID']:g} vs about {PAPER_ARPI['PID']:g}"
        for a, b in vs_baselines():
            if a in raw and b in raw:
                rows.append(paired_claim(f"Fig. 18 (contact vehicle): MPC-PID has a higher ARPI than {b} on the ground",
                                         "V.E, Fig. 18", paper, set_name, a=raw[a], b=raw[b], a_label=a, b_label=b,
                                         unit="1/s", lower_is_better=False, reading=READING_ARPI))
        ratio = PAPER_ARPI["MPC-PID"] / PAPER_ARPI["PID"]
        if MPC_PID.label in raw and PID.label in raw:
            iv = stats.ratio_interval(raw[MPC_PID.label], raw[PID.label])
            verdict = (stats.INCONCLUSIVE if not iv.defined
                       else stats.HOLDS if iv.low <= ratio <= iv.high else stats.DOES_NOT_HOLD)
            rows.append(claim_row(
                f"Fig. 18 (contact vehicle): ARPI ratio MPC-PID / PID about {ratio:.2f} (13 / 9) on the ground",
                "V.E, Fig. 18", f"{ratio:.2f} (13 / 9)", set_name,
                f"ratio of means {_fmt(iv.mean)}, {iv.level:.0%} CI [{_fmt(iv.low)}, {_fmt(iv.high)}] (paired "
                f"bootstrap, n = {iv.n}); holds when the paper's ratio lies in the interval", verdict=verdict,
                ci=(iv.low, iv.high), unit="ratio", n=iv.n,
                reading=READING_ARPI + "; comparable only if the paper's ARPI is proportional to ours",
                method="paired bootstrap of the ratio of means (BCa from 10 pairs, seeded)"))
        return rows


class ContactTorqueStudy(SectionVStudy):
    name = "contact_torque"
    figure = "issue 11"
    title = ("Sustained contact torque: a skidding cage's friction against disturbance suppression and an "
             "offset-free observer (contact vehicle; not in the paper)")

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx, params)
        cand = [MPC_PID, SUPPRESSION_OFF, PLAIN_MPC, OFFSET_FREE, PID]
        self.specs = [s for s in cand if s.kind in ctx.available]
        self.cases = {f"{scene} {SKID_TARGET_DEG:g}°": scene for scene in SKID_SCENES}

    def trials(self) -> list[Trial]:
        return self.grid({c: (scene, self.ground(self.duration_s, angle_deg=SKID_TARGET_DEG, step_time_s=STEP_TIME_S))
                          for c, scene in self.cases.items()})

    def summary(self, results: list[dict[str, Any]]) -> Section:
        runs = self.split(results, list(self.cases))
        rows = []
        t_from = self.duration_s - OFFSET_WINDOW_S
        for case in self.cases:
            for s in self.specs:
                rs = runs[(case, s.label)]
                sers = [_series(r) for r in rs]
                w = [window_errors(x, t_from) for x in sers]
                lost = [not r.get("ok", True) or not window_errors(x, STEP_TIME_S)["max_abs_deg"] <= LOST_DEG
                        for r, x in zip(rs, sers, strict=True)]
                off = [math.nan if lo else x["mean_deg"] for x, lo in zip(w, lost, strict=True)]
                self.numbers[(case, s.label)] = {"offset": off, "lost": lost}
                rows.append({"case": case, "controller": s.label, "offset_deg": mean_sd(off)[0],
                             "offset_sd_deg": mean_sd(off)[1],
                             "skid_speed_m_s": mean_sd([ground_speed_m_s(x, t_from) for x in sers])[0],
                             "attitude lost": f"{sum(lost)}/{len(lost)}", "runs ok": runs_ok(rs)})
        sec = Section(self.title, [
            f"The cage starts at rest on lawn and hardwood and the roll target steps to {SKID_TARGET_DEG:g}°: the "
            "tilted thrust drives the cage along the floor while the attitude is held, so the cage cannot roll and "
            "skids, and the floor's sliding friction mu N acts a cage radius below the centre: a sustained roll "
            "torque (R mu N) that lasts as long as the skid. Issue 11 names it the disturbance on which the paper's "
            "suppression (Algorithm 2) and an offset-free MPC (disturbance observer; not the paper's) should be "
            f"compared. Offset: the mean roll error over the last {OFFSET_WINDOW_S:g} s of {self.duration_s:g} s; "
            f"attitude lost: |roll error| beyond {LOST_DEG:g}° after the step (or the run failed). "
            f"{self.seeds_text()}."])
        sec.tables.append(table("contact_torque", "Sustained contact torque while skidding", rows,
                                "Means over seeds."))
        sec.figures.append(runs_figure("contact_torque", "Skidding with the attitude held",
                                       "A row per surface; all seeds (the first bold); each panel its own scale "
                                       "(a lost attitude spans ±180°).", runs, list(self.cases),
                                       [s.label for s in self.specs], sharey=False))
        return sec

    def _pooled(self, a_label: str, b_label: str) -> tuple[list[float], list[float]]:
        a, b = [], []
        for case in self.cases:
            for x, y in zip(self.numbers[(case, a_label)]["offset"], self.numbers[(case, b_label)]["offset"],
                            strict=True):
                a.append(abs(x))
                b.append(abs(y))
        return a, b

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        labels = {s.label for s in self.specs}
        ref = "issue 11 (contact torque); Alg. 2 (IV.B)"
        on, off = MPC_PID.label, SUPPRESSION_OFF.label
        if {on, off} <= labels:
            a, b = self._pooled(on, off)
            rows.append(paired_claim("Algorithm 2's suppression reduces the steady offset of the sustained contact "
                                     "torque (skidding cage)", ref, "yes (its claim for disturbances)", set_name,
                                     a=a, b=b, a_label=on, b_label=off, unit="°", spec=".3f",
                                     what=f"|offset| suppression on minus off, {len(self.cases)} surfaces pooled"))
        of = OFFSET_FREE.label
        for base in (PLAIN_MPC.label, on):
            if not {of, base} <= labels:
                continue
            a, b = self._pooled(of, base)
            row = paired_claim(f"Offset-free MPC removes the steady offset of the sustained contact torque (|offset| "
                               f"< {OFFSET_REMOVED_DEG:g}°, and below {base}'s)", ref + "; not in the paper", "n/a",
                               set_name, a=a, b=b, a_label=of, b_label=base, unit="°", spec=".3f",
                               what=f"|offset| {of} minus {base}")
            lost = sum(sum(self.numbers[(c, of)]["lost"]) for c in self.cases)
            finite = [x for x in a if math.isfinite(x)]
            worst = max(finite) if finite else math.nan
            why = []
            if lost:
                why.append(f"{lost} of {len(a)} runs lost the attitude (offset undefined)")
            if not worst < OFFSET_REMOVED_DEG and finite:
                why.append(f"largest |offset| {worst:.3f}° is not below {OFFSET_REMOVED_DEG:g}°")
            if why:  # not removed, whatever the comparison with the base says
                for r in (row, row.get(ALT_KEY) or {}):
                    r["verdict"] = stats.DOES_NOT_HOLD
                    if "ours" in r:
                        r["ours"] += "; " + "; ".join(why)
            rows.append(row)
        return rows
