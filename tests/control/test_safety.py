"""The last check before a command leaves the PC (simulator and ground station alike)."""

import numpy as np

from sphere_mpc.control.base import Command, CommandMode
from sphere_mpc.control.safety import safe_command
from sphere_mpc.params import Params


def test_non_finite_becomes_hover_and_thrust_is_clipped_to_the_rotor_limits():
    p = Params()
    v = p.vehicle
    ok = Command(CommandMode.TORQUES, np.array([0.01, -0.02, 0.0]), v.hover_thrust_n)
    same, replaced = safe_command(p, ok)
    assert same is ok and not replaced
    bad, replaced = safe_command(p, ok._replace(setpoint=np.array([np.nan, 0.0, 0.0])))
    assert replaced and bad.mode is CommandMode.RATES and np.all(bad.setpoint == 0.0)
    assert bad.thrust_n == v.hover_thrust_n
    high, replaced = safe_command(p, ok._replace(thrust_n=1e3))
    assert not replaced and high.thrust_n == 4 * v.rotor_thrust_max_n and high.setpoint is ok.setpoint
    low, _ = safe_command(p, ok._replace(thrust_n=-5.0))
    assert low.thrust_n == 4 * v.rotor_thrust_min_n
