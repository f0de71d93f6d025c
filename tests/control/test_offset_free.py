"""Offset-free MPC (augmented-state observer): stable observer, zero steady-state error under a constant torque."""

from __future__ import annotations

import numpy as np

from sphere_mpc.control.base import Measurement
from sphere_mpc.control.offset_free import OffsetFreeMpcController, observer_matrices
from sphere_mpc.model.linear import hover_model, hover_point
from sphere_mpc.params import Params


def test_observer_error_dynamics_are_stable():
    params = Params()
    aa, _, _, c, k = observer_matrices(params, 0.01)
    eig = np.linalg.eigvals((np.eye(aa.shape[0]) - k @ c) @ aa)  # filter-form estimation error e+ = (I - K C) Aa e
    assert np.max(np.abs(eig)) < 1.0


def test_zero_steady_state_error_under_constant_torque_on_the_linear_model():
    """The linear hover model at the control period (scipy-independent of the MPC's 20 ms model) with a
    constant input torque the controller does not know: the outputs reach the reference to 1e-6 and the
    observer's estimate is the true torque."""
    params = Params()
    c = OffsetFreeMpcController(params)
    plant = hover_model(params, 0.01)
    x, _ = hover_point(params, z_m=1.0)
    ref = np.array([1.2, 0.1, -0.05, 0.2])
    du_true = np.array([0.3, 0.08, -0.05, 0.02])  # N, N m (a sustained torque and a payload-like force)
    for i in range(1500):
        m = Measurement(i * 0.01, x[1:4].copy(), x[5:8].copy(), float(x[0]), float(x[4]), 11.5, None)
        cmd = c.update(i * 0.01, m, ref)
        u = np.array([cmd.thrust_n, *cmd.setpoint])
        x = plant.step(x, u + du_true)
    np.testing.assert_allclose(x[:4], ref, atol=1e-6)
    np.testing.assert_allclose(c.disturbance, du_true, atol=1e-6)
