"""Section V (the paper's real-world experiments, Figs. 12-18), simulated on the contact vehicle: the caged
body on the MuJoCo plant backend (``sim.backends.make_plant_backend("mujoco", params, scene)``, built on the
worker from the trial's ``plant`` and ``scene`` names).

This module holds what the section's studies share (seeds, sizes, the metrics read from a run's series, the
side-by-side figures) and the studies of Figs. 12-14; :mod:`.section_v_delay` has Figs. 15-16 and
:mod:`.section_v_surfaces` Figs. 17-18 and the sustained contact torque.

Every study compares PID (Table III), PID (tuned) and MPC-PID on the same seeds (common random numbers: sensor
noise and a small initial attitude offset, :data:`INITIAL_ATTITUDE_SD_DEG`), in the scenes the paper names
(hardwood unless stated; the paper's Figs. 12-16 do not name a surface).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ...params import Params
from .. import stats
from ..report import Figure, Section, Table, figure_png
from ..runner import Trial
from ..trials import RECOVERY_BAND_DEG
from .collision import OVERSHOOT_NOISE_FACTOR, return_numbers
from .common import (
    MPC_PID,
    PID,
    TUNED_LABEL,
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
    mean_sd,
    num,
    paired_claim,
)
from .paper_values import PAPER_FIG14_ATTITUDE_CHANGE_DEG

PLANT = "mujoco"
#: evaluation seeds of section V (disjoint from the tuning seeds 1-99 and the other studies' ranges)
SEED_SECTION_V = 60_000
#: seeded initial roll / pitch / yaw offset (SD per axis) of every section-V run; the cage starts at rest
INITIAL_ATTITUDE_SD_DEG = 0.5
#: where the paper's Figs. 12-16 ran is not said: hardwood (its Fig. 17 names it as one of its three floors)
DEFAULT_SCENE = "hardwood"
SCENE_TITLES = {"lawn": "lawn", "hardwood": "hardwood", "gravel": "gravel", "room": "room"}


def n_seeds(quick: bool, claim_seeds: int) -> int:
    """Seeds per controller and condition: the claim studies' count, at most 4 in a quick run and 10 in a full
    one (the contact plant is slower than the rigid body: docs/section-v.md), at least 3 (a paired interval)."""
    return max(3, min(claim_seeds, 4 if quick else 10))


# ---- metrics read from a run's series (pure functions of arrays: tested against analytic signals) -------------
def return_time_s(t_s: np.ndarray, angle_deg: np.ndarray, t0_s: float, target_deg: float = 0.0,
                  band_deg: float = RECOVERY_BAND_DEG) -> tuple[float, bool]:
    """Time from ``t0_s`` until the angle is inside ``target_deg`` +- ``band_deg`` and stays there to the end:
    the first sample after the last one outside (0 when none after ``t0_s`` is outside). A run that ends outside
    the band never returned: ``(t_end - t0_s, True)``, a lower bound (censored)."""
    t, a = np.asarray(t_s, dtype=float), np.asarray(angle_deg, dtype=float)
    after = t >= t0_s
    if not np.any(after):
        return _nan(), True
    ta, err = t[after], np.abs(a[after] - target_deg)
    outside = np.nonzero(~(err <= band_deg))[0]  # NaN counts as outside
    if outside.size == 0:
        return 0.0, False
    if outside[-1] == err.size - 1:
        return float(ta[-1] - t0_s), True
    return float(ta[outside[-1] + 1] - t0_s), False


def onset_s(t_s: np.ndarray, angle_deg: np.ndarray, t_step_s: float, target_deg: float,
            fraction: float = 0.1) -> float:
    """Lag of the response to a step at ``t_step_s``: the time until the angle has first moved ``fraction`` of the
    way from where it was at the step toward ``target_deg`` (NaN if it never does)."""
    t, a = np.asarray(t_s, dtype=float), np.asarray(angle_deg, dtype=float)
    i0 = int(np.searchsorted(t, t_step_s))
    if i0 >= t.size:
        return _nan()
    span = target_deg - a[i0]
    if span == 0:
        return 0.0
    moved = (a[i0:] - a[i0]) / span
    hit = np.nonzero(moved >= fraction)[0]
    return float(t[i0 + hit[0]] - t_step_s) if hit.size else _nan()


def window_errors(ser: Mapping[str, np.ndarray] | None, t_from_s: float, t_to_s: float = math.inf
                  ) -> dict[str, float]:
    """RMS, largest |.| and mean (signed) of angle minus reference over [t_from_s, t_to_s] (NaN without a
    series)."""
    nan = {"rms_deg": _nan(), "max_abs_deg": _nan(), "mean_deg": _nan()}
    if ser is None:
        return nan
    t = ser["t_s"]
    w = (t >= t_from_s) & (t <= t_to_s)
    e = ser["angle_deg"][w] - ser["ref_deg"][w]
    if e.size == 0:
        return nan
    return {"rms_deg": float(np.sqrt(np.mean(e ** 2))), "max_abs_deg": float(np.max(np.abs(e))),
            "mean_deg": float(np.mean(e))}


def ground_speed_m_s(ser: Mapping[str, np.ndarray] | None, t_from_s: float) -> float:
    """Mean horizontal speed of the cage from ``t_from_s`` to the end (from the series' positions)."""
    if ser is None or "x_m" not in ser:
        return _nan()
    t = ser["t_s"]
    w = t >= t_from_s
    if np.count_nonzero(w) < 2:
        return _nan()
    x, y, tw = ser["x_m"][w], ser["y_m"][w], t[w]
    return float(np.sum(np.hypot(np.diff(x), np.diff(y))) / (tw[-1] - tw[0]))


# ---- shared study machinery ---------------------------------------------------------------------------------------
def segments(*pieces: tuple[str, float, float]) -> dict[str, Any]:
    """A scenario reference (``sim.scenarios.Reference`` plain form) from (kind, duration s, angle deg)."""
    return {"repeat": False, "segments": [{"kind": k, "duration_s": d, "angle_deg": a} for k, d, a in pieces]}


class SectionVStudy(Study):
    """A section-V study: the comparison set on the contact plant, ``self.seeds`` shared by every case."""

    figure = "Fig. ?"
    #: (quick, full) length of each run, s
    durations_s: tuple[float, float] = (4.0, 6.0)

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.specs: list[ControllerSpec] = ctx.comparison(params)
        self.quick = ctx.cfg.quick
        self.duration_s = self.durations_s[0] if self.quick else self.durations_s[1]
        self.seeds = [SEED_SECTION_V + i for i in range(n_seeds(self.quick, ctx.cfg.claim_seeds))]

    def ground(self, duration_s: float, **extra: Any) -> dict[str, Any]:
        return {"kind": "ground-roll", "axis": "roll", "duration_s": duration_s,
                "initial_attitude_sd_deg": INITIAL_ATTITUDE_SD_DEG, **extra}

    def grid(self, cases: Mapping[str, tuple[str, dict[str, Any]]], specs: Sequence[ControllerSpec] | None = None
             ) -> list[Trial]:
        """Trials of every case (name -> (scene, scenario)) x controller x seed, in that order."""
        specs = self.specs if specs is None else specs
        return [make_trial(self.name, case, self.params, s, sc, seed, series=True, plant=PLANT, scene=scene)
                for case, (scene, sc) in cases.items() for s in specs for seed in self.seeds]

    def split(self, results: list[dict[str, Any]], cases: Sequence[str],
              specs: Sequence[ControllerSpec] | None = None) -> dict[tuple[str, str], list[dict[str, Any]]]:
        """The results of :meth:`grid` by (case, controller label)."""
        specs = self.specs if specs is None else specs
        k, out, i = len(self.seeds), {}, 0
        for case in cases:
            for s in specs:
                out[(case, s.label)] = results[i:i + k]
                i += k
        return out

    def seeds_text(self) -> str:
        return (f"{len(self.seeds)} seeds per controller and case (the same for each: sensor noise and an initial "
                f"attitude offset of SD {INITIAL_ATTITUDE_SD_DEG:g}° per axis); MuJoCo contact plant")


def runs_figure(name: str, title: str, caption: str, runs: Mapping[tuple[str, str], Sequence[Any]],
                rows: Sequence[str], cols: Sequence[str], *, ylabel: str = "roll (deg)",
                reference: bool = True, sharey: bool = True) -> Figure:
    """Panels side by side (a row per case, a column per controller or condition): every seed's angle (the first
    one bold) and the reference; ``sharey`` False where one column's runs dwarf the others (a lost attitude)."""
    plt = _plt()
    fig, axes = plt.subplots(len(rows), len(cols), figsize=(3.5 * len(cols), 2.7 * len(rows)), squeeze=False,
                             sharey="row" if sharey else False, sharex=True)
    for i, row in enumerate(rows):
        for j, col in enumerate(cols):
            ax = axes[i][j]
            if (row, col) not in runs:
                ax.axis("off")
                continue
            color = _color(col) or _color(row)
            for k, r in enumerate(runs[(row, col)]):
                ser = _series(r)
                if ser is None:
                    continue
                if k == 0 and reference:
                    ax.plot(ser["t_s"], ser["ref_deg"], "k--", lw=1, label="target")
                ax.plot(ser["t_s"], ser["angle_deg"], color=color, lw=1.4 if k == 0 else 0.6,
                        alpha=1.0 if k == 0 else 0.4, label=col if k == 0 else None)
            ax.set_title(f"{row}: {col}" if row else col, fontsize=8)
            ax.grid(alpha=0.3)
            if i == len(rows) - 1:
                ax.set_xlabel("time (s)")
            if j == 0:
                ax.set_ylabel(ylabel)
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    fig.tight_layout()
    return Figure(name, title, figure_png(fig), caption)


def table(name: str, title: str, rows: list[dict[str, Any]], caption: str = "") -> Table:
    cols = list(rows[0]) if rows else ["controller"]
    return Table(name, title, cols, rows, caption, {c: ".3g" for c in cols})


def runs_ok(rs: Sequence[dict[str, Any]]) -> str:
    return f"{sum(bool(r.get('ok', True)) for r in rs)}/{len(rs)}"


def vs_baselines(a_label: str = MPC_PID.label) -> tuple[tuple[str, str], ...]:
    return ((a_label, PID.label), (a_label, TUNED_LABEL))


# ---- Fig. 12: angle tracking while rolling on the ground ----------------------------------------------------------
#: Fig. 12's target: 10-15° holds and ramps (the paper's curve: a rise, a hold, a reversal), 5.5 s
FIG12_PROFILE = segments(("hold", 0.5, 0.0), ("ramp", 1.0, 12.0), ("hold", 1.5, 12.0), ("ramp", 1.0, -10.0),
                         ("hold", 1.5, -10.0))
FIG12_S = 5.5
#: "the curve's endpoint": the last half second
ENDPOINT_WINDOW_S = 0.5


class GroundTrackingStudy(SectionVStudy):
    name = "fig12"
    figure = "Fig. 12"
    title = "Fig. 12 (section V.A): angle tracking while rolling on the ground, contact vehicle"

    def trials(self) -> list[Trial]:
        return self.grid({"tracking": (DEFAULT_SCENE, self.ground(FIG12_S, reference=FIG12_PROFILE))})

    def summary(self, results: list[dict[str, Any]]) -> Section:
        runs = self.split(results, ["tracking"])
        rows = []
        for s in self.specs:
            rs = runs[("tracking", s.label)]
            end = [window_errors(_series(r), FIG12_S - ENDPOINT_WINDOW_S)["rms_deg"] for r in rs]
            vals = {"rmse_deg": [num(r, "rmse_deg") for r in rs], "endpoint_error_deg": end}
            self.numbers[s.label] = vals
            rows.append({"controller": s.label, "rmse_deg": mean_sd(vals["rmse_deg"])[0],
                         "rmse_sd_deg": mean_sd(vals["rmse_deg"])[1],
                         "endpoint_rms_error_deg": mean_sd(end)[0],
                         "contact_fraction": mean_sd([num(r, "contact_fraction") for r in rs])[0],
                         "distance_rolled_m": mean_sd([num(r, "ground_distance_m") for r in rs])[0],
                         "runs ok": runs_ok(rs)})
        sec = Section(self.title, [
            f"The cage starts at rest on {DEFAULT_SCENE}; the thrust carries 80 % of the weight (tilt-compensated) "
            "and the roll target rises to 12°, holds, and reverses to -10° (10-15° targets as in the paper's "
            "curve): the tilted thrust rolls and skids the cage along the floor while the controller tracks. "
            f"{self.seeds_text()}. RMSE over the whole run; endpoint error: RMS over the last "
            f"{ENDPOINT_WINDOW_S:g} s (the paper: PID's 'substantial tracking errors at the curve's endpoint')."])
        sec.tables.append(table("fig12_ground_tracking", "Fig. 12: tracking on the ground", rows, "Means over seeds."))
        sec.figures.append(runs_figure("fig12_ground_tracking", "Fig. 12: roll while rolling on the ground", "All "
                                       "seeds (the first bold); target dashed.", runs, ["tracking"],
                                       [s.label for s in self.specs]))
        return sec

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows, nm = [], self.numbers
        for a, b in vs_baselines():
            if a in nm and b in nm:
                rows.append(paired_claim(
                    f"Fig. 12: MPC-PID tracks the angle more accurately than {b} during ground motion (RMSE)",
                    "V.A, Fig. 12", "higher tracking accuracy", set_name, a=nm[a]["rmse_deg"], b=nm[b]["rmse_deg"],
                    a_label=a, b_label=b, unit="°", what="roll RMSE rolling on hardwood"))
        if MPC_PID.label in nm and PID.label in nm:
            rows.append(paired_claim(
                "Fig. 12: PID has larger tracking errors than MPC-PID at the curve's endpoint", "V.A, Fig. 12",
                "substantial tracking errors at the curve's endpoint (PID)", set_name,
                a=nm[MPC_PID.label]["endpoint_error_deg"], b=nm[PID.label]["endpoint_error_deg"], a_label="MPC-PID",
                b_label="PID", unit="°", what=f"RMS error over the last {ENDPOINT_WINDOW_S:g} s"))
        return rows


# ---- Figs. 13-14: pushes on the cage ----------------------------------------------------------------------------
PUSH_TIME_S = 1.0
PUSH_DURATION_S = 0.1
#: Fig. 13's push: a horizontal force on the top of the cage (N, over PUSH_DURATION_S); a few degrees of roll
PUSH_FORCE_N = 2.5
#: Fig. 14's push, calibrated once so that MPC-PID's peak roll change on hardwood is about 30° (docs/section-v.md;
#: the table shows the peak of each run, and a test checks the calibration still holds)
LARGE_PUSH_FORCE_N = 6.0


def push(force_n: float, lever_m: float) -> list[dict[str, Any]]:
    """A push on the cage's top: world force -y of ``force_n`` and the roll torque it has about the centre of
    mass ``lever_m`` below (both for PUSH_DURATION_S, the vehicle level: body and world axes coincide)."""
    return [{"kind": "force", "t_s": PUSH_TIME_S, "value": [0.0, -force_n, 0.0], "duration_s": PUSH_DURATION_S},
            {"kind": "torque", "t_s": PUSH_TIME_S, "value": [force_n * lever_m, 0.0, 0.0],
             "duration_s": PUSH_DURATION_S}]


class PushStudy(SectionVStudy):
    name = "fig13_14"
    figure = "Figs. 13-14"
    title = "Figs. 13-14 (section V.B): pushes on the cage resting on the ground, contact vehicle"
    durations_s = (3.0, 4.0)

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx, params)
        c = params.contact
        self.lever_m = c.cage_radius_m + c.cage_center_offset_m  # top of the cage above the centre of mass
        self.cases = {"push (Fig. 13)": PUSH_FORCE_N, "large push (Fig. 14)": LARGE_PUSH_FORCE_N}

    def trials(self) -> list[Trial]:
        return self.grid({case: (DEFAULT_SCENE, self.ground(self.duration_s, angle_deg=0.0,
                                                            disturbances=push(f, self.lever_m)))
                          for case, f in self.cases.items()})

    def summary(self, results: list[dict[str, Any]]) -> Section:
        runs = self.split(results, list(self.cases))
        rows = []
        for case in self.cases:
            for s in self.specs:
                rs = runs[(case, s.label)]
                per = [return_numbers(r, self.duration_s, PUSH_TIME_S) for r in rs]
                vals = {m: [x[m] for x in per] for m in per[0]}
                self.numbers[(case, s.label)] = vals
                rows.append({"case": case, "controller": s.label,
                             **{m: mean_sd(vals[m])[0] for m in ("peak_deviation_deg", "return_time_s",
                                                                 "overshoot_deg", "hold_rms_deg")},
                             "converged": f"{int(sum(vals['converged']))}/{len(rs)}",
                             "never returned": f"{int(sum(vals['censored']))}/{len(rs)}",
                             "distance_rolled_m": mean_sd([num(r, "ground_distance_m") for r in rs])[0]})
        sec = Section(self.title, [
            f"The cage rests on {DEFAULT_SCENE} holding level (thrust 80 % of the weight); at t = {PUSH_TIME_S:g} s "
            f"a push on the top of the cage ({PUSH_DURATION_S * 1000:g} ms: a horizontal force and its roll torque "
            f"about the centre of mass, lever {self.lever_m:g} m): {PUSH_FORCE_N:g} N (Fig. 13) and "
            f"{LARGE_PUSH_FORCE_N:g} N (Fig. 14, calibrated so that MPC-PID's peak is about "
            f"{PAPER_FIG14_ATTITUDE_CHANGE_DEG:g}°). The push tips the cage, which then rolls and skids on the floor "
            f"while the controller levels it. {self.seeds_text()}. Return time: from the push until the roll last "
            f"leaves ±{RECOVERY_BAND_DEG:g}° (a run that never returns counts with the rest of the flight: a lower "
            "bound); overshoot: the largest excursion past level after the first return."])
        sec.tables.append(table("fig13_14_pushes", "Figs. 13-14: pushes on the cage", rows, "Means over seeds."))
        cols = [s.label for s in self.specs]
        sec.figures.append(runs_figure("fig13_push", "Fig. 13: a push on the cage", "All seeds (the first bold).",
                                       runs, ["push (Fig. 13)"], cols))
        sec.figures.append(runs_figure("fig14_large_push", "Fig. 14: a push that turns the attitude by about 30°",
                                       "All seeds (the first bold).", runs, ["large push (Fig. 14)"], cols))
        return sec

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        small, large = self.cases
        for a, b in vs_baselines():
            ma, mb = self.numbers.get((small, a)), self.numbers.get((small, b))
            if not (ma and mb):
                continue
            rows.append(paired_claim(
                f"Fig. 13: MPC-PID suppresses a push on the cage better than {b} (peak deviation)", "V.B, Fig. 13",
                "greater effectiveness in suppressing disturbances", set_name, a=ma["peak_deviation_deg"],
                b=mb["peak_deviation_deg"], a_label=a, b_label=b, unit="°", what="peak |roll| after the push"))
            rows.append(paired_claim(
                f"Fig. 13: MPC-PID recovers from a push on the cage faster than {b}", "V.B, Fig. 13",
                "faster recovery to the desired angle", set_name, a=ma["return_time_s"], b=mb["return_time_s"],
                a_label=a, b_label=b, unit="s",
                what="return time (a run that never returns counts with the rest of the flight)"))
        m = self.numbers.get((large, MPC_PID.label))
        if m:
            k = len(m["converged"])
            conv = int(sum(m["converged"]))
            lo, hi = stats.clopper_pearson(conv, k)
            rows.append(claim_row(
                "Fig. 14: after a push that turns the attitude by about 30°, MPC-PID remains convergent",
                "V.B, Fig. 14", "remains convergent", set_name,
                f"peak {_fmt(mean_sd(m['peak_deviation_deg'])[0])}° (push calibrated to about "
                f"{PAPER_FIG14_ATTITUDE_CHANGE_DEG:g}°); back inside ±{RECOVERY_BAND_DEG:g}° by the end in {conv}/{k} "
                f"seeds, proportion 95% CI [{_fmt(lo)}, {_fmt(hi)}] (Clopper-Pearson); holds when every seed "
                "converges", verdict=stats.HOLDS if conv == k else stats.DOES_NOT_HOLD, ci=(lo, hi),
                unit="proportion of seeds", n=k, method="exact binomial interval (Clopper-Pearson)"))
            band = [OVERSHOOT_NOISE_FACTOR * x for x in m["hold_rms_deg"]]
            rows.append(paired_claim(
                "Fig. 14: MPC-PID overshoots after converging from the 30° push", "V.B, Fig. 14",
                "overshooting occurs after convergence", set_name, a=m["overshoot_deg"], b=band,
                a_label="overshoot", b_label=f"{OVERSHOOT_NOISE_FACTOR:g} x hold RMS error", unit="°",
                lower_is_better=False, margin=0.0, what="overshoot past level vs the hold's own fluctuation"))
        return rows
