"""The last check before a command leaves the PC: shared by the simulator and the ground station."""

from __future__ import annotations

import math

import numpy as np

from ..params import Params
from .base import Command, CommandMode


def safe_command(params: Params, cmd: Command) -> tuple[Command, bool]:
    """Never send NaN or out-of-limit commands: replace a non-finite one by hover, clip the thrust.

    Returns (command to send, whether it had to be replaced).
    """
    v = params.vehicle
    s0, s1, s2 = cmd.setpoint.tolist()
    if not math.isfinite(s0 + s1 + s2 + cmd.thrust_n):
        return Command(CommandMode.RATES, np.zeros(3), v.hover_thrust_n), True
    lo, hi = 4 * v.rotor_thrust_min_n, 4 * v.rotor_thrust_max_n
    if not lo <= cmd.thrust_n <= hi:
        return cmd._replace(thrust_n=min(max(cmd.thrust_n, lo), hi)), False
    return cmd, False
