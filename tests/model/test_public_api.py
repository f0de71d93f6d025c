"""``sphere_mpc.model`` exports its public pieces; used through the package alone they obey the physics."""

import numpy as np

import sphere_mpc.model as model
from sphere_mpc.params import Params


def test_every_exported_name_resolves():
    missing = [name for name in model.__all__ if not hasattr(model, name)]
    assert missing == []
    assert {"Plant", "DiscreteModel", "linearize", "hover_model", "compose", "discretize_with_delay",
            "mixer_matrix", "N_STATE", "X_QUAT"} <= set(model.__all__)


def test_public_api_alone_hover_is_an_equilibrium():
    """Hover (level, at rest, thrust m g) is a fixed point of the linear model and of the truth model."""
    params = Params()
    x, u = model.hover_point(params, z_m=1.0)
    m = model.hover_model(params, 0.01)
    assert np.allclose(model.compose(m, 5).step(x, u), x, atol=1e-12)
    thrusts = model.rotor_thrusts_from_wrench(params.vehicle, u)
    assert np.allclose(model.mixer_matrix(params.vehicle) @ thrusts, u, rtol=1e-12)
    plant = model.Plant(params)
    x19 = model.initial_state(params, z_m=1.0, hover=True)
    w = x19[model.X_ROTOR:model.X_ROTOR + 4]
    duty = plant.duty_for_rotor_speeds(w, plant.terminal_voltage(x19))
    for _ in range(10):
        x19 = plant.step(x19, duty, 0.001)
    assert np.allclose(x19[model.X_POS:model.X_POS + 3], [0.0, 0.0, 1.0], atol=1e-6)
    assert np.allclose(x19[model.X_VEL:model.X_VEL + 3], 0.0, atol=1e-4)
