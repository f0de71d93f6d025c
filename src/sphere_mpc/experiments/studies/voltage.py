"""Supply-voltage compensation (eq. 12) with a sagging battery; claim: compensation keeps the flight steadier."""

from __future__ import annotations

from typing import Any

from ...params import Params
from ..report import Figure, Section, Table, figure_png
from ..runner import Trial
from .common import (
    MPC_PID,
    PID,
    SEED_SINGLE,
    Context,
    ControllerSpec,
    Study,
    _color,
    _plt,
    _series,
    make_trial,
    mean_sd,
    num,
    paired_claim,
)


class VoltageStudy(Study):
    name = "voltage"
    title = "Supply-voltage compensation with a sagging battery (eq. 12)"

    def __init__(self, ctx: Context, params: Params) -> None:
        super().__init__(ctx)
        self.params = params
        self.specs = []
        for base in (PID, MPC_PID):
            if base.kind in ctx.available:
                for on in (True, False):
                    self.specs.append(
                        ControllerSpec(
                            f"{base.label}, compensation {'on' if on else 'off'}",
                            base.kind,
                            {"voltage_compensation": on},
                            base=base.label,
                            ablation=not on,
                        )
                    )

    def scenario(self) -> dict[str, Any]:
        c = self.ctx.cfg
        return {
            "kind": "tracking",
            "axis": "roll",
            "angle_deg": 10.0,
            "duration_s": c.voltage_s,
            "tracking_hold_s": [2.0, 4.0],
            "tracking_profile": "random-steps",  # its own seeded +-10 deg steps (the Table IV profile is not it)
            "battery_soc_initial": c.voltage_soc_initial,
        }

    def trials(self) -> list[Trial]:
        return [
            make_trial(self.name, "sag", self.params, s, self.scenario(), SEED_SINGLE + i, series=i == 0)
            for s in self.specs
            for i in range(self.ctx.cfg.claim_seeds)
        ]

    def summary(self, results: list[dict[str, Any]]) -> Section:
        c = self.ctx.cfg
        cols = [
            "controller",
            "rmse_deg",
            "max_error_deg",
            "altitude_drift_m",
            "voltage_start_v",
            "voltage_end_v",
        ]
        k = c.claim_seeds
        rows = []
        for j, s in enumerate(self.specs):
            rs = results[j * k : (j + 1) * k]
            vals = {m: [num(r, m) for r in rs] for m in cols[1:]}
            self.numbers[s.label] = vals
            rows.append({"controller": s.label, **{m: mean_sd(v)[0] for m, v in vals.items()}})
        results = results[::k]  # the figure draws the first seed
        sec = Section(
            f"{self.title} [{self.params.name}]",
            [
                f"Means over {c.claim_seeds} seeds. A {c.voltage_s:g} s tracking flight (roll steps within ±10°) "
                "starting at state of charge "
                f"{c.voltage_soc_initial:g}: the pack's terminal voltage sags under load. With "
                "compensation the "
                "flight controller maps rotor speed to ESC duty through eq. 12 with the measured "
                "voltage; without, "
                "with the fixed calibration voltage."
            ],
        )
        sec.tables.append(
            Table(
                "voltage_compensation",
                f"Sagging battery, {self.params.name}",
                cols,
                rows,
                formats={"altitude_drift_m": ".3f", "voltage_start_v": ".2f", "voltage_end_v": ".2f"},
            )
        )
        plt = _plt()
        fig, (a1, a3, a2) = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for s, r in zip(self.specs, results, strict=True):
            ser = _series(r)
            if ser is None:
                continue
            col = _color(s.color_label)
            ls = "--" if s.ablation else "-"
            a1.plot(ser["t_s"], ser["angle_deg"] - ser["ref_deg"], ls, color=col, lw=0.8, label=s.label)
            if "voltage_v" in ser:
                a2.plot(ser["t_s"], ser["voltage_v"], ls, color=col, lw=0.8, label=s.label)
            if "z_m" in ser:
                a3.plot(ser["t_s"], ser["z_m"], ls, color=col, lw=0.8, label=s.label)
        a1.set_ylabel("roll error (deg)")
        a2.set_ylabel("battery voltage (V)")
        a3.set_ylabel("altitude (m)")
        a2.set_xlabel("time (s)")
        a1.legend(fontsize=7)
        for ax in (a1, a3, a2):
            ax.grid(alpha=0.3)
        sec.figures.append(
            Figure(
                "voltage_compensation",
                "Sagging battery, voltage compensation on/off",
                figure_png(fig),
                "Solid: compensation on; dashed: off.",
            )
        )
        return sec

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        nm = self.numbers
        for base in ("PID", "MPC-PID"):
            on, off = nm.get(f"{base}, compensation on"), nm.get(f"{base}, compensation off")
            if on and off:
                rows.append(paired_claim(
                    f"Voltage compensation keeps the flight steadier as the battery sags ({base})", "III, eq. 12",
                    "yes (design claim)", set_name, a=on["altitude_drift_m"], b=off["altitude_drift_m"],
                    a_label="on", b_label="off", unit="m", spec=".3f", what="altitude drift"))
        return rows
