"""Rotor mixer (paper eq. 4 and 7) in the plus configuration, and its inverse.

Rotor numbering and geometry (body frame x forward, y left, z up; DESIGN.md reading of eq. 4/7):
rotor 1 at -y, rotor 2 at +x, rotor 3 at +y, rotor 4 at -x. Rotors 1 and 3 spin clockwise seen from
above (spin vector -z), 2 and 4 counter-clockwise, so the drag reaction on the body is
``+C_M w^2`` about z for rotors 1 and 3. Then, with rotor thrusts ``F_i = C_T w_i^2``::

    thrust = F1 + F2 + F3 + F4
    tau_x  = d (F3 - F1)
    tau_y  = d (F4 - F2)
    tau_z  = (C_M / C_T) (F1 - F2 + F3 - F4)

which is eq. 7 with the d of eq. 4 applied to the roll and pitch rows (eq. 7 as printed leaves d out
and eq. 6 multiplies it back in; the torques here are in N m).
"""

from __future__ import annotations

import numpy as np

from ..params import VehicleParams


def mixer_matrix(vehicle: VehicleParams) -> np.ndarray:
    """Matrix M (4x4) with ``[thrust_n, tau_x_nm, tau_y_nm, tau_z_nm] = M @ rotor_thrusts_n``."""
    d = vehicle.arm_length_m
    k = vehicle.drag_torque_coeff_nm_s2 / vehicle.thrust_coeff_n_s2
    return np.array([
        [1.0, 1.0, 1.0, 1.0],
        [-d, 0.0, d, 0.0],
        [0.0, -d, 0.0, d],
        [k, -k, k, -k],
    ])


def inverse_mixer_matrix(vehicle: VehicleParams) -> np.ndarray:
    """Inverse of :func:`mixer_matrix`: rotor thrusts (N) from ``[thrust, tau_x, tau_y, tau_z]``."""
    return np.linalg.inv(mixer_matrix(vehicle))


def rotor_thrusts_from_wrench(vehicle: VehicleParams, wrench: np.ndarray, clip: bool = True) -> np.ndarray:
    """Rotor thrusts (N, shape (..., 4)) that produce ``wrench`` = [thrust N, tau_x, tau_y, tau_z N m].

    With ``clip`` each thrust is limited to the rotor range [rotor_thrust_min_n, rotor_thrust_max_n];
    the wrench is then no longer exact (the flight controller's plain saturation).
    """
    f = np.asarray(wrench, dtype=float) @ inverse_mixer_matrix(vehicle).T
    if clip:
        f = np.clip(f, vehicle.rotor_thrust_min_n, vehicle.rotor_thrust_max_n)
    return f


def wrench_from_rotor_speeds(vehicle: VehicleParams, rotor_speed_rad_s: np.ndarray) -> np.ndarray:
    """Eq. 7: [thrust N, tau_x, tau_y, tau_z N m] from rotor speeds (rad/s), shape (..., 4)."""
    w2 = np.square(np.asarray(rotor_speed_rad_s, dtype=float))
    return (w2 * vehicle.thrust_coeff_n_s2) @ mixer_matrix(vehicle).T


def wrench_constraint(vehicle: VehicleParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-rotor thrust limits as linear constraints on the wrench u: ``lo <= G u <= hi``.

    Returns (G (4x4), lo (4,), hi (4,)) with G = inverse mixer matrix.
    """
    g = inverse_mixer_matrix(vehicle)
    lo = np.full(4, vehicle.rotor_thrust_min_n)
    hi = np.full(4, vehicle.rotor_thrust_max_n)
    return g, lo, hi
