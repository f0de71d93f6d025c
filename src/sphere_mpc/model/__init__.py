"""The physics: nonlinear truth model (plant), rotor mixer, and the MPC's linear model (eq. 14-19)."""

from .linear import DiscreteModel, linearize

__all__ = ["DiscreteModel", "linearize"]
