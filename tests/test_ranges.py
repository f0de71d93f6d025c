"""Every numeric field of every parameter set and scenario declares a physical range, and it holds (issue 12 s. 1).

The walk is generic: each ranged field of each class gets values just outside its range, NaN and infinities
(refused in one line naming the field, its unit and the value) and values inside it (accepted, or refused by a
rule that ties it to another field, never by its own range).
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import replace
from typing import get_args, get_type_hints

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sphere_mpc import params as P
from sphere_mpc.errors import ConfigError
from sphere_mpc.ranges import Range, ranged_fields
from sphere_mpc.sim.scenarios import Reference, Scenario, Segment
from sphere_mpc.sim.vehicle import Disturbance, Wind

#: class -> (a valid instance, the prefix its messages use)
BASES = {
    P.VehicleParams: (P.VehicleParams(), "vehicle"),
    P.BatteryParams: (P.BatteryParams(), "battery"),
    P.EscParams: (P.EscParams(), "esc"),
    P.SensorParams: (P.SensorParams(), "sensors"),
    P.TimingParams: (P.TimingParams(), "timing"),
    P.PidGains: (P.PidGains(0.1, 0.0, 0.0), "gain"),
    P.PidParams: (P.PidParams(), "pid"),
    P.MpcParams: (P.MpcParams(), "mpc"),
    Scenario: (Scenario(), "scenario"),
    Wind: (Wind(), "wind"),
    Disturbance: (Disturbance("torque", 1.0, (0.0, 0.0, 0.0)), "disturbance"),
    Segment: (Segment("hold", 1.0), "reference segment"),
    Reference: (Reference(t_s=(0.0, 1.0), angle_deg=(0.0, 1.0)), "scenario reference"),
}
FIELDS = [(cls, name, rng) for cls in BASES for name, rng in ranged_fields(cls)]
IDS = [f"{cls.__name__}.{name}" for cls, name, _ in FIELDS]


def _numeric(hint) -> bool:
    if hint in (int, float):
        return True
    args = [a for a in get_args(hint) if a is not type(None) and a is not Ellipsis]
    return bool(args) and all(a in (int, float) for a in args)


@pytest.mark.parametrize("cls", list(BASES), ids=lambda c: c.__name__)
def test_every_numeric_field_declares_a_range(cls):
    hints = get_type_hints(cls)
    ranged = {n for n, _ in ranged_fields(cls)}
    numeric = {f.name for f in dataclasses.fields(cls) if _numeric(hints[f.name])}
    assert numeric - ranged == set()


def _with(cls, name: str, value):
    """The base instance of ``cls`` with field ``name`` (its first entry, for a tuple) set to ``value``."""
    base, _ = BASES[cls]
    cur = getattr(base, name)
    if isinstance(cur, tuple):
        cur = cur if cur else (0.0,)
        value = (value, *cur[1:])
    return replace(base, **{name: value})


def _own_range_error(msg: str, prefix: str, name: str) -> bool:
    return re.match(rf"{re.escape(prefix)}\.{name}(\[\d+\])? = ", msg) is not None


def _outside(rng: Range) -> st.SearchStrategy:
    bad = [st.just(math.nan), st.just(math.inf), st.just(-math.inf)]
    if math.isfinite(rng.lo):
        edge = rng.lo if rng.lo_open else math.nextafter(rng.lo, -math.inf)
        bad.append(st.floats(max_value=edge, allow_nan=False, allow_infinity=False))
    if math.isfinite(rng.hi):
        edge = rng.hi if rng.hi_open else math.nextafter(rng.hi, math.inf)
        bad.append(st.floats(min_value=edge, allow_nan=False, allow_infinity=False))
    if rng.integer:
        bad = [st.integers(max_value=int(rng.lo) - 1), st.integers(min_value=int(rng.hi) + 1),
               st.just(1.5), st.just(True), st.just(math.nan)]
    return st.one_of(bad)


def _inside(rng: Range) -> st.SearchStrategy:
    if rng.integer:
        return st.integers(min_value=int(rng.lo), max_value=min(int(rng.hi), int(rng.lo) + 10_000))
    return st.floats(min_value=rng.lo, max_value=rng.hi, exclude_min=rng.lo_open, exclude_max=rng.hi_open,
                     allow_nan=False, allow_infinity=False)


@pytest.mark.parametrize("cls, name, rng", FIELDS, ids=IDS)
@settings(max_examples=20, deadline=None)
@given(data=st.data())
def test_values_outside_the_range_are_refused_naming_field_unit_and_value(cls, name, rng, data):
    value = data.draw(_outside(rng))
    with pytest.raises(ConfigError) as exc:
        _with(cls, name, value)
    msg = str(exc.value)
    prefix = BASES[cls][1]
    assert f"{prefix}.{name}" in msg and repr(value) in msg and "\n" not in msg
    assert rng.unit in msg and rng.describe() in msg


@pytest.mark.parametrize("cls, name, rng", FIELDS, ids=IDS)
@settings(max_examples=20, deadline=None)
@given(data=st.data())
def test_values_inside_the_range_pass_the_fields_own_check(cls, name, rng, data):
    value = data.draw(_inside(rng))
    prefix = BASES[cls][1]
    try:
        obj = _with(cls, name, value)
    except ConfigError as exc:  # another rule ties this field to others (min < max, lift > weight, ...)
        assert not _own_range_error(str(exc), prefix, name), str(exc)
    else:
        got = getattr(obj, name)
        assert (got[0] if isinstance(got, tuple) else got) == value


def test_bounds_are_accepted_when_closed():
    for cls, name, rng in FIELDS:
        for edge, is_open in ((rng.lo, rng.lo_open), (rng.hi, rng.hi_open)):
            if is_open or not math.isfinite(edge):
                continue
            edge = int(edge) if rng.integer else edge
            try:
                _with(cls, name, edge)
            except ConfigError as exc:
                assert not _own_range_error(str(exc), BASES[cls][1], name), str(exc)


@pytest.mark.parametrize("table", ["vehicle", "battery", "esc", "sensors", "timing", "pid", "mpc", "contact"])
def test_the_loader_names_the_toml_key(table):
    """Through the TOML loader: NaN in each numeric key of each table is refused, naming ``table.key``."""
    cls = type(getattr(P.Params(), table))
    for name, rng in ranged_fields(cls):
        cur = getattr(getattr(P.Params(), table), name)
        value = [math.nan] * len(cur) if isinstance(cur, tuple) else (rng.hi + 1 if rng.integer else math.nan)
        with pytest.raises(ConfigError) as exc:
            P.params_from_dict({table: {name: value}}, "f.toml")
        assert f"{table}.{name}" in str(exc.value) and "\n" not in str(exc.value)


def test_pid_gains_name_their_table_entry():
    with pytest.raises(ConfigError, match=r"pid.rate_gains\[1\].*kp = -0.001"):
        P.params_from_dict({"pid": {"rate_gains": [[1, 1, 1], [-1, 1, 1], [1, 1, 1]]}}, "f.toml")
