"""Claims of the paper that no study here can test: each row says why and what would make it testable."""

from __future__ import annotations

from typing import Any

from .common import not_testable_row

CONTACT = ("needs the ground-contact (rolling) vehicle of the paper's section V, which this simulation does not "
           "model (another issue)")

#: (claim, paper ref, paper says, why, what would make it testable)
UNTESTABLE: tuple[tuple[str, str, str, str, str], ...] = (
    ("Fig. 17: MPC-PID keeps tracking its targets on lawn, hardwood and gravel", "V.D, Fig. 17",
     "12° (lawn), 10° (hardwood), 15° (gravel) tracked well", f"not tested: {CONTACT}",
     "a contact model of the sphere on the ground with per-surface friction and rolling resistance"),
    ("The spherical shell improves ground-collision cushioning", "V, Figs. 10-11", "design claim",
     f"not tested: {CONTACT}; the shell's compliance is not modelled either",
     "a contact model with the shell's stiffness and damping"),
)


def untestable_rows(set_name: str) -> list[dict[str, Any]]:
    return [not_testable_row(c, ref, paper, set_name, why, fix) for c, ref, paper, why, fix in UNTESTABLE]
