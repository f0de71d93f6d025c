"""The paper's simulation study (sections IV-V, Figs. 5-9, 18, Table IV) as seeded trials, figures and tables.

One module per study, each a :class:`~.common.Study` subclass with three methods: ``trials()`` lists its
:class:`~..runner.Trial` objects (plain data), ``summary(results)`` turns the stored results (in trial order)
into a report section (figures, tables, and the numbers its claims read) and ``claims(set_name)`` gives its
rows of the claims table. Nothing here computes a result outside a trial, and no number in a summary comes
from anywhere but the trials' saved data, except the paper's own numbers (:mod:`.paper_values`), which are
shown in columns labelled as the paper's real-flight results.

Seeds: evaluation seeds (Table IV from 10000, ARPI from 20000, single-trial figures 30000) are disjoint
from the tuning seeds (1-99, see :mod:`..tuning`). Every row of Table IV and every controller uses the
same seeds (common random numbers: the comparison is paired).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .arpi import ARPI_DEFINITION, ArpiStudy
from .common import (
    MATERIAL_FRACTION,
    MPC_PID,
    PID,
    SEED_ARPI,
    SEED_SINGLE,
    SEED_TABLE4,
    SIM_OVERRIDES,
    TUNED_LABEL,
    Context,
    ControllerSpec,
    Study,
    StudyConfig,
    make_config,
    make_trial,
    mean_sd,
    merge,
    num,
)
from .delay import DelayStudy
from .disturbance import DisturbanceStudy
from .paper_values import PAPER_ARPI, PAPER_FIG9_OVERSHOOT_BOUND_DEG, PAPER_TABLE4
from .step import StepStudy
from .suppression import SuppressionStudy
from .table4 import TABLE4_ROWS, Table4Study
from .voltage import VoltageStudy

__all__ = [
    "ARPI_DEFINITION", "MATERIAL_FRACTION", "MPC_PID", "PAPER_ARPI", "PAPER_FIG9_OVERSHOOT_BOUND_DEG",
    "PAPER_TABLE4", "PID", "SEED_ARPI", "SEED_SINGLE", "SEED_TABLE4", "SIM_OVERRIDES", "TABLE4_ROWS",
    "TUNED_LABEL", "ArpiStudy", "Context", "ControllerSpec", "DelayStudy", "DisturbanceStudy", "StepStudy",
    "Study", "StudyConfig", "SuppressionStudy", "Table4Study", "VoltageStudy", "claims_rows", "make_config",
    "make_trial", "mean_sd", "merge", "num",
]

#: the order of the claims table within each parameter set
CLAIMS_ORDER = ("table4", "step", "disturbance", "suppression", "delay", "arpi", "voltage")


def claims_rows(per_set: Mapping[str, Mapping[str, Study]]) -> list[dict[str, Any]]:
    """One row per (claim, parameter set): each study's :meth:`~.common.Study.claims`, sets in their order and
    within a set the studies in :data:`CLAIMS_ORDER`."""
    rows: list[dict[str, Any]] = []
    for set_name, studies in per_set.items():
        for name in CLAIMS_ORDER:
            study = studies.get(name)
            if study is not None:
                rows += study.claims(set_name)
    return rows
