"""The package's error hierarchy: caught once at the CLI edge and printed as one line."""

from __future__ import annotations


class SphereMpcError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(SphereMpcError, ValueError):
    """A parameter, scenario or CLI value is malformed or out of range."""


class SolverError(SphereMpcError, RuntimeError):
    """A QP solver returned a non-solved status where a solution was required."""


class ControllerError(SphereMpcError, RuntimeError):
    """A registered controller could not be built (e.g. its solver does not load on this machine)."""


class LinkError(SphereMpcError, ConnectionError):
    """A transport (UDP, serial) could not be opened or failed."""


class PhysicsWarning(UserWarning):
    """A parameter set is physically doubtful (e.g. inertia violates the triangle inequality)."""
