"""The truth model's state vector: its layout, stated once, and named accessors.

State ``x`` (shape ``(19,)``, or ``(..., 19)`` for a time series), SI units, world frame z up, body frame
x forward / y left / z up::

    0:3   position (world, m)          3:6   velocity (world, m/s)
    6:10  quaternion body->world [w, x, y, z] (scalar first, unit norm)
    10:13 body rates [p, q, r] (rad/s) 13:17 rotor speeds w1..w4 (rad/s, >= 0)
    17    battery state of charge (0..1)
    18    battery RC polarisation voltage (V)

The first :data:`N_RIGID` entries are the rigid body's (what a rigid-body engine integrates); the rest are the
actuators' and the battery's, which every plant backend integrates with the shared models of ``model.plant``.
Callers use the accessors below (or the ``X_*`` indices inside compiled kernels), never bare numbers.
"""

from __future__ import annotations

import numpy as np

N_STATE = 19
N_RIGID = 13  # position, velocity, quaternion, body rates

# start index of each block (compiled kernels index with these)
X_POS, X_VEL, X_QUAT, X_RATE, X_ROTOR, X_SOC, X_VRC = 0, 3, 6, 10, 13, 17, 18
# single entries used on their own
X_Z = X_POS + 2  # altitude, up
X_VZ = X_VEL + 2  # vertical rate, up
X_P, X_Q, X_R = X_RATE, X_RATE + 1, X_RATE + 2


def position_m(x: np.ndarray) -> np.ndarray:
    """World position (m), shape ``(..., 3)`` (a view)."""
    return x[..., X_POS:X_POS + 3]


def velocity_m_s(x: np.ndarray) -> np.ndarray:
    """World velocity (m/s), shape ``(..., 3)`` (a view)."""
    return x[..., X_VEL:X_VEL + 3]


def quaternion(x: np.ndarray) -> np.ndarray:
    """Body->world unit quaternion ``[w, x, y, z]``, shape ``(..., 4)`` (a view)."""
    return x[..., X_QUAT:X_QUAT + 4]


def body_rates_rad_s(x: np.ndarray) -> np.ndarray:
    """Body rates ``[p, q, r]`` (rad/s, body frame), shape ``(..., 3)`` (a view)."""
    return x[..., X_RATE:X_RATE + 3]


def rotor_speeds_rad_s(x: np.ndarray) -> np.ndarray:
    """Rotor speeds ``w1..w4`` (rad/s), shape ``(..., 4)`` (a view)."""
    return x[..., X_ROTOR:X_ROTOR + 4]


def altitude_m(x: np.ndarray):
    """Altitude (m, up): a float for one state, an array for a series."""
    return x[..., X_Z]


def vertical_rate_m_s(x: np.ndarray):
    """Vertical rate (m/s, up)."""
    return x[..., X_VZ]


def state_of_charge(x: np.ndarray):
    """Battery state of charge (0..1)."""
    return x[..., X_SOC]


def polarisation_voltage_v(x: np.ndarray):
    """Battery RC polarisation voltage (V)."""
    return x[..., X_VRC]


def make_state(*, position_m=(0.0, 0.0, 0.0), velocity_m_s=(0.0, 0.0, 0.0), quaternion=(1.0, 0.0, 0.0, 0.0),
               body_rates_rad_s=(0.0, 0.0, 0.0), rotor_speeds_rad_s=(0.0, 0.0, 0.0, 0.0), state_of_charge=1.0,
               polarisation_voltage_v=0.0) -> np.ndarray:
    """A state vector from named parts (the quaternion is normalised)."""
    x = np.zeros(N_STATE)
    x[X_POS:X_POS + 3] = position_m
    x[X_VEL:X_VEL + 3] = velocity_m_s
    q = np.asarray(quaternion, dtype=float)
    x[X_QUAT:X_QUAT + 4] = q / np.linalg.norm(q)
    x[X_RATE:X_RATE + 3] = body_rates_rad_s
    x[X_ROTOR:X_ROTOR + 4] = rotor_speeds_rad_s
    x[X_SOC] = state_of_charge
    x[X_VRC] = polarisation_voltage_v
    return x
