"""The plant backend's contract (:class:`PlantKind`, :class:`PlantBackend`): its own module so that a backend
in a module of its own (``sim.mujoco_plant``) and the registry in ``sim.backends`` import it without a cycle.
See ``sim.backends`` for what each kind means."""

from __future__ import annotations

import enum

import numpy as np

from . import kernel as K


class PlantKind(enum.IntEnum):
    COMPILED = K.PLANT_COMPILED
    NATIVE = K.PLANT_NATIVE
    PYTHON = K.PLANT_PYTHON


class PlantBackend:
    """Base of every plant backend. Subclasses set :attr:`name` and :attr:`kind` and implement
    :meth:`native_step` (``NATIVE``) or :meth:`step` (``PYTHON``)."""

    name = "?"
    kind = PlantKind.PYTHON
    #: the body has a cage that touches a scene (floor, walls): it can be placed, and contact kinds run on it
    touches_scene = False

    def bind(self, P: np.ndarray) -> None:
        """Receive the packed plant parameters (``model.plant.pack_params``: mass and drag already scaled)
        before the first step. One backend object serves one vehicle."""
        self.P = P

    def reset(self, x: np.ndarray) -> None:
        """The vehicle starts at state ``x`` (e.g. load it into an engine's own data)."""

    def native_step(self) -> tuple[int, int]:
        """``(address, context)`` of the C-ABI step (``sim.native``), for kind ``NATIVE``."""
        raise NotImplementedError(f"plant backend '{self.name}' has no native step")

    def step(self, x: np.ndarray, duty: np.ndarray, f_ext_n: np.ndarray, tau_ext_nm: np.ndarray,
             wind_m_s: np.ndarray, dt_s: float) -> None:
        """Advance ``x`` in place by ``dt_s`` with the inputs held (kind ``PYTHON``). ``duty`` (4,) ESC per
        mille; ``f_ext_n`` world force; ``tau_ext_nm`` body torque; ``wind_m_s`` world wind."""
        raise NotImplementedError(f"plant backend '{self.name}' has no Python step")

    def stats(self) -> dict:
        """Backend-specific run figures (added to the run's counters)."""
        return {}
