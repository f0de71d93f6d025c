"""Every registered controller honours the one Controller contract (RotorPy-style conformance test).

Parametrised over the registry: a controller registered before collection is covered without an edit here
(``tests/control/test_registry.py`` shows it with a toy controller)."""

import math

import numpy as np
import pytest

from sphere_mpc.control import SWITCHES, make_controller, registry
from sphere_mpc.control.base import Command, CommandMode, Controller, Measurement, preview_offsets
from sphere_mpc.errors import ConfigError
from sphere_mpc.params import Params


def _controller(name):
    return make_controller(name, Params())


def meas(t=0.0, roll=0.0, rate=0.0, volt=12.0):
    return Measurement(t, np.array([roll, 0.0, 0.0]), np.array([rate, 0.0, 0.0]), 1.0, 0.0, volt)


@pytest.mark.parametrize("name", registry.names())
def test_contract(name):
    c = _controller(name)
    assert isinstance(c, Controller)
    c.reset()
    c.set_input_delay(0.02)
    ref = np.array([1.0, math.radians(10), 0.0, 0.0])
    cmds = [c.update(0.01 * k, meas(0.01 * k, roll=0.001 * k), ref) for k in range(20)]
    for cmd in cmds:
        assert isinstance(cmd, Command)
        assert np.all(np.isfinite(cmd.setpoint)) and math.isfinite(cmd.thrust_n)
        assert 0.0 <= cmd.thrust_n <= 4 * 9.5
    assert (cmds[-1].mode == CommandMode.RATES) == (c.inner_rate_gains is not None)
    # a positive roll error asks for a positive roll rate or torque
    assert cmds[0].setpoint[0] > 0


@pytest.mark.parametrize("name", registry.names())
def test_preview_contract(name):
    """Every controller names the times it wants the reference at (``preview_offsets_s``, after
    ``set_input_delay``); a (K, 4) preview that stays at one value gives the commands of the held (4,) value,
    and a preview of the wrong length is refused like a bad measurement (counted, last command held)."""
    held, prev = _controller(name), _controller(name)
    for c in (held, prev):
        c.reset()
        c.set_input_delay(0.02)
    off = preview_offsets(prev)
    assert off.ndim == 1 and np.all(np.isfinite(off)) and np.all(off >= 0)
    ref = np.array([1.0, math.radians(10), 0.0, 0.0])
    for k in range(10):
        m = meas(0.01 * k, roll=0.001 * k)
        a = held.update(0.01 * k, m, ref)
        b = prev.update(0.01 * k, m, np.tile(ref, (off.size, 1)) if off.size else ref)
        np.testing.assert_allclose(b.setpoint, a.setpoint, rtol=1e-9, atol=1e-12)
        assert b.thrust_n == pytest.approx(a.thrust_n, rel=1e-12)
    before = prev.stats.rejected_measurements
    cmd = prev.update(0.1, meas(0.1), np.zeros((off.size + 3, 4)))
    assert prev.stats.rejected_measurements == before + 1
    assert np.all(np.isfinite(cmd.setpoint))


@pytest.mark.parametrize("name", registry.names())
def test_bad_measurement_is_rejected_and_logged(name):
    c = _controller(name)
    c.reset()
    ref = np.array([1.0, 0.0, 0.0, 0.0])
    good = c.update(0.0, meas(), ref)
    bad = c.update(0.01, meas(roll=float("nan")), ref)
    assert np.all(np.isfinite(bad.setpoint)) and math.isfinite(bad.thrust_n)
    assert c.stats.rejected_measurements == 1
    assert any("reject" in e for e in c.stats.events)
    assert good.mode == bad.mode


@pytest.mark.parametrize("name", registry.names())
def test_switches_are_applied_or_refused(name):
    """A switch the registry lists for the controller reaches it (its attribute of the same name); any other is
    refused with a one-line ConfigError, never silently ignored."""
    accepts = registry.entry(name).switches
    for sw in SWITCHES:
        if sw in accepts:
            for value in (False, True):
                assert getattr(make_controller(name, Params(), **{sw: value}), sw) is value
        else:
            with pytest.raises(ConfigError, match=f"controller '{name}' has no switch {sw}"):
                make_controller(name, Params(), **{sw: False})


def test_unknown_controller():
    with pytest.raises(ConfigError, match="unknown controller"):
        make_controller("lqr", Params())


def test_pid_yaw_derivative_does_not_kick_across_pi():
    """Holding yaw near +-180 deg: the measured yaw wraps from +179.9 to -179.9 deg; the commanded yaw rate
    must stay small (a 360 deg jump in the D term's input would command the rate limit)."""
    c = make_controller("pid", Params())
    ref = np.array([1.0, 0.0, 0.0, math.pi])
    for k, yaw in enumerate([math.radians(179.9), math.radians(-179.9), math.radians(-179.8)]):
        m = Measurement(0.01 * k, np.array([0.0, 0.0, yaw]), np.zeros(3), 1.0, 0.0, 12.0)
        cmd = c.update(0.01 * k, m, ref)
        assert abs(cmd.setpoint[2]) < 0.5
