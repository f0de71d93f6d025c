"""What every study shares: controller specs, sizes (:class:`StudyConfig`), the :class:`Context`, trials,
result access, plotting helpers, the :class:`Study` base and the claim-row helpers."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...params import Params
from ..report import Section
from ..runner import Trial
from ..trials import params_as_dict

#: Applied to every trial's parameters. The MPC-PID treats a solve slower than ``mpc.max_solve_time_s``
#: (wall clock) as a time-out and falls back: right in real-time flight, but in a simulation it makes the
#: result depend on the machine's load at that instant (and on the executor), so the study lifts the
#: deadline. Computation time is not part of the simulated loop; fallbacks for other reasons still count.
SIM_OVERRIDES: dict[str, Any] = {"mpc": {"max_solve_time_s": 10.0}}

SEED_TABLE4 = 10_000
SEED_ARPI = 20_000
SEED_SINGLE = 30_000


@dataclass(frozen=True)
class ControllerSpec:
    """A controller as the studies name it: ``make_controller`` kind, switches, parameter overrides."""

    label: str
    kind: str
    switches: Mapping[str, Any] = field(default_factory=dict)
    overrides: Mapping[str, Any] = field(default_factory=dict)  # TOML-form, merged onto the params
    #: the label of the controller this spec varies (its colour in the figures); None: its own label
    base: str | None = None
    #: a mechanism of ``base`` switched off (drawn dashed beside it)
    ablation: bool = False

    @property
    def color_label(self) -> str:
        return self.base or self.label


PID = ControllerSpec("PID", "pid")
MPC_PID = ControllerSpec("MPC-PID", "mpc-pid")
#: the MPC-PID with its reference held over the horizon (the reading before issue 10; Algorithm 2 line 14 off)
MPC_PID_NO_PREVIEW = ControllerSpec("MPC-PID, no preview", "mpc-pid", {"preview": False}, base="MPC-PID",
                                    ablation=True)
#: the Table III PID given what the preview gives the MPC, in a PID's form (registry ``pid-ff``): not the paper's
PID_FF = ControllerSpec("PID, reference feedforward", "pid-ff")
TUNED_LABEL = "PID (tuned)"


@dataclass(frozen=True)
class StudyConfig:
    """Sizes and durations of every study (``--quick`` shrinks them; the studies stay the same)."""

    quick: bool = False
    table4_trials: int = 20
    arpi_trials: int = 50
    tracking_s: float = 12.0
    step_s: float = 3.0
    disturbance_s: float = 4.0
    voltage_s: float = 60.0
    voltage_soc_initial: float = 0.35
    step_deg: float = 30.0
    tracking_deg: float = 30.0  # random-steps profile: targets uniform in +-30 deg (the paper's 30 deg step)
    #: Table IV's trajectory (sim.scenarios: "fixed" = one 10-15 deg profile for every trial, "random-steps")
    tracking_profile: str = "fixed"
    #: seeded initial-state spread of the Table IV trials (SD per axis): the seeds vary it, noise and gusts
    tracking_initial_attitude_sd_deg: float = 1.0
    tracking_initial_rate_sd_deg_s: float = 5.0
    delay_steps: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    delay_step_s: float = 0.010  # one outer-loop control period (100 Hz)
    fig8_delay_steps: int = 5
    disturbance_rate_deg_s: float = 120.0
    tune_budget: int = 48
    tune_batch: int = 4  # fixed (not the worker count): the optimiser's path must not depend on it
    tune_seeds: tuple[int, ...] = (1, 2, 3)
    tune_seed: int = 7

    def to_dict(self) -> dict[str, Any]:
        from dataclasses import asdict

        return asdict(self)


def make_config(quick: bool, trials: int | None = None) -> StudyConfig:
    if quick:
        cfg = StudyConfig(
            quick=True,
            table4_trials=4,
            arpi_trials=10,
            tracking_s=6.0,
            step_s=2.5,
            disturbance_s=3.0,
            voltage_s=20.0,
            voltage_soc_initial=0.2,
            tune_budget=8,
            tune_seeds=(1, 2),
        )
    else:
        cfg = StudyConfig()
    if trials is not None:
        from dataclasses import replace

        cfg = replace(cfg, table4_trials=trials, arpi_trials=trials)
    return cfg


@dataclass
class Context:
    cfg: StudyConfig
    sets: list[Params]  # the main set first; Table IV and the claims also run on the others
    available: set[str]  # controller kinds make_controller knows
    tuned: dict[str, dict[str, Any]] = field(default_factory=dict)  # set name -> TOML-form override
    notes: list[str] = field(default_factory=list)

    @property
    def main(self) -> Params:
        return self.sets[0]

    def tuned_spec(self, params: Params) -> ControllerSpec | None:
        ov = self.tuned.get(params.name)
        return ControllerSpec(TUNED_LABEL, "pid", {}, ov) if ov is not None else None

    def comparison(self, params: Params) -> list[ControllerSpec]:
        """PID (Table III), PID (tuned) if tuned, MPC-PID: the three the paper's claims compare."""
        specs = [PID, self.tuned_spec(params), MPC_PID]
        return [s for s in specs if s is not None and s.kind in self.available]


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def make_trial(
    study: str,
    label: str,
    params: Params,
    spec: ControllerSpec,
    scenario: Mapping[str, Any],
    seed: int,
    series: bool = False,
) -> Trial:
    return Trial(
        study=study,
        label=f"{label}|{spec.label}",
        params_name=params.name,
        params=merge(merge(params_as_dict(params), SIM_OVERRIDES), spec.overrides),
        controller=spec.kind,
        switches=dict(spec.switches),
        scenario=dict(scenario),
        seed=seed,
        series=series,
    )


