"""Disturbance suppression (Algorithm 2) under torque pulses, sustained torques, gusts and collisions, with and
without suppression, PID and the offset-free MPC beside; a sweep of Th, Dvalue and decay.

Not a figure of the paper: the paper claims the mechanism (Fig. 7) but shows one collision only. Every case
is a level hover with the disturbance from t = 1 s on roll; seeds vary sensor noise (and the gusts), paired
across controllers (common random numbers). Measures: peak |roll error| after the disturbance, IAE over the
run, and the signed roll error at the end (the steady offset of a sustained torque).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...params import Params
from .. import stats
from ..report import Figure, Section, Table, figure_png
from ..runner import Trial
from .common import (
    ALT_KEY,
    MPC_PID,
    PID,
    Context,
    ControllerSpec,
    Study,
    _plt,
    make_trial,
    mean_sd,
    num,
    paired_claim,
)

SEED_SUPPRESSION = 50_000
T_DIST_S = 1.0

SUPPRESSION_OFF = ControllerSpec("MPC-PID, suppression off", "mpc-pid", {"suppression": False}, base="MPC-PID",
                                 ablation=True)
OFFSET_FREE = ControllerSpec("Offset-free MPC (not in the paper)", "mpc-offset-free")
PLAIN_MPC = ControllerSpec("MPC, torques (offset-free's base)", "mpc")


def _torque(value_nm: float, duration_s: float) -> dict[str, Any]:
    return {"kind": "torque", "t_s": T_DIST_S, "value": [value_nm, 0.0, 0.0], "duration_s": duration_s}


#: case -> (kind of disturbance, scenario additions); "sustained" lasts to the end of the run
CASES: dict[str, tuple[str, dict[str, Any]]] = {
    "pulse 0.8 N m, 50 ms": ("pulse", {"disturbances": [_torque(0.8, 0.05)]}),
    "pulse 0.4 N m, 300 ms": ("pulse", {"disturbances": [_torque(0.4, 0.3)]}),
    "pulse 2.0 N m, 100 ms": ("pulse", {"disturbances": [_torque(2.0, 0.1)]}),
    "pulse 1.0 N m, 200 ms": ("pulse", {"disturbances": [_torque(1.0, 0.2)]}),
    "sustained 0.2 N m": ("sustained", {"disturbances": [_torque(0.2, 100.0)]}),
    "sustained 0.4 N m": ("sustained", {"disturbances": [_torque(0.4, 100.0)]}),
    "gusts 2 m/s": ("gust", {"wind": {"mean_m_s": [0.0, 0.0, 0.0], "gust_std_m_s": 2.0,
                                      "gust_time_constant_s": 0.5}}),
    "collision 120 deg/s": ("collision", {"disturbances": [{"kind": "rate_jump", "t_s": T_DIST_S,
                                                            "value": [math.radians(120.0), 0.0, 0.0]}]}),
}
QUICK_CASES = ("pulse 0.8 N m, 50 ms", "pulse 0.4 N m, 300 ms", "sustained 0.2 N m", "gusts 2 m/s",
               "collision 120 deg/s")
#: the sweep's case: a pulse long enough for the detector to act on while it lasts
SWEEP_CASE = "pulse 0.4 N m, 300 ms"
#: sweep grid: Th as a multiple of the derived default, Dvalue, per-cycle decay
SWEEP_FULL = {"th_factor": (0.25, 0.5, 1.0, 2.0), "gain": (0.1, 0.3, 1.0, 2.0, 4.0), "decay": (0.5, 0.8, 0.95)}
SWEEP_QUICK = {"th_factor": (0.25, 1.0, 2.0), "gain": (0.1, 1.0, 4.0), "decay": (0.8, 0.95)}
#: run length of the sustained-torque cases (quick, full), s
SUSTAINED_S = {True: 6.0, False: 8.0}
#: "removes the steady offset": the remaining |offset| is below this, deg (a tenth of a degree: the order of the
#: sensor noise's effect on the attitude)
OFFSET_REMOVED_DEG = 0.1
#: a ratio of IAE (suppression on / off) within this band of 1 counts as "no effect" in the sweep figure
NO_EFFECT_BAND = 0.02
#: IAE on / off above this counts as "destabilises": checked on four sweep points (Dvalue 1-4), whose runs
#: oscillate at 4-7 Hz with 1.5-9.8 deg peak to peak two seconds after the pulse ended (docs/paper-notes.md)
DESTABILISED_RATIO = 2.0


class SuppressionStudy(Study):
    name = "suppression"
    title = "Disturbance suppression: pulses, sustained torques, gusts, collisions; Th / Dvalue / decay sweep"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        quick = ctx.cfg.quick
        self.cases = list(QUICK_CASES if quick else CASES)
        # 3 seeds at least: a paired interval needs 3 pairs (experiments.stats), even in the quick run
        self.seeds = [SEED_SUPPRESSION + i for i in range(3 if quick else 5)]
        self.duration_s = 3.0 if quick else 4.0
        cand = [PID, MPC_PID, SUPPRESSION_OFF, PLAIN_MPC, OFFSET_FREE]
        self.specs = [s for s in cand if s.kind in ctx.available]
        self.grid = SWEEP_QUICK if quick else SWEEP_FULL
        self.sweep_seeds = self.seeds[:1] if quick else self.seeds[:2]
        mp = params.mpc
        self.sweep_specs = []
        for f in self.grid["th_factor"]:
            for g in self.grid["gain"]:
                for dec in self.grid["decay"]:
                    ov = {"mpc": {"disturbance_threshold_rad_s2": f * mp.disturbance_threshold_rad_s2,
                                  "disturbance_threshold_z_m_s2": f * mp.disturbance_threshold_z_m_s2,
                                  "disturbance_gain": g, "disturbance_decay": dec}}
                    self.sweep_specs.append(((f, g, dec), ControllerSpec(f"MPC-PID Th x{f:g}, Dvalue {g:g}, decay "
                                                                         f"{dec:g}", "mpc-pid", {}, ov)))

    def scenario(self, case: str) -> dict[str, Any]:
        # a sustained torque runs longer: its measure is the offset that remains once the loop has settled
        dur = SUSTAINED_S[self.ctx.cfg.quick] if CASES[case][0] == "sustained" else self.duration_s
        return {"kind": "hover", "duration_s": dur, **CASES[case][1]}

    def trials(self) -> list[Trial]:
        if "mpc-pid" not in self.ctx.available:
            return []
        out = [make_trial(self.name, case, self.params, s, self.scenario(case), seed)
               for case in self.cases for s in self.specs for seed in self.seeds]
        out += [make_trial(self.name, f"sweep {SWEEP_CASE}", self.params, s, self.scenario(SWEEP_CASE), seed)
                for _, s in self.sweep_specs for seed in self.sweep_seeds]
        out += [make_trial(self.name, f"sweep {SWEEP_CASE}", self.params, SUPPRESSION_OFF, self.scenario(SWEEP_CASE),
                           seed) for seed in self.sweep_seeds]
        return out

    def summary(self, results: list[dict[str, Any]]) -> Section:
        sec = Section(self.title, [
            "Level hover; at t = 1 s a roll disturbance: torque pulses (N m over the given time), a sustained "
            "torque (to the end of the run), gusts (wind, Ornstein-Uhlenbeck, 0.5 s), or a collision (roll rate "
            f"jump). {len(self.seeds)} seeds per case, the same for every controller. Peak: largest |roll error| "
            "after t = 1 s; offset: signed roll error at the end (sustained torques fly "
            f"{SUSTAINED_S[self.ctx.cfg.quick]:g} s). Th is the derived default "
            f"({self.params.mpc.disturbance_threshold_rad_s2:g} rad/s², docs/paper-notes.md). The offset-free "
            "MPC is not in the paper (Pannocchia and Rawlings 2003; Maeder, Borrelli and Morari 2009): it sends "
            "torques, so the plain torque MPC is its like-for-like base."])
        if not results:
            return sec
        k = 0
        per: dict[tuple[str, str], dict[str, list[float]]] = {}
        for case in self.cases:
            for s in self.specs:
                vals = {"peak": [], "iae": [], "offset": [], "ok": []}
                for _ in self.seeds:
                    r = results[k]
                    k += 1
                    vals["peak"].append(num(r, "peak_deviation_deg"))
                    vals["iae"].append(num(r, "iae_deg_s"))
                    vals["offset"].append(num(r, "final_error_deg"))
                    vals["ok"].append(bool(r.get("ok", True)))
                per[(case, s.label)] = vals
        rows = []
        for case in self.cases:
            for s in self.specs:
                v = per[(case, s.label)]
                pk, pk_sd, n = mean_sd(v["peak"])
                rows.append({"case": case, "controller": s.label, "peak_deg": pk, "peak_sd_deg": pk_sd,
                             "iae_deg_s": mean_sd(v["iae"])[0], "offset_deg": mean_sd(v["offset"])[0],
                             "runs_ok": f"{sum(v['ok'])}/{len(v['ok'])}"})
        sec.tables.append(Table("suppression_cases", "Disturbance cases (mean over seeds)", list(rows[0]), rows,
                                formats={"peak_deg": ".2f", "peak_sd_deg": ".2f", "iae_deg_s": ".3f",
                                         "offset_deg": ".3f"}))
        self.numbers["per"] = per
        # sweep
        sweep: dict[tuple[float, float, float], list[float]] = {}
        sweep_ok: dict[tuple[float, float, float], bool] = {}
        for key, _ in self.sweep_specs:
            iae, ok = [], True
            for _ in self.sweep_seeds:
                r = results[k]
                k += 1
                iae.append(num(r, "iae_deg_s"))
                ok = ok and bool(r.get("ok", True)) and math.isfinite(iae[-1])
            sweep[key], sweep_ok[key] = iae, ok
        off = [num(results[k + i], "iae_deg_s") for i in range(len(self.sweep_seeds))]
        ratio = {key: float(np.mean(np.array(v) / np.array(off))) if sweep_ok[key] else float("nan")
                 for key, v in sweep.items()}
        self.numbers["sweep"] = ratio
        srows = [{"th_factor": f, "dvalue": g, "decay": d, "iae_ratio_on_off": ratio[(f, g, d)],
                  "effect": _effect(ratio[(f, g, d)])} for (f, g, d) in ratio]
        sec.tables.append(Table("suppression_sweep", f"Sweep on '{SWEEP_CASE}': IAE with / without suppression",
                                list(srows[0]), srows, formats={"iae_ratio_on_off": ".3f"}))
        sec.figures.append(self._case_figure(per))
        sec.figures.append(self._sweep_figure(ratio))
        return sec

    def _case_figure(self, per) -> Figure:
        plt = _plt()
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        x = np.arange(len(self.cases))
        width = 0.8 / max(len(self.specs), 1)
        for j, s in enumerate(self.specs):
            pk = [mean_sd(per[(c, s.label)]["peak"])[0] for c in self.cases]
            off = [abs(mean_sd(per[(c, s.label)]["offset"])[0]) for c in self.cases]
            axes[0].bar(x + j * width, pk, width, label=s.label)
            axes[1].bar(x + j * width, off, width, label=s.label)
        for ax, yl in zip(axes, ("peak |roll error| (deg)", "|roll error| at the end (deg)"), strict=True):
            ax.set_xticks(x + 0.4 - width / 2)
            ax.set_xticklabels(self.cases, rotation=30, ha="right", fontsize=7)
            ax.set_ylabel(yl)
            ax.grid(alpha=0.3, axis="y")
        axes[0].legend(fontsize=7)
        return Figure("suppression_cases", "Disturbance cases with and without suppression", figure_png(fig),
                      "Mean over seeds. Suppression off: the same MPC-PID without Algorithm 2's term. Gusts have no "
                      "onset, so no peak (their IAE is in the table).")

    def _sweep_figure(self, ratio) -> Figure:
        plt = _plt()
        decays = self.grid["decay"]
        ths, gains = self.grid["th_factor"], self.grid["gain"]
        fig, axes = plt.subplots(1, len(decays), figsize=(4.6 * len(decays), 3.6), squeeze=False)
        fig.subplots_adjust(wspace=0.45)
        for ax, dec in zip(axes[0], decays, strict=True):
            m = np.array([[ratio[(f, g, dec)] for g in gains] for f in ths])
            im = ax.imshow(np.where(np.isfinite(m), m, np.nan), cmap="coolwarm", vmin=0.5, vmax=1.5, origin="lower",
                           aspect="auto")
            for i in range(len(ths)):
                for j in range(len(gains)):
                    v = m[i, j]
                    ax.text(j, i, "diverged" if not math.isfinite(v) else f"{v:.2f}", ha="center", va="center",
                            fontsize=7)
            ax.set_xticks(range(len(gains)))
            ax.set_xticklabels([f"{g:g}" for g in gains])
            ax.set_yticks(range(len(ths)))
            ax.set_yticklabels([f"{f:g}" for f in ths])
            ax.set_xlabel("Dvalue")
            ax.set_ylabel("Th / derived default")
            ax.set_title(f"decay {dec:g} per cycle", fontsize=9)
        fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label="IAE on / off")
        return Figure("suppression_sweep", "Where suppression helps, does nothing or destabilises",
                      figure_png(fig), f"'{SWEEP_CASE}'; IAE of MPC-PID with suppression over without (same seeds): "
                      f"below {1 - NO_EFFECT_BAND:g} helps, within ±{NO_EFFECT_BAND:g} nothing, above worse, above "
                      f"{DESTABILISED_RATIO:g} destabilised (a limit cycle that outlasts the pulse); 'diverged' "
                      "where a run did not complete.")

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        per = self.numbers.get("per")
        if not per:
            return rows
        labels = {s.label for s in self.specs}
        on, off = MPC_PID.label, SUPPRESSION_OFF.label
        if {on, off} <= labels:
            for kind, measure, what in (("pulse", "peak", "the peak error of a torque pulse"),
                                        ("sustained", "offset", "the steady offset of a sustained torque"),
                                        ("gust", "iae", "the IAE under gusts"),
                                        ("collision", "peak", "the peak error after a collision")):
                cases = [c for c in self.cases if CASES[c][0] == kind]
                a, b = _paired(per, cases, on, off, measure)
                if not a:
                    continue
                # pairs pooled over the kind's cases (same seeds in each): the interval is of the mean difference
                rows.append(paired_claim(f"Algorithm 2's suppression reduces {what}", "IV.B, Fig. 7, Alg. 2", "yes",
                                         set_name, a=a, b=b, a_label=on, b_label=off, unit=_unit(measure),
                                         spec=".3f", what=f"suppression on minus off, {len(cases)} case(s)"))
        of = OFFSET_FREE.label
        for base in (on, PLAIN_MPC.label):
            if {of, base} <= labels:
                cases = [c for c in self.cases if CASES[c][0] == "sustained"]
                a, b = _paired(per, cases, of, base, "offset")
                if not a:
                    continue
                row = paired_claim(f"Offset-free MPC removes the steady offset of a sustained torque (|offset| < "
                                   f"{OFFSET_REMOVED_DEG:g}°, and below {base}'s)",
                                   "not in the paper (standard comparison)", "n/a", set_name, a=a, b=b, a_label=of,
                                   b_label=base, unit="°", spec=".3f", what=f"|offset| {of} minus {base}")
                worst = max(a)
                if not worst < OFFSET_REMOVED_DEG:  # below the other's perhaps, but not removed: whatever the reading
                    for r in (row, row.get(ALT_KEY) or {}):
                        if r.get("verdict") == stats.HOLDS:
                            r["verdict"] = stats.DOES_NOT_HOLD
                        if "ours" in r:
                            r["ours"] += f"; largest |offset| {worst:.3f}° is not below {OFFSET_REMOVED_DEG:g}°"
                rows.append(row)
        return rows


def _unit(measure: str) -> str:
    return "deg s" if measure == "iae" else "deg"


def _paired(per, cases, a_label, b_label, measure) -> tuple[list[float], list[float]]:
    """Per (case, seed) values of ``measure`` for two controllers (|.| for the offset), pairs with both finite."""
    a, b = [], []
    for c in cases:
        for x, y in zip(per[(c, a_label)][measure], per[(c, b_label)][measure], strict=True):
            if math.isfinite(x) and math.isfinite(y):
                a.append(abs(x) if measure == "offset" else x)
                b.append(abs(y) if measure == "offset" else y)
    return a, b


def _effect(ratio: float) -> str:
    if not math.isfinite(ratio):
        return "destabilises (diverged)"
    if ratio > DESTABILISED_RATIO:
        return "destabilises (IAE more than doubled)"
    if ratio < 1 - NO_EFFECT_BAND:
        return "helps"
    if ratio > 1 + NO_EFFECT_BAND:
        return "worse"
    return "no effect"


