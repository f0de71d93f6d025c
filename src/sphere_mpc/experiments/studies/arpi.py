"""Fig. 18: ARPI (our definition: step amplitude / IAE) over seeded steps; claims: ordering and magnitude."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...params import Params
from .. import stats
from ..report import Figure, Section, Table, figure_png
from ..runner import Trial
from .common import (
    SEED_ARPI,
    TUNED_LABEL,
    Context,
    Study,
    _fmt,
    _nan,
    arpi_boxplot,
    claim_row,
    make_trial,
    mean_sd,
    not_testable_row,
    num,
    paired_claim,
)
from .paper_values import PAPER_ARPI

READING_ARPI = "ARPI = amplitude / IAE (our definition; the paper gives none)"

ARPI_DEFINITION = (
    "ARPI = step amplitude / IAE, where IAE is the integral of |angle - reference| over the "
    "trial (deg s) and the amplitude is in deg: units 1/s, larger is better (a faster, more "
    "precise response integrates less error). The paper gives no formula for ARPI; this "
    "definition is ours."
)


class ArpiStudy(Study):
    name = "arpi"
    title = "ARPI distribution (paper Fig. 18)"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.specs = ctx.comparison(params)

    def amplitude_deg(self, i: int) -> float:
        """Seeded step amplitude of ARPI trial i, 10-30 deg (a fixed function of the seed)."""
        rng = np.random.default_rng(np.random.SeedSequence([SEED_ARPI + i, 0xA2B1]))
        return round(float(rng.uniform(10.0, 30.0)), 6)

    def trials(self) -> list[Trial]:
        c = self.ctx.cfg
        out = []
        for s in self.specs:
            for i in range(c.arpi_trials):
                sc = {
                    "kind": "step",
                    "axis": "roll",
                    "angle_deg": self.amplitude_deg(i),
                    "duration_s": c.step_s,
                }
                out.append(make_trial(self.name, f"arpi{i}", self.params, s, sc, SEED_ARPI + i))
        return out

    def summary(self, results: list[dict[str, Any]]) -> Section:
        n = self.ctx.cfg.arpi_trials
        vals: dict[str, list[float]] = {}
        for j, s in enumerate(self.specs):
            vals[s.label] = [num(r, "arpi") for r in results[j * n : (j + 1) * n]]
        rows = []
        for s in self.specs:
            a = np.array([v for v in vals[s.label] if math.isfinite(v)])
            m, sd, k = mean_sd(vals[s.label])
            rows.append(
                {
                    "controller": s.label,
                    "mean": m,
                    "SD": sd,
                    "median": float(np.median(a)) if a.size else _nan(),
                    "min": float(a.min()) if a.size else _nan(),
                    "max": float(a.max()) if a.size else _nan(),
                    "n": k,
                    "paper (real flight, approx.)": PAPER_ARPI.get(s.label, _nan()),
                }
            )
        self.numbers = {r["controller"]: r for r in rows}
        self.numbers["raw"] = vals
        suffix = "" if self.params is self.ctx.main else f"_{self.params.name}"
        sec = Section(
            f"{self.title} [{self.params.name}]",
            [
                ARPI_DEFINITION,
                f"{n} seeded step trials per controller, amplitudes drawn from 10-30° by the seed (the "
                "same for every "
                "controller). Because the paper does not define ARPI, its values (about 13 and 9) and "
                "ours are not "
                "on a known common scale; only the ordering is comparable.",
            ],
        )
        sec.tables.append(
            Table(
                f"fig18_arpi{suffix}",
                f"ARPI [1/s], {self.params.name}",
                list(rows[0]) if rows else ["controller"],
                rows,
                "",
                {"mean": ".2f", "SD": ".2f", "median": ".2f", "min": ".2f", "max": ".2f"},
            )
        )
        if self.params is self.ctx.main and rows:
            fig = arpi_boxplot(self.specs, vals, f"ARPI over {n} trials per controller ({self.params.name})")
            sec.figures.append(
                Figure(
                    "fig18_arpi",
                    "ARPI distribution",
                    figure_png(fig),
                    "Definition ours (the paper gives none): amplitude / IAE.",
                )
            )
        return sec

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        raw = self.numbers.get("raw", {})
        m = raw.get("MPC-PID")
        paper = f"about {PAPER_ARPI['MPC-PID']:g} vs about {PAPER_ARPI['PID']:g}"
        for lab in ("PID", TUNED_LABEL):
            if m is not None and lab in raw:
                rows.append(paired_claim(f"MPC-PID has a higher ARPI than {lab}", "V.E, Fig. 18", paper, set_name,
                                         a=m, b=raw[lab], a_label="MPC-PID", b_label=lab, unit="1/s",
                                         lower_is_better=False, reading=READING_ARPI))
        paper_ratio = PAPER_ARPI["MPC-PID"] / PAPER_ARPI["PID"]
        if m is not None and "PID" in raw:
            iv = stats.ratio_interval(m, raw["PID"])
            if not iv.defined:
                verdict = stats.INCONCLUSIVE
            else:
                verdict = stats.HOLDS if iv.low <= paper_ratio <= iv.high else stats.DOES_NOT_HOLD
            rows.append(claim_row(
                f"ARPI ratio MPC-PID / PID about {paper_ratio:.2f} (13 / 9)", "V.E, Fig. 18",
                f"{paper_ratio:.2f} (13 / 9)", set_name,
                f"ratio of means {_fmt(iv.mean)}, {iv.level:.0%} CI [{_fmt(iv.low)}, {_fmt(iv.high)}] (paired "
                f"bootstrap, n = {iv.n}); holds when the paper's ratio lies in the interval",
                verdict=verdict, ci=(iv.low, iv.high), unit="ratio", n=iv.n,
                reading=READING_ARPI + "; comparable only if the paper's ARPI is proportional to ours",
                method="paired bootstrap of the ratio of means (BCa from 10 pairs, seeded)"))
        mm = self.numbers.get("MPC-PID", {}).get("mean", _nan())
        pm = self.numbers.get("PID", {}).get("mean", _nan())
        rows.append(not_testable_row(
            f"ARPI about {PAPER_ARPI['MPC-PID']:g} (MPC-PID) and about {PAPER_ARPI['PID']:g} (PID)", "V.E, Fig. 18",
            f"{PAPER_ARPI['MPC-PID']:g} vs {PAPER_ARPI['PID']:g} (no definition given)", set_name,
            f"ours {_fmt(mm)} vs {_fmt(pm)} 1/s; magnitudes not comparable: the paper does not define ARPI, so our "
            "values and its values have no known common scale", "the paper's definition (formula and units) of ARPI",
            reading=READING_ARPI))
        return rows