def _nan() -> float:
    return float("nan")


def num(r: Mapping[str, Any] | None, key: str) -> float:
    """A number from a result, NaN if the run failed or did not report it."""
    if not r or not r.get("ok", True):
        return _nan()
    v = r.get(key)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else _nan()


def mean_sd(xs: Sequence[float]) -> tuple[float, float, int]:
    a = np.array([x for x in xs if math.isfinite(x)])
    if a.size == 0:
        return _nan(), _nan(), 0
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0, int(a.size)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


COLORS = {"PID": "tab:red", TUNED_LABEL: "tab:orange", "MPC-PID": "tab:blue",
          "MPC-PID, Tm look-ahead 1 step": "tab:purple", "MPC-PID, no preview": "tab:cyan",
          "PID, reference feedforward": "tab:brown"}


def _color(label: str) -> str | None:
    return COLORS.get(label)


def _series(r: Mapping[str, Any] | None) -> dict[str, np.ndarray] | None:
    if not r or not r.get("ok", True) or "series" not in r:
        return None
    return {k: np.array([np.nan if x is None else x for x in v], dtype=float) for k, v in r["series"].items()}


class Study:
    """Base: a named study with its trials, its summary (tables, figures) and its claims; ``numbers`` holds
    what :meth:`summary` measured for :meth:`claims`."""

    name = "study"
    title = "study"

    def __init__(self, ctx: Context) -> None:
        self.ctx = ctx
        self.numbers: dict[str, Any] = {}

    def trials(self) -> list[Trial]:
        raise NotImplementedError

    def summary(self, results: list[dict[str, Any]]) -> Section:
        raise NotImplementedError

    def claims(self, set_name: str) -> list[dict[str, Any]]:
        """The claims this study tests, from ``numbers`` (filled by :meth:`summary`), as claim rows."""
        return []


#: A "reduces"/"less than" claim holds only when the difference exceeds this fraction: a 0.4 % change in a
#: peak is within what a different noise seed moves, not a mechanism's effect.
MATERIAL_FRACTION = 0.02


def _clearly_less(a: float, b: float) -> bool:
    return a < b * (1.0 - MATERIAL_FRACTION)


def _smaller_or_faster(peak_a: float, peak_b: float, rec_a: float, rec_b: float) -> bool | None:
    """A deviates less than B: a clearly smaller peak, or no larger peak and a clearly faster recovery."""
    if not all(map(math.isfinite, (peak_a, peak_b))):
        return None
    faster = math.isfinite(rec_a) and (not math.isfinite(rec_b) or _clearly_less(rec_a, rec_b))
    return _clearly_less(peak_a, peak_b) or (peak_a <= peak_b and faster)


def _verdict(ok: bool | None) -> str:
    return "not tested" if ok is None else ("holds" if ok else "does not hold")


def _fmt(x: float, spec: str = ".2f") -> str:
    return format(x, spec) if math.isfinite(x) else "n/a"


def claim_row(claim: str, ref: str, paper: str, set_name: str, ours: str, ok: bool | None) -> dict[str, Any]:
    """One row of the claims table: the paper's statement, our number, holds / does not hold / not tested."""
    return {"claim": claim, "paper ref": ref, "paper says": paper, "params": set_name, "ours": ours,
            "verdict": _verdict(ok)}


def claim_adder(rows: list[dict[str, Any]]):
    """``add(claim, ref, paper, set_name, ours, ok)``: append one :func:`claim_row` to ``rows``."""

    def add(claim: str, ref: str, paper: str, set_name: str, ours: str, ok: bool | None) -> None:
        rows.append(claim_row(claim, ref, paper, set_name, ours, ok))

    return add


def tracking_scenario(cfg: StudyConfig) -> dict[str, Any]:
    """Table IV's baseline tracking scenario (TOML form): the configured profile on roll, seeded initial state."""
    return {"kind": "tracking", "axis": "roll", "angle_deg": cfg.tracking_deg, "duration_s": cfg.tracking_s,
            "tracking_profile": cfg.tracking_profile,
            "initial_attitude_sd_deg": cfg.tracking_initial_attitude_sd_deg,
            "initial_rate_sd_deg_s": cfg.tracking_initial_rate_sd_deg_s}
