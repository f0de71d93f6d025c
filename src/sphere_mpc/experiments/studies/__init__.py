"""The paper's simulation study (sections IV-V, Figs. 5-9, 18, Table IV) and its real-world experiments (section V,
Figs. 12-18, simulated on the contact vehicle) as seeded trials, figures and tables.

One module per study, each a :class:`~.common.Study` subclass with three methods: ``trials()`` lists its
:class:`~..runner.Trial` objects (plain data), ``summary(results)`` turns the stored results (in trial order)
into a report section (figures, tables, and the numbers its claims read) and ``claims(set_name)`` gives its
rows of the claims table. Nothing here computes a result outside a trial, and no number in a summary comes
from anywhere but the trials' saved data, except the paper's own numbers (:mod:`.paper_values`), which are
shown in columns labelled as the paper's real-flight results.

Seeds: evaluation seeds (Table IV from 10000, ARPI from 20000, single-trial figures 30000, section V from
60000) are disjoint from the tuning seeds (1-99, see :mod:`..tuning`). Every row of Table IV and every
controller uses the same seeds (common random numbers: the comparison is paired).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .arpi import ARPI_DEFINITION, ArpiStudy
from .collision import CollisionStudy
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
    expand_readings,
    make_config,
    make_trial,
    mean_sd,
    merge,
    num,
)
from .delay import DelayStudy
from .disturbance import DisturbanceStudy
from .loss import LossStudy
from .paper_values import PAPER_ARPI, PAPER_FIG9_OVERSHOOT_BOUND_DEG, PAPER_TABLE4
from .section_v import SEED_SECTION_V, GroundTrackingStudy, PushStudy
from .section_v_delay import GroundDelayStudy
from .section_v_sensitivity import SensitivityStudy
from .section_v_surfaces import ContactTorqueStudy, GroundArpiStudy, SurfacesStudy
from .step import StepStudy
from .suppression import SuppressionStudy
from .table4 import TABLE4_ROWS, Table4Study
from .untestable import untestable_rows
from .voltage import VoltageStudy

__all__ = [
    "ARPI_DEFINITION", "MATERIAL_FRACTION", "MPC_PID", "PAPER_ARPI", "PAPER_FIG9_OVERSHOOT_BOUND_DEG",
    "PAPER_TABLE4", "PID", "SEED_ARPI", "SEED_SECTION_V", "SEED_SINGLE", "SEED_TABLE4", "SIM_OVERRIDES", "TABLE4_ROWS",
    "TUNED_LABEL", "ArpiStudy", "CollisionStudy", "Context", "ControllerSpec", "DelayStudy", "DisturbanceStudy",
    "ContactTorqueStudy", "GroundArpiStudy", "GroundDelayStudy", "GroundTrackingStudy", "PushStudy", "SECTION_V",
    "SensitivityStudy", "SurfacesStudy", "LossStudy", "StepStudy", "Study", "StudyConfig", "SuppressionStudy",
    "Table4Study", "VoltageStudy", "claims_rows",
    "make_config", "make_trial", "mean_sd", "merge", "num",
]

#: the order of the claims table within each parameter set
CLAIMS_ORDER = ("table4", "step", "disturbance", "suppression", "collision", "delay", "loss", "arpi", "voltage",
                "fig12", "fig13_14", "fig15_16", "fig17", "fig18", "contact_torque")
#: section V's studies on the contact vehicle (main parameter set only), in the report's order
SECTION_V = (GroundTrackingStudy, PushStudy, GroundDelayStudy, SurfacesStudy, SensitivityStudy, GroundArpiStudy,
             ContactTorqueStudy)


def claims_rows(per_set: Mapping[str, Mapping[str, Study]]) -> list[dict[str, Any]]:
    """One row per (claim, parameter set): each study's :meth:`~.common.Study.claims`, sets in their order and
    within a set the studies in :data:`CLAIMS_ORDER` (a study not named there has its rows last), then the claims
    no study can test (:mod:`.untestable`); a row whose verdict differs without the resolution rule gets its
    significance-only twin beside it (:func:`~.common.expand_readings`)."""
    rows: list[dict[str, Any]] = []
    for i, (set_name, studies) in enumerate(per_set.items()):
        names = [n for n in CLAIMS_ORDER if n in studies] + [n for n in studies if n not in CLAIMS_ORDER]
        for name in names:
            rows += studies[name].claims(set_name)
        if i == 0:  # claims no study can test: once, on the main set
            rows += untestable_rows(set_name)
    return expand_readings(rows)
