"""Physical ranges of numeric configuration fields, declared once beside each dataclass field.

A field declared with :func:`ranged` carries a :class:`Range` in its ``metadata``; :func:`check_ranges` (called
first in each ``__post_init__``) refuses a value that is not a finite number of the right kind or lies outside
its range, in one line naming the field, its unit, the value and the range. Tuples are checked element-wise;
``None`` passes where the field is optional. Tests walk every ranged field of every class (``ranged_fields``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from .errors import ConfigError


@dataclass(frozen=True)
class Range:
    """``lo``..``hi`` in ``unit``; ``lo_open`` / ``hi_open`` exclude the bound; ``integer``: whole numbers only."""

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False

    def describe(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}{')' if self.hi_open else ']'}{unit}"

    def contains(self, v: float) -> bool:
        above = v > self.lo if self.lo_open else v >= self.lo
        below = v < self.hi if self.hi_open else v <= self.hi
        return above and below

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is refused, or None when it is accepted."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return "must be a whole number" if self.integer else "must be a number"
        if self.integer and not isinstance(value, int):
            return "must be a whole number"
        if not math.isfinite(value):
            return "must be finite"
        if not self.contains(value):
            return "is out of range"
        return None


def ranged(default: Any = dataclasses.MISSING, lo: float = -math.inf, hi: float = math.inf, unit: str = "", *,
           lo_open: bool = False, hi_open: bool = False, integer: bool = False) -> Any:
    """A dataclass field with a default and a physical :class:`Range` (in ``metadata["range"]``)."""
    rng = Range(lo, hi, unit, lo_open, hi_open, integer)
    return dataclasses.field(default=default, metadata={"range": rng})


def ranged_fields(cls: type) -> list[tuple[str, Range]]:
    """(field name, range) of every ranged field of a dataclass (for the generic tests)."""
    return [(f.name, f.metadata["range"]) for f in dataclasses.fields(cls) if "range" in f.metadata]


def check_ranges(obj: Any, prefix: str) -> None:
    """Raise ConfigError (one line) for the first ranged field of ``obj`` whose value is refused."""
    for name, rng in ranged_fields(type(obj)):
        value = getattr(obj, name)
        if value is None and _optional(obj, name):
            continue
        items = list(enumerate(value)) if isinstance(value, tuple | list) else [(None, value)]
        for i, v in items:
            why = rng.problem(v)
            if why is not None:
                key = f"{prefix}.{name}" if i is None else f"{prefix}.{name}[{i}]"
                unit = f" {rng.unit}" if rng.unit and not isinstance(v, str) else ""
                raise ConfigError(f"{key} = {v!r}{unit} {why}: must be in {rng.describe()}")


def _optional(obj: Any, name: str) -> bool:
    ann = {f.name: f.type for f in dataclasses.fields(obj)}[name]
    return "None" in str(ann)
