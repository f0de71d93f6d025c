"""No input can poison a controller (issue 12 section 3), for every registered controller.

Hypothesis drives each controller through call sequences over the whole contract: ``update`` with good and bad
time stamps (NaN, infinite, huge, not numbers; time going backwards, repeating, jumping), measurements with any
field bad (``applied_torque_nm`` included), references (4,) and (K, 4) good and bad, ``set_input_delay`` good and
refused, ``reset``. Each generated call knows by construction whether it is good (the oracle: not the
controller's own verdict). Checked on every call: no exception but the package's ConfigError (and that only from a
refused ``set_input_delay``), every command finite and within the vehicle's limits; a bad ``update`` is refused
(counted, the last command held) and a refused delay raises ConfigError; and a twin controller that got only the
good calls (a bad applied torque given as "not reported") returns bit-identical commands on every good call: a
refused call changed nothing, and the controller recovers at the next good measurement.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sphere_mpc.control import make_controller, registry
from sphere_mpc.control.base import MAX_INPUT_DELAY_S, MAX_TIME_S, Command, CommandMode, Measurement, preview_offsets
from sphere_mpc.control.delay import InputDelayPredictor
from sphere_mpc.errors import ConfigError
from sphere_mpc.params import Params

PARAMS = Params()
V = PARAMS.vehicle
THRUST_LO_N, THRUST_HI_N = 4 * V.rotor_thrust_min_n, 4 * V.rotor_thrust_max_n
_SPAN_N = V.rotor_thrust_max_n - V.rotor_thrust_min_n
TORQUE_LIMIT_NM = np.array([V.arm_length_m * _SPAN_N, V.arm_length_m * _SPAN_N,
                            2.0 * V.drag_torque_coeff_nm_s2 / V.thrust_coeff_n_s2 * _SPAN_N])
RATE_LIMIT_RAD_S = PARAMS.pid.rate_limit_rad_s

_BUILT: dict[str, tuple] = {}


def _pair(name: str):
    """(controller, twin) built once per name (building the MPC is the slow part), reset for each example."""
    if name not in _BUILT:
        _BUILT[name] = (make_controller(name, PARAMS), make_controller(name, PARAMS))
    for c in _BUILT[name]:
        c.reset()
        c.set_input_delay(0.0)
    return _BUILT[name]


def _check_command(cmd) -> None:
    assert isinstance(cmd, Command)
    s = np.asarray(cmd.setpoint, dtype=float)
    assert s.shape == (3,) and np.all(np.isfinite(s)) and math.isfinite(cmd.thrust_n)
    assert THRUST_LO_N - 1e-9 <= cmd.thrust_n <= THRUST_HI_N + 1e-9
    lim = RATE_LIMIT_RAD_S if cmd.mode is CommandMode.RATES else TORQUE_LIMIT_NM
    assert np.all(np.abs(s) <= lim + 1e-9)


# ---- strategies: each draws (value, good) --------------------------------------------------------------------
NAN, INF = float("nan"), float("inf")
BAD_NUMBERS = [NAN, INF, -INF, np.float64(NAN), None, "0.1", 10 ** 400, complex(1.0, 0.0), [0.0]]
bad_time = st.sampled_from(BAD_NUMBERS + [2 * MAX_TIME_S, -1e300, 1e308])
bad_scalar = st.sampled_from(BAD_NUMBERS + [1e308])
bad_vec3 = st.sampled_from([np.array([NAN, 0.0, 0.0]), np.array([0.0, INF, 0.0]), np.zeros(2), np.zeros((3, 1)),
                            np.zeros(4), None, "abc", np.array(["a", "b", "c"]), np.array([1e308, 1e308, 0.0])])


def _floats(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def measurement_fields(draw):
    """Good fields of a measurement (everything inside the ranges the contract accepts)."""
    return {"euler_rad": np.array([draw(_floats(-1.2, 1.2)), draw(_floats(-1.2, 1.2)), draw(_floats(-4.0, 4.0))]),
            "rates_rad_s": np.array([draw(_floats(-20.0, 20.0)) for _ in range(3)]),
            "z_m": draw(_floats(-50.0, 50.0)), "vz_m_s": draw(_floats(-20.0, 20.0)),
            "voltage_v": draw(_floats(9.0, 17.0))}


GOOD_TORQUE = st.one_of(st.none(), st.builds(lambda a, b, c: np.array([a, b, c]), *[_floats(-2.0, 2.0)] * 3))
BAD_TORQUE = st.sampled_from([np.array([NAN, 0.0, 0.0]), np.array([INF, 0.0, 0.0]), np.zeros(2), np.zeros((3, 3)),
                              "torque", np.array([None, None, None])])


@st.composite
def update_call(draw, t_prev_s: float):
    """``("update", t_s, measurement, reference-or-None for 'the good preview', twin's measurement, good)``.

    Time: one period on, repeated, backwards or jumping; the measurement's own stamp up to 50 ms older (or any)."""
    step = draw(st.one_of(st.just(0.01), st.just(0.0), _floats(-5.0, 0.0), _floats(0.0, 1e5), st.just(0.01)))
    t_s = t_prev_s + step
    t_meas = t_s - draw(st.one_of(st.just(0.0), _floats(0.0, 0.05), _floats(-1e3, 1e3)))
    fields = draw(measurement_fields())
    tau = draw(st.one_of(GOOD_TORQUE, BAD_TORQUE))
    tau_twin = tau if tau is None or (isinstance(tau, np.ndarray) and tau.shape == (3,) and tau.dtype == float
                                      and np.all(np.isfinite(tau))) else None
    ref = np.array([draw(_floats(-10.0, 10.0)), draw(_floats(-0.6, 0.6)), draw(_floats(-0.6, 0.6)),
                    draw(_floats(-4.0, 4.0))])
    meas = Measurement(t_meas, applied_torque_nm=tau, **fields)
    twin = Measurement(t_meas, applied_torque_nm=tau_twin, **fields)
    what = draw(st.sampled_from(["good", "good", "good", "good", "t_s", "t_meas", "euler", "rates", "z", "vz",
                                 "voltage", "roll_range", "z_range", "rate_range", "type", "reference"]))
    bad_ref = None
    if what == "t_s":
        t_s = draw(bad_time)
    elif what == "t_meas":
        meas = meas._replace(t_s=draw(bad_time))
    elif what in ("euler", "rates"):
        meas = meas._replace(**{"euler_rad" if what == "euler" else "rates_rad_s": draw(bad_vec3)})
    elif what in ("z", "vz", "voltage"):
        meas = meas._replace(**{{"z": "z_m", "vz": "vz_m_s", "voltage": "voltage_v"}[what]: draw(bad_scalar)})
    elif what == "roll_range":
        meas = meas._replace(euler_rad=np.array([draw(_floats(3.2, 1e6)), 0.0, 0.0]))
    elif what == "z_range":
        meas = meas._replace(z_m=draw(st.sampled_from([-1.0, 1.0])) * draw(_floats(1.001e4, 1e308)))
    elif what == "rate_range":
        meas = meas._replace(rates_rad_s=np.array([0.0, draw(_floats(50.5, 1e6)), 0.0]))
    elif what == "type":
        meas = draw(st.sampled_from([None, (0.0,) * 7, "measurement", np.zeros(7)]))
    elif what == "reference":
        bad_ref = draw(st.sampled_from([np.array([NAN, 0, 0, 0]), np.array([0, INF, 0, 0]), np.zeros(3),
                                        np.zeros((4, 1)), np.zeros((7, 4)), None, "ref", ["a"] * 4,
                                        np.full(4, 1e308)]))
    return ("update", t_s, meas, twin, ref, bad_ref, what == "good", what)


GOOD_DELAY = st.one_of(st.just(0.0), _floats(0.0, 0.1), _floats(0.0, MAX_INPUT_DELAY_S), st.just(MAX_INPUT_DELAY_S))
BAD_DELAY = st.sampled_from([-0.001, -INF, INF, NAN, MAX_INPUT_DELAY_S * 1.0001, 6.0, 1e308, None, "0.02",
                             10 ** 400, True, complex(0.01, 0.0), [0.02]])


@st.composite
def call_sequence(draw, max_calls: int):
    calls, t = [], 0.0
    for _ in range(draw(st.integers(1, max_calls))):
        kind = draw(st.sampled_from(["update"] * 8 + ["delay", "bad_delay", "reset"]))
        if kind == "update":
            c = draw(update_call(t))
            if c[-2]:
                t = c[1]
            calls.append(c)
        elif kind == "delay":
            calls.append(("delay", draw(GOOD_DELAY), True))
        elif kind == "bad_delay":
            calls.append(("delay", draw(BAD_DELAY), False))
        else:
            calls.append(("reset",))
    return calls


def _reference_for(ctrl, ref: np.ndarray, preview: bool) -> np.ndarray:
    """The good reference as the controller asked for it: held (4,) or over its preview (K, 4), a slow ramp."""
    off = preview_offsets(ctrl)
    if not preview or off.size == 0:
        return ref
    return ref + np.outer(np.minimum(off, 1.0), [0.1, 0.05, -0.05, 0.1])


def _run(name: str, calls, data) -> None:
    ctrl, twin = _pair(name)
    last = None  # the last command ctrl returned since its last reset (None: hover, not yet known)
    for call in calls:
        if call[0] == "reset":
            ctrl.reset()
            twin.reset()
            last = None
        elif call[0] == "delay":
            _, d, good = call
            if good:
                ctrl.set_input_delay(d)
                twin.set_input_delay(d)
            else:
                with pytest.raises(ConfigError):
                    ctrl.set_input_delay(d)
            np.testing.assert_array_equal(preview_offsets(ctrl), preview_offsets(twin))
        else:
            _, t_s, meas, twin_meas, ref, bad_ref, good, _what = call
            preview = data.draw(st.booleans())
            reference = bad_ref if _what == "reference" else _reference_for(ctrl, ref, preview)
            n_rejected = ctrl.stats.rejected_measurements
            cmd = ctrl.update(t_s, meas, reference)
            _check_command(cmd)
            if good:
                twin_cmd = twin.update(t_s, twin_meas, _reference_for(twin, ref, preview))
                np.testing.assert_array_equal(cmd.as_array(), twin_cmd.as_array())
                assert ctrl.stats.rejected_measurements == n_rejected
            else:
                assert ctrl.stats.rejected_measurements == n_rejected + 1
                if last is not None:
                    np.testing.assert_array_equal(cmd.as_array(), last.as_array())
            last = cmd


SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.mark.parametrize("name", registry.names())
@settings(max_examples=12, **SETTINGS)
@given(calls=call_sequence(12), data=st.data())
def test_no_call_sequence_poisons_the_controller(name, calls, data):
    _run(name, calls, data)


@pytest.mark.slow
@pytest.mark.parametrize("name", registry.names())
@settings(max_examples=400, **SETTINGS)
@given(calls=call_sequence(40), data=st.data())
def test_no_call_sequence_poisons_the_controller_long(name, calls, data):
    _run(name, calls, data)


# ---- the attack's cases, one by one ---------------------------------------------------------------------------
def _level(t_s: float) -> Measurement:
    return Measurement(t_s, np.zeros(3), np.zeros(3), 1.0, 0.0, 12.0)


@pytest.mark.parametrize("name", registry.names())
@pytest.mark.parametrize("bad_t", [NAN, INF, -INF])
def test_non_finite_cycle_time_is_refused_and_forgotten(name, bad_t):
    """A NaN / infinite cycle time (the attack stored a -inf one and every fallback then raised OverflowError):
    refused, the hover command held, and the next good cycles are those of a twin that never got it."""
    ctrl, twin = _pair(name)
    ref = np.array([1.0, 0.3, 0.0, 0.0])
    for k in range(3):
        np.testing.assert_array_equal(ctrl.update(0.01 * k, _level(0.01 * k), ref).as_array(),
                                      twin.update(0.01 * k, _level(0.01 * k), ref).as_array())
    held = ctrl.update(0.02, _level(0.02), ref)
    twin.update(0.02, _level(0.02), ref)
    for bad in (ctrl.update(bad_t, _level(0.03), ref), ctrl.update(0.03, _level(bad_t), ref)):
        np.testing.assert_array_equal(bad.as_array(), held.as_array())
    assert ctrl.stats.rejected_measurements == 2
    for k in range(3, 30):
        np.testing.assert_array_equal(ctrl.update(0.01 * k, _level(0.01 * k), ref).as_array(),
                                      twin.update(0.01 * k, _level(0.01 * k), ref).as_array())


@pytest.mark.parametrize("name", registry.names())
def test_refused_delay_leaves_the_delay_in_force(name):
    """``set_input_delay(6.0)`` is refused in one line and the 20 ms in force stays: a level vehicle given a
    0.3 rad target gets the commands of a twin that never got the call (the attack saw +-4 rad/s and thrust
    flipping 0 / 38 N with 6 s in force)."""
    ctrl, twin = _pair(name)
    for c in (ctrl, twin):
        c.set_input_delay(0.02)
    with pytest.raises(ConfigError, match=r"input delay must be a number in \[0, 1\] s, got 6.0"):
        ctrl.set_input_delay(6.0)
    ref = np.array([1.0, 0.3, 0.0, 0.0])
    for k in range(40):
        np.testing.assert_array_equal(ctrl.update(0.01 * k, _level(0.01 * k), ref).as_array(),
                                      twin.update(0.01 * k, _level(0.01 * k), ref).as_array())


@pytest.mark.parametrize("name", registry.names())
def test_largest_delay_is_accepted_and_more_refused(name):
    ctrl, _ = _pair(name)
    ctrl.set_input_delay(MAX_INPUT_DELAY_S)
    with pytest.raises(ConfigError):
        ctrl.set_input_delay(math.nextafter(MAX_INPUT_DELAY_S, INF))
    ref = np.array([1.0, 0.3, 0.0, 0.0])
    for k in range(150):
        _check_command(ctrl.update(0.01 * k, _level(0.01 * k), ref))


def test_the_delay_buffer_covers_the_largest_delay():
    """With the largest accepted delay in force and commands sent every outer period for 3 s (pruned as the
    controller does), the input in effect is always the one sent one delay earlier: the buffer the MPC-PID sizes
    never drops a command still in effect."""
    ctrl = make_controller("mpc-pid", PARAMS)
    cap = ctrl.predictor._cap
    period_s = 1.0 / PARAMS.timing.outer_rate_hz
    pred = InputDelayPredictor(MAX_INPUT_DELAY_S, np.zeros(4), max_entries=cap)
    n_delay = round(MAX_INPUT_DELAY_S / period_s)
    for j in range(300):
        t = j * period_s
        pred.record(t, np.array([float(j), 0.0, 0.0, 0.0]))
        pred.prune(t)
        expected = j - n_delay if j >= n_delay else 0.0
        assert pred.input_at(t + 1e-9)[0] == expected
