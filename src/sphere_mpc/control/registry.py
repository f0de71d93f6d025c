"""The one list of outer controllers: name -> factory, the switches it accepts, the command it sends, one line.

Every command and study reads it: ``simulate --controller`` and ``demo`` (cli), ``fly --controller``
(link.cli: the controllers that send body rates, which is what the link carries), ``reproduce`` (the studies).
A new controller is one module implementing :class:`~sphere_mpc.control.base.Controller` plus one
:func:`register` call; the conformance test (``tests/control/test_contract.py``) is parametrised over
:func:`names`, so it covers the new one without an edit.

Switches (:data:`SWITCHES`) are the ablation switches of DESIGN.md. A controller accepts a subset; a switch
it does not accept is refused with a one-line :class:`~sphere_mpc.errors.ConfigError` when it is given a
value (None always means "as configured in params" and is dropped), so ``simulate --controller pid
--no-suppression`` fails instead of silently running the unchanged PID.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from ..errors import ConfigError, ControllerError, SphereMpcError
from ..params import Params
from .base import CommandMode, Controller

#: every ablation switch a controller may accept (DESIGN.md)
SWITCHES = ("delay_compensation", "suppression", "relinearize", "voltage_compensation", "preview")


@dataclass(frozen=True)
class ControllerEntry:
    """One registered controller. ``factory(params, **switches)`` gets only switches from ``switches``,
    each a bool (the ones not given keep the params' / the controller's default)."""

    name: str
    factory: Callable[..., Controller]
    switches: tuple[str, ...]
    mode: CommandMode  # what its commands are: RATES can fly over the link (the vehicle's rate loop flies them)
    description: str

    def build(self, params: Params, **switches: bool | None) -> Controller:
        given = {k: v for k, v in switches.items() if v is not None}
        unknown = set(given) - set(SWITCHES)
        if unknown:
            raise ConfigError(f"unknown controller switch(es): {', '.join(sorted(unknown))} "
                              f"(known: {', '.join(SWITCHES)})")
        refused = [k for k in SWITCHES if k in given and k not in self.switches]
        if refused:
            accepts = ", ".join(self.switches) if self.switches else "none"
            raise ConfigError(f"controller '{self.name}' has no switch {', '.join(refused)} (it accepts: {accepts})")
        try:
            return self.factory(params, **{k: bool(v) for k, v in given.items()})
        except SphereMpcError:
            raise
        except Exception as exc:  # e.g. the QP solver's extension does not load: one line, never a traceback
            raise ControllerError(f"controller '{self.name}' cannot be built: {type(exc).__name__}: {exc}") from exc


_ENTRIES: dict[str, ControllerEntry] = {}


def register(name: str, factory: Callable[..., Controller], *, switches: Iterable[str] = (),
             mode: CommandMode = CommandMode.RATES, description: str) -> ControllerEntry:
    """Add controller ``name``; ConfigError if the name is taken or a switch is not one of :data:`SWITCHES`."""
    if name in _ENTRIES:
        raise ConfigError(f"controller '{name}' is already registered")
    sw = tuple(switches)
    bad = [s for s in sw if s not in SWITCHES]
    if bad:
        raise ConfigError(f"controller '{name}': unknown switch(es) {', '.join(bad)} (known: {', '.join(SWITCHES)})")
    entry = ControllerEntry(name, factory, sw, CommandMode(mode), description)
    _ENTRIES[name] = entry
    return entry


def unregister(name: str) -> None:
    """Remove controller ``name`` (tests register throw-away controllers)."""
    _ENTRIES.pop(name, None)


def names(mode: CommandMode | None = None) -> tuple[str, ...]:
    """Registered controller names in registration order (only those sending ``mode`` if given)."""
    return tuple(n for n, e in _ENTRIES.items() if mode is None or e.mode is mode)


def entry(name: str) -> ControllerEntry:
    try:
        return _ENTRIES[name]
    except KeyError:
        raise ConfigError(f"unknown controller '{name}' (known: {', '.join(_ENTRIES)})") from None


def make_controller(name: str, params: Params, **switches: bool | None) -> Controller:
    """Build controller ``name`` for ``params``; ``switches`` as in :meth:`ControllerEntry.build`."""
    return entry(name).build(params, **switches)


# ---- the shipped controllers (imported only when built: the MPC pulls in daqp and scipy) ----------------------
def _pid(params: Params, **switches: bool) -> Controller:
    from .pid import PidController

    return PidController(params, **switches)


def _pid_ff(params: Params, **switches: bool) -> Controller:
    from .pid import PidController

    return PidController(params, feedforward=True, label="pid-ff", **switches)


def _mpc(variant: str) -> Callable[..., Controller]:
    def factory(params: Params, **switches: bool) -> Controller:
        from .mpc_pid import MpcPidController

        return MpcPidController(params, variant=variant, **switches)

    return factory


def _offset_free(params: Params, **switches: bool) -> Controller:
    from .offset_free import OffsetFreeMpcController

    return OffsetFreeMpcController(params, **switches)


register("pid", _pid, switches=("voltage_compensation",),
         description="cascaded PID baseline: angle PID -> body rates, altitude PID -> thrust")
register("mpc", _mpc("mpc"), switches=SWITCHES, mode=CommandMode.TORQUES,
         description="condensed MPC, torques straight to the mixer (no rate loop)")
register("mpc-pid", _mpc("mpc-pid"), switches=SWITCHES,
         description="the paper's MPC-PID: condensed MPC -> eq. 13 body rates -> the 200 Hz rate PID")
register("pid-ff", _pid_ff, switches=("voltage_compensation",),
         description="the PID baseline with reference feedforward (its fair share of the MPC's preview): the "
                     "angle setpoint advanced by the command latency, plus the reference's rate as a body-rate "
                     "feedforward")
register("mpc-offset-free", _offset_free, switches=("voltage_compensation",), mode=CommandMode.TORQUES,
         description="not in the paper: offset-free MPC, augmented-state Kalman disturbance observer, torques")
