"""Mixer (eq. 4, 7) against the geometry: torques as sums of r_i x F_i and the rotors' drag reactions."""

import numpy as np

from sphere_mpc.model.mixer import (
    inverse_mixer_matrix,
    mixer_matrix,
    rotor_thrusts_from_wrench,
    wrench_from_rotor_speeds,
)
from sphere_mpc.params import Params


def test_mixer_matches_geometry():
    v = Params().vehicle
    d = v.arm_length_m
    pos = np.array([[0, -d, 0], [d, 0, 0], [0, d, 0], [-d, 0, 0]])  # rotors 1..4, plus configuration
    spin = np.array([-1, 1, -1, 1])  # about +z; drag reaction on the body is -spin * C_M w^2
    rng = np.random.default_rng(0)
    for _ in range(20):
        w = rng.uniform(500, 2400, 4)
        f = v.thrust_coeff_n_s2 * w ** 2
        tau = sum(np.cross(pos[i], [0, 0, f[i]]) for i in range(4))
        tau = tau + np.array([0, 0, np.sum(-spin * v.drag_torque_coeff_nm_s2 * w ** 2)])
        expected = np.array([f.sum(), *tau])
        assert np.allclose(wrench_from_rotor_speeds(v, w), expected, rtol=1e-12)


def test_inverse_round_trip_and_limits():
    v = Params().vehicle
    assert np.allclose(mixer_matrix(v) @ inverse_mixer_matrix(v), np.eye(4), atol=1e-12)
    rng = np.random.default_rng(2)
    f = rng.uniform(0, 9.5, (100, 4))
    u = f @ mixer_matrix(v).T
    assert np.allclose(rotor_thrusts_from_wrench(v, u), f, atol=1e-9)
    big = np.array([40.0, 2.0, -2.0, 0.3])
    out = rotor_thrusts_from_wrench(v, big)
    assert np.all(out >= 0.0) and np.all(out <= 9.5)
