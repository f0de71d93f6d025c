"""Controllers: the cascaded PID baseline, the condensed MPC and the MPC-PID cascade (one contract, one registry)."""

from __future__ import annotations

from . import registry
from .base import Command, CommandMode, Controller, ControllerStats, Measurement
from .registry import SWITCHES, ControllerEntry, make_controller, register


def __getattr__(name: str):
    # CONTROLLERS reads the registry each time (a controller registered later is in it);
    # LinearMPC is public (issue 3) but pulls in daqp and scipy: import it only when asked for
    if name == "CONTROLLERS":
        return registry.names()
    if name == "LinearMPC":
        from .mpc import LinearMPC

        return LinearMPC
    raise AttributeError(name)


__all__ = ["CONTROLLERS", "SWITCHES", "Command", "CommandMode", "Controller", "ControllerEntry", "ControllerStats",
           "LinearMPC", "Measurement", "make_controller", "register", "registry"]
