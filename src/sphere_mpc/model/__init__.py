"""The physics: nonlinear truth model (plant), rotor mixer, and the MPC's linear model (eq. 14-19).

The public pieces are exported here; the submodules hold the compiled kernels the simulator calls directly.
"""

from . import state
from .linear import (
    C_OUTPUT,
    N_INPUTS,
    N_OUTPUTS,
    N_STATES,
    DiscreteModel,
    compose,
    discretize_with_delay,
    dynamics,
    hover_model,
    hover_point,
    jacobians,
    linearize,
    zoh,
)
from .mixer import (
    inverse_mixer_matrix,
    mixer_matrix,
    rotor_thrusts_from_wrench,
    wrench_constraint,
    wrench_from_rotor_speeds,
)
from .plant import (
    N_STATE,
    X_POS,
    X_QUAT,
    X_RATE,
    X_ROTOR,
    X_SOC,
    X_VEL,
    X_VRC,
    Plant,
    actuation,
    euler_from_state,
    initial_state,
    quat_from_euler,
    rigid_body,
    rotation_matrix,
    rotor_positions_m,
)

__all__ = [
    # reduced model (eq. 14-19) and its discretisation: model/linear.py
    "C_OUTPUT", "N_INPUTS", "N_OUTPUTS", "N_STATES", "DiscreteModel", "compose", "discretize_with_delay",
    "dynamics", "hover_model", "hover_point", "jacobians", "linearize", "zoh",
    # rotor mixer (eq. 4, 7): model/mixer.py
    "inverse_mixer_matrix", "mixer_matrix", "rotor_thrusts_from_wrench", "wrench_constraint",
    "wrench_from_rotor_speeds",
    # truth model (19-state plant): model/plant.py; its layout and named accessors: model/state.py
    "N_STATE", "X_POS", "X_QUAT", "X_RATE", "X_ROTOR", "X_SOC", "X_VEL", "X_VRC", "Plant", "actuation",
    "euler_from_state", "initial_state", "quat_from_euler", "rigid_body", "rotation_matrix", "rotor_positions_m",
    "state",
]
