"""Controllers: the cascaded PID baseline, the condensed MPC and the MPC-PID cascade (one contract)."""

from __future__ import annotations

from ..errors import ConfigError
from ..params import Params
from .base import Command, CommandMode, Controller, ControllerStats, Measurement

CONTROLLERS = ("pid", "mpc", "mpc-pid")

#: Mechanism switches every controller factory accepts (ablation; DESIGN.md). None = the params default.
SWITCHES = ("delay_compensation", "suppression", "relinearize", "voltage_compensation")


def make_controller(name: str, params: Params, **switches: bool | None) -> Controller:
    """Build controller ``name`` (one of :data:`CONTROLLERS`) for ``params``.

    ``switches`` are the ablation switches of :data:`SWITCHES`; a switch that does not apply to the
    controller (e.g. ``suppression`` for the PID) is ignored; None means "as in params".
    """
    unknown = set(switches) - set(SWITCHES)
    if unknown:
        raise ConfigError(f"unknown controller switch(es): {', '.join(sorted(unknown))}")
    sw = {k: v for k, v in switches.items() if v is not None}
    if name == "pid":
        from .pid import PidController

        return PidController(params, voltage_compensation=sw.get("voltage_compensation", True))
    if name in ("mpc", "mpc-pid"):
        from .mpc_pid import MpcPidController

        return MpcPidController(params, variant=name, **sw)
    raise ConfigError(f"unknown controller '{name}' (known: {', '.join(CONTROLLERS)})")


def __getattr__(name: str):
    # LinearMPC is public (issue 3) but pulls in daqp and scipy: import it only when asked for
    if name == "LinearMPC":
        from .mpc import LinearMPC

        return LinearMPC
    raise AttributeError(name)


__all__ = ["CONTROLLERS", "SWITCHES", "Command", "CommandMode", "Controller", "ControllerStats", "LinearMPC",
           "Measurement", "make_controller"]
