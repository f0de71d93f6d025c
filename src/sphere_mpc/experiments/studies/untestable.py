"""Claims of the paper that no study here can test: each row says why and what would make it testable."""

from __future__ import annotations

from typing import Any

from .common import not_testable_row

#: (claim, paper ref, paper says, why, what would make it testable). Fig. 17 (three surfaces) moved to the
#: section-V studies once the contact vehicle existed (issue 11: :mod:`.section_v_surfaces`).
UNTESTABLE: tuple[tuple[str, str, str, str, str], ...] = (
    ("The spherical shell improves ground-collision cushioning", "V, Figs. 10-11", "design claim",
     "not tested: the contact vehicle's cage touches through a contact of one fixed softness (params [contact] "
     "cage_time_constant_s, cage_damping_ratio), the same with or without a shell; the shell's own compliance "
     "(carbon fibre) and a shell-less vehicle to compare with are not modelled",
     "a model of the shell's stiffness and damping and of the vehicle without it"),
)


def untestable_rows(set_name: str) -> list[dict[str, Any]]:
    return [not_testable_row(c, ref, paper, set_name, why, fix) for c, ref, paper, why, fix in UNTESTABLE]
