"""A throw-away controller for the registry tests: P attitude -> body rates, tilt-compensated hover thrust.

One module plus one registry line, as a new controller would be. Not registered on import (tests register it
for their own duration; ``toy_plugin.py`` registers it for a pytest subprocess).
"""

from __future__ import annotations

import math

import numpy as np

from sphere_mpc.control import Command, CommandMode, ControllerStats, Measurement, registry
from sphere_mpc.control.base import as_reference, check_input_delay, measurement_problem, time_problem
from sphere_mpc.params import Params

NAME = "toy-p-attitude"
GAIN_PER_S = 4.0  # body rate per radian of attitude error


class ToyPAttitude:
    def __init__(self, params: Params, *, voltage_compensation: bool = True) -> None:
        self.name = NAME
        self.params = params
        self.inner_rate_gains = params.pid.rate_gains  # the flight controller's rate PID flies our rates
        self.voltage_compensation = voltage_compensation
        self.preview_offsets_s = np.zeros(0)  # no preview: it wants the reference now only
        self.stats = ControllerStats()
        self._hover = Command(CommandMode.RATES, np.zeros(3), params.vehicle.hover_thrust_n)
        self._last = self._hover

    def reset(self) -> None:
        self.stats = ControllerStats()
        self._last = self._hover

    def set_input_delay(self, delay_s: float) -> None:
        check_input_delay(delay_s)  # not used, but refused like every controller's

    def update(self, t_s: float, measurement: Measurement, reference: np.ndarray) -> Command:
        why = time_problem(t_s) or measurement_problem(measurement)
        if why is None:  # it asks for no preview: only the reference now
            reference, why = as_reference(reference, 0)
        if why is not None:
            self.stats.rejected_measurements += 1
            self.stats.log(t_s, f"measurement rejected: {why}")
            return self._last
        roll, pitch, _ = measurement.euler_rad.tolist()
        err = np.asarray(reference[1:4], dtype=float) - measurement.euler_rad
        err[2] = math.remainder(err[2], 2 * math.pi)
        tilt = max(math.cos(roll) * math.cos(pitch), 0.5)
        lim = self.params.pid.rate_limit_rad_s
        self._last = Command(CommandMode.RATES, np.clip(GAIN_PER_S * err, -lim, lim),
                             self.params.vehicle.hover_thrust_n / tilt)
        return self._last


def register() -> registry.ControllerEntry:
    return registry.register(NAME, ToyPAttitude, switches=("voltage_compensation",),
                             description="test only: P attitude -> body rates, hover thrust")
