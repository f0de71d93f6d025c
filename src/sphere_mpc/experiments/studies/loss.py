"""The Discussion's packet-loss claim: command packets lost at several rates (hold-last on the flight
controller) on the 30° step; claims: MPC-PID converges in every loss scenario, and tracks better than PID at
the highest loss rate."""

from __future__ import annotations

import math
from typing import Any

from ...params import Params
from .. import stats
from ..report import Section, Table
from ..runner import Trial
from .common import (
    SEED_SINGLE,
    Context,
    Study,
    _fmt,
    claim_row,
    make_trial,
    mean_sd,
    num,
    paired_claim,
)


class LossStudy(Study):
    name = "loss"
    title = "Packet loss on the command link (paper Discussion)"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.specs = ctx.comparison(params)

    def scenario(self, loss: float) -> dict[str, Any]:
        c = self.ctx.cfg
        return {"kind": "step", "axis": "roll", "angle_deg": c.step_deg, "duration_s": c.step_s, "loss": loss}

    def trials(self) -> list[Trial]:
        k = self.ctx.cfg.claim_seeds
        return [make_trial(self.name, f"loss{loss:g}", self.params, s, self.scenario(loss), SEED_SINGLE + i)
                for loss in self.ctx.cfg.loss_rates for s in self.specs for i in range(k)]

    def summary(self, results: list[dict[str, Any]]) -> Section:
        c = self.ctx.cfg
        k = c.claim_seeds
        it = iter(results)
        rows = []
        for loss in c.loss_rates:
            for s in self.specs:
                rs = [next(it) for _ in range(k)]
                vals = {"rmse_deg": [num(r, "rmse_deg") for r in rs],
                        "settled": [1.0 if math.isfinite(num(r, "settling_time_s")) else 0.0 for r in rs]}
                self.numbers[(loss, s.label)] = vals
                rows.append({"loss": loss, "controller": s.label, "rmse_deg": mean_sd(vals["rmse_deg"])[0],
                             "settled": f"{int(sum(vals['settled']))}/{k}"})
        suffix = "" if self.params is self.ctx.main else f"_{self.params.name}"
        sec = Section(f"{self.title} [{self.params.name}]", [
            f"30° roll step with each command packet lost with probability {', '.join(f'{x:g}' for x in c.loss_rates)}"
            f" (the flight controller holds the last command); {k} seeds per controller and rate (the same for each). "
            "Settled: inside the ±2 % band by the end of the run."])
        sec.tables.append(Table(f"packet_loss{suffix}", f"Packet loss, {self.params.name}",
                                list(rows[0]) if rows else ["loss"], rows, "Means over the seeds."))
        return sec

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        c = self.ctx.cfg
        k = c.claim_seeds
        per = {loss: self.numbers.get((loss, "MPC-PID")) for loss in c.loss_rates}
        if all(per.values()):
            settled = {loss: int(sum(v["settled"])) for loss, v in per.items()}
            n_all, k_all = k * len(per), sum(settled.values())
            lo, hi = stats.clopper_pearson(k_all, n_all)
            rows.append(claim_row(
                "MPC-PID converges robustly across packet-loss scenarios", "VI (Discussion)",
                "consistent robust convergence across multiple loss scenarios", set_name,
                "settled runs per loss rate: " + ", ".join(f"{loss:g}: {s}/{k}" for loss, s in settled.items())
                + f"; proportion 95% CI [{_fmt(lo)}, {_fmt(hi)}] (Clopper-Pearson); holds when every run settles",
                verdict=stats.HOLDS if k_all == n_all else stats.DOES_NOT_HOLD, ci=(lo, hi),
                unit="proportion of runs", n=n_all, method="exact binomial interval (Clopper-Pearson)"))
        top = max(c.loss_rates)
        m, p = self.numbers.get((top, "MPC-PID")), self.numbers.get((top, "PID"))
        if m and p and top > 0:
            rows.append(paired_claim(
                f"Under {top:.0%} packet loss MPC-PID tracks better than PID", "VI (Discussion)",
                "superior performance over PID (delay and loss handling)", set_name, a=m["rmse_deg"],
                b=p["rmse_deg"], a_label="MPC-PID", b_label="PID", unit="°", what="RMSE"))
        return rows
