"""Fig. 17's verdicts against the modelling choices the paper does not state: the gravel's relief
(``contact.gravel_bump_height_m``), the share of the weight the thrust carries in ``ground-roll``
(``Scenario.thrust_fraction``; the floor carries the rest) and the run length (on gravel the cage speeds up
with time).

The same runs as Fig. 17 (:mod:`.section_v_surfaces`: the paper's target per surface, a roll step at 0.5 s from
rest, the same seeds and the same "good" criterion) on a grid of bump heights x thrust fractions (gravel) and
thrust fractions (lawn, hardwood: no relief). A cell's bump height travels in the trial's parameter set (a trial
carries the full set in its TOML form, so the override is part of the trial's key and reaches the worker's
MuJoCo scene without any extra field); its thrust fraction in the scenario. The run-length reading needs no
trials of its own: the criterion is re-evaluated on each run's series over windows that end earlier.

Informative only (no claim rows): it says where Fig. 17's verdicts flip, not whether the paper is right.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...params import Params
from ..report import Figure, Section, figure_png
from ..runner import Trial
from .common import MPC_PID, PID, Context, _fmt, _plt, _series, make_trial, mean_sd, num
from .paper_values import PAPER_FIG17_TARGETS_DEG
from .section_v import PLANT, SectionVStudy, runs_ok, table, window_errors
from .section_v_surfaces import GOOD_AFTER_S, GOOD_MAX_DEG, GOOD_RMS_DEG, STEP_TIME_S

#: the thrust share of Fig. 17's runs (``sim.scenarios``' ground-roll default); the grid's other values
DEFAULT_THRUST_FRACTION = 0.8
THRUST_FRACTIONS = (0.6, 0.7, 0.8, 0.9)
#: gravel relief [m]: flat (a heightfield 1 µm high: scenes.py's floor for 0) up to twice the default 1 cm; 1 and
#: 2.5 mm added after a first look showed the verdict flips below 5 mm
BUMP_HEIGHTS_M = (0.0, 0.001, 0.0025, 0.005, 0.01, 0.02)
QUICK_BUMP_HEIGHTS_M = (0.0, 0.005, 0.01, 0.02)
#: quick: lawn and hardwood at the two ends only (Fig. 17 runs them at the default 0.8)
QUICK_FLAT_THRUST_FRACTIONS = (0.6, 0.9)
#: quick mode: two seeds, 4 s (Fig. 17's quick length, so its gravel cell is Fig. 17's runs), PID and MPC-PID
QUICK_SEEDS = 2
QUICK_SPECS = (PID, MPC_PID)
#: ends of the windows over which the run-length reading re-evaluates "good" (those within the run)
RUN_ENDS_S = (2.5, 3.0, 4.0, 5.0, 6.0)


@dataclass(frozen=True)
class Cell:
    """One grid point: a surface, its bump height (gravel only; None: the surface has no relief) and the thrust
    share of the weight."""

    surface: str
    bump_m: float | None
    thrust_fraction: float

    @property
    def label(self) -> str:
        relief = f" {self.bump_m * 100:g} cm" if self.bump_m is not None else ""
        return f"{self.surface}{relief}, thrust {self.thrust_fraction:g}"

    @property
    def row(self) -> str:
        return f"{self.surface} {self.bump_m * 100:g} cm" if self.bump_m is not None else self.surface


def grid_cells(quick: bool, default_bump_m: float) -> list[Cell]:
    """Full: gravel's bump heights x thrust fractions, lawn and hardwood x thrust fractions. Quick: gravel's bump
    heights at the default thrust and the thrust fractions at the default bump (a cross), lawn and hardwood x
    thrust fractions at the two ends."""
    cells: list[Cell] = []
    if quick:
        cells += [Cell("gravel", h, DEFAULT_THRUST_FRACTION) for h in QUICK_BUMP_HEIGHTS_M]
        cells += [Cell("gravel", default_bump_m, f) for f in THRUST_FRACTIONS if f != DEFAULT_THRUST_FRACTION]
        cells += [Cell(s, None, f) for s in ("lawn", "hardwood") for f in QUICK_FLAT_THRUST_FRACTIONS]
    else:
        cells += [Cell("gravel", h, f) for h in BUMP_HEIGHTS_M for f in THRUST_FRACTIONS]
        cells += [Cell(s, None, f) for s in ("lawn", "hardwood") for f in THRUST_FRACTIONS]
    return list(dict.fromkeys(cells))  # the default bump may be one of the listed heights


def with_bump(params: Params, bump_m: float | None) -> Params:
    """The parameter set with the gravel relief overridden (unchanged for None)."""
    if bump_m is None:
        return params
    return dataclasses.replace(params, contact=dataclasses.replace(params.contact, gravel_bump_height_m=bump_m))


def good_runs(results: Sequence[dict[str, Any]], t_to_s: float = math.inf) -> tuple[list[bool], list[dict]]:
    """Fig. 17's criterion per run over [step + GOOD_AFTER_S, t_to_s], and the window's errors."""
    w = [window_errors(_series(r), STEP_TIME_S + GOOD_AFTER_S, t_to_s) for r in results]
    good = [bool(r.get("ok", True)) and x["rms_deg"] <= GOOD_RMS_DEG and x["max_abs_deg"] <= GOOD_MAX_DEG
            for r, x in zip(results, w, strict=True)]
    return good, w


def flips_text(values: Sequence[float], all_good: Sequence[bool], fmt: str) -> str:
    """Where the verdict (every seed good) holds along one axis of the grid, in words."""
    yes = [fmt.format(v) for v, g in zip(values, all_good, strict=True) if g]
    no = [fmt.format(v) for v, g in zip(values, all_good, strict=True) if not g]
    if not no:
        return "good at every value (" + ", ".join(yes) + ")"
    if not yes:
        return "good at none (" + ", ".join(no) + ")"
    return "good at " + ", ".join(yes) + "; not at " + ", ".join(no)


class SensitivityStudy(SectionVStudy):
    # durations_s: Fig. 17's (the base class's default), so its default cell is Fig. 17's runs
    name = "fig17_sensitivity"
    figure = "Fig. 17"
    title = ("Fig. 17: how its verdicts move with the unstated choices (gravel relief, thrust share, run length), "
             "contact vehicle")

    def __init__(self, ctx: Context, params: Params, cells: Sequence[Cell] | None = None) -> None:
        super().__init__(ctx, params)
        self.default_bump_m = params.contact.gravel_bump_height_m
        self.cells = list(cells) if cells is not None else grid_cells(self.quick, self.default_bump_m)
        if self.quick:
            self.seeds = self.seeds[:QUICK_SEEDS]
            self.specs = [s for s in self.specs if s in QUICK_SPECS]
        self.run_ends_s = [t for t in RUN_ENDS_S if STEP_TIME_S + GOOD_AFTER_S < t < self.duration_s]
        self.run_ends_s.append(self.duration_s)

    def scenario(self, cell: Cell) -> dict[str, Any]:
        return self.ground(self.duration_s, angle_deg=PAPER_FIG17_TARGETS_DEG[cell.surface],
                           step_time_s=STEP_TIME_S, thrust_fraction=cell.thrust_fraction)

    def trials(self) -> list[Trial]:
        return [make_trial(self.name, c.label, with_bump(self.params, c.bump_m), s, self.scenario(c), seed,
                           series=True, plant=PLANT, scene=c.surface)
                for c in self.cells for s in self.specs for seed in self.seeds]

    def summary(self, results: list[dict[str, Any]]) -> Section:
        runs = self.split(results, [c.label for c in self.cells])
        rows, ends_rows = [], []
        for c in self.cells:
            for s in self.specs:
                rs = runs[(c.label, s.label)]
                good, w = good_runs(rs)
                self.numbers[(c, s.label)] = {"good": good, "rms": [x["rms_deg"] for x in w],
                                              "distance": [num(r, "ground_distance_m") for r in rs]}
                rows.append({"surface": c.surface, "bump_cm": c.bump_m * 100 if c.bump_m is not None else math.nan,
                             "thrust_fraction": c.thrust_fraction, "controller": s.label,
                             "good": f"{sum(good)}/{len(good)}",
                             "settled_rms_error_deg": mean_sd([x["rms_deg"] for x in w])[0],
                             "settled_max_error_deg": mean_sd([x["max_abs_deg"] for x in w])[0],
                             "distance_m": mean_sd(self.numbers[(c, s.label)]["distance"])[0],
                             "contact_fraction": mean_sd([num(r, "contact_fraction") for r in rs])[0],
                             "runs ok": runs_ok(rs)})
                if c.thrust_fraction == DEFAULT_THRUST_FRACTION and c.bump_m in (None, self.default_bump_m):
                    row: dict[str, Any] = {"cell": c.label, "controller": s.label}
                    for t_end in self.run_ends_s:
                        g = good_runs(rs, t_end)[0]
                        row[f"good to {t_end:g} s"] = f"{sum(g)}/{len(g)}"
                    ends_rows.append(row)
        sec = Section(self.title, [
            "Fig. 17's runs (the paper's target per surface as a roll step at "
            f"{STEP_TIME_S:g} s from rest, {self.duration_s:g} s, its 'good' criterion: from {GOOD_AFTER_S:g} s "
            f"after the step the roll error has RMS <= {GOOD_RMS_DEG:g}° and never exceeds {GOOD_MAX_DEG:g}°) on a "
            "grid of the choices the paper does not state: the gravel's bump height (params "
            f"contact.gravel_bump_height_m, default {self.default_bump_m * 100:g} cm on a "
            f"{self.params.contact.gravel_cell_m * 100:g} cm grid; 0 is a heightfield 1 µm high with gravel's "
            "friction) and the share of the weight the thrust carries (the floor carries the rest: more normal "
            f"force, more friction; default {DEFAULT_THRUST_FRACTION:g}). The cell at the defaults is Fig. 17's "
            f"case on its first seeds. {self.seeds_text()}; controllers: "
            f"{', '.join(s.label for s in self.specs)}. Distance: straight-line from start to end (a cage that "
            "the push cannot slide stays put; a tipped one may still roll away).",
            *self._flip_sentences()])
        sec.tables.append(table("fig17_sensitivity", "Fig. 17: the criterion over the grid", rows,
                                "Means over seeds; bump_cm NaN: a surface without relief."))
        if ends_rows:
            sec.tables.append(table("fig17_sensitivity_run_length",
                                    "Fig. 17: the criterion over windows ending earlier (defaults)", ends_rows,
                                    f"The same runs; 'good to T s': the criterion from {STEP_TIME_S + GOOD_AFTER_S:g}"
                                    " s to T s only."))
        sec.figures.append(self._figure())
        return sec

    def _all_good(self, cell: Cell, label: str) -> bool | None:
        m = self.numbers.get((cell, label))
        return None if m is None else all(m["good"])

    def _flip_sentences(self) -> list[str]:
        out = []
        for s in self.specs:
            parts = []
            line = [c for c in self.cells if c.surface == "gravel" and c.thrust_fraction == DEFAULT_THRUST_FRACTION]
            if len(line) > 1:
                line.sort(key=lambda c: c.bump_m)
                parts.append(f"on gravel at thrust {DEFAULT_THRUST_FRACTION:g}, by bump height: " + flips_text(
                    [c.bump_m * 100 for c in line], [bool(self._all_good(c, s.label)) for c in line], "{:g} cm"))
            by_thrust = {f: sorted((c for c in self.cells if c.surface == "gravel" and c.thrust_fraction == f),
                                   key=lambda c: c.bump_m) for f in THRUST_FRACTIONS}
            if sum(len(v) > 1 for v in by_thrust.values()) > 1:  # a full grid: the relief each thrust tolerates
                tol = []
                for f, col in by_thrust.items():
                    ok = [c.bump_m for c in col if self._all_good(c, s.label)]
                    tol.append(f"{f:g}: " + (f"{max(ok) * 100:g} cm" if ok else "none"))
                parts.append("on gravel, the largest bump height with every seed good, by thrust fraction: "
                             + ", ".join(tol))
            for surface in ("gravel", "lawn", "hardwood"):
                bump = self.default_bump_m if surface == "gravel" else None
                col = sorted((c for c in self.cells if c.surface == surface and c.bump_m == bump),
                             key=lambda c: c.thrust_fraction)
                if len(col) > 1:
                    where = f"{surface} ({bump * 100:g} cm)" if bump is not None else surface
                    parts.append(f"on {where}, by thrust fraction: " + flips_text(
                        [c.thrust_fraction for c in col], [bool(self._all_good(c, s.label)) for c in col], "{:g}"))
            if parts:
                out.append(f"{s.label} (good = every seed good): " + "; ".join(parts) + ".")
        return out

    def _figure(self) -> Figure:
        """A heat map per controller: rows surface (gravel by bump height), columns thrust fraction; colour the
        share of seeds good, text k/n, settled RMS and distance rolled."""
        plt = _plt()
        rows = list(dict.fromkeys(c.row for c in sorted(self.cells, key=lambda c: (
            c.surface != "gravel", c.surface, c.bump_m if c.bump_m is not None else 0.0))))
        cols = sorted({c.thrust_fraction for c in self.cells})
        at = {(c.row, c.thrust_fraction): c for c in self.cells}
        fig, axes = plt.subplots(1, len(self.specs), figsize=(4.0 * len(self.specs) + 1.0, 0.75 * len(rows) + 1.6),
                                 squeeze=False, sharey=True)
        im = None
        for j, s in enumerate(self.specs):
            ax = axes[0][j]
            share = np.full((len(rows), len(cols)), np.nan)
            for (ri, r), (ci, f) in ((a, b) for a in enumerate(rows) for b in enumerate(cols)):
                c = at.get((r, f))
                m = self.numbers.get((c, s.label)) if c else None
                if not m:
                    continue
                g = m["good"]
                share[ri, ci] = sum(g) / len(g) if g else np.nan
                rms = mean_sd(m["rms"])[0]
                d = mean_sd(m["distance"])[0]
                ax.text(ci, ri, f"{sum(g)}/{len(g)}\n{_fmt(rms)}°\n{_fmt(d)} m", ha="center", va="center",
                        fontsize=6)
            im = ax.imshow(share, vmin=0.0, vmax=1.0, cmap="RdYlGn", aspect="auto")
            ax.set_xticks(range(len(cols)), [f"{f:g}" for f in cols])
            ax.set_yticks(range(len(rows)), rows)
            ax.set_xlabel("thrust / weight")
            ax.set_title(s.label, fontsize=9)
        if im is not None:
            fig.colorbar(im, ax=axes[0].tolist(), label="share of seeds good", shrink=0.8)
        return Figure("fig17_sensitivity", "Fig. 17: the 'good' criterion over relief and thrust share",
                      figure_png(fig), "Colour: share of seeds good; text: good/seeds, mean settled RMS error, mean "
                                       "distance rolled; blank: not run (quick: a cross through the defaults).")
