"""Plant backends: what integrates the vehicle's body between two plant ticks of the flight-controller loop.

The flight-controller side (IMU, filter, rate PID, mixer, ESC, link, disturbance schedule: ``sim.kernel``)
calls the plant once per plant tick with the ESC duties, the external force and torque and the wind held over
the step, and reads the 19-entry state ``x`` (``model.state``) back. A backend is one of three kinds:

``COMPILED``
    the numba rigid body (:class:`RigidBody`, the default): ``model.plant.rk4_step`` inline in the loop.
``NATIVE``
    a compiled C-ABI step called by its address from inside the loop (``sim.native``); the loop stays
    compiled and cached. This is the slot for a rigid-body and contact engine such as MuJoCo
    (``mj_step`` through ctypes). :class:`NativeRigidBody` shows the contract on the numba rigid body.
``PYTHON``
    a Python ``step`` called between compiled flight-controller ticks: slower, any Python code (a
    different integrator, an engine's Python bindings, a test double). :class:`ScipyRigidBody` integrates an
    independent Newton-Euler model with ``scipy.integrate.solve_ivp``.

Whatever integrates the rigid body, the models outside it are shared: motor lag, the ESC (eq. 12), the
battery, drag at the centre of pressure, the rotors' gyroscopic and spin-up torques and the external
disturbances are ``model.plant.actuation``, which every backend evaluates (per integration stage, or held
over the step where the engine allows no better; say which). A backend must take ``x`` as given at the start
of each step (the loop itself changes the body rates on a collision) and leave the new state in ``x``.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..model import plant as pm
from ..model import state as st
from .plant_base import PlantBackend, PlantKind

__all__ = ["CONTACT_BACKENDS", "PLANT_BACKENDS", "NativeRigidBody", "PlantBackend", "PlantKind", "RigidBody",
           "ScipyRigidBody", "make_plant_backend"]


class RigidBody(PlantBackend):
    """The numba rigid body, stepped inline by the compiled loop (RK4, shared terms at every stage)."""

    name = "rigid"
    kind = PlantKind.COMPILED


class NativeRigidBody(PlantBackend):
    """The numba rigid body behind the ``NATIVE`` contract: a ``cfunc`` called by address from the loop.

    It exists to hold the seam to account (the same steps as :class:`RigidBody`, bit for bit, tested) and as
    the template of a compiled engine backend.
    """

    name = "rigid-native"
    kind = PlantKind.NATIVE

    def native_step(self) -> tuple[int, int]:
        from .native_rigid import native_rigid_step

        return int(native_rigid_step.address), 0


class ScipyRigidBody(PlantBackend):
    """An independent rigid body in plain Python: Newton-Euler with the rotation matrix, integrated by
    ``solve_ivp`` (DOP853, ``rtol``), the shared models (``model.plant.actuation``) at every evaluation.

    About 100x slower than :class:`RigidBody`: for checks and experiments, not for studies.
    """

    name = "scipy"
    kind = PlantKind.PYTHON

    def __init__(self, rtol: float = 1e-10, atol: float = 1e-12) -> None:
        self.rtol, self.atol = rtol, atol
        self._wrench = np.zeros(pm.W_LEN)
        self._dx = np.zeros(st.N_STATE)
        self.evaluations = 0

    def bind(self, P: np.ndarray) -> None:
        super().bind(P)
        self._J = np.array([P[pm.P_JX], P[pm.P_JY], P[pm.P_JZ]])
        self._r = pm.rotor_positions_m(P[pm.P_ARM])

    def _rhs(self, x, w_ss, i_bat, f_ext, tau_ext, wind):
        self.evaluations += 1
        P, wr, dx = self.P, self._wrench, self._dx
        x = x.copy()
        x[st.X_QUAT:st.X_QUAT + 4] /= np.linalg.norm(st.quaternion(x))
        pm.actuation(P, x, w_ss, f_ext, tau_ext, wind, i_bat, wr, dx)  # shared: rotors, battery, drag, gyro
        out = dx.copy()
        R = pm.rotation_matrix(st.quaternion(x))
        thrusts = wr[pm.W_THRUST:pm.W_THRUST + 4]
        force = R[:, 2] * thrusts.sum() + wr[pm.W_FORCE:pm.W_FORCE + 3] - np.array([0.0, 0.0, P[pm.P_MASS] * P[pm.P_G]])
        w = st.body_rates_rad_s(x)
        torque = np.cross(self._r, np.outer(thrusts, [0.0, 0.0, 1.0])).sum(axis=0) + wr[pm.W_TORQUE:pm.W_TORQUE + 3]
        out[st.X_POS:st.X_POS + 3] = st.velocity_m_s(x)
        out[st.X_VEL:st.X_VEL + 3] = force / P[pm.P_MASS]
        out[st.X_RATE:st.X_RATE + 3] = (torque - np.cross(w, self._J * w)) / self._J
        qw, qx, qy, qz = st.quaternion(x)
        p, q, r = w
        out[st.X_QUAT:st.X_QUAT + 4] = 0.5 * np.array([-qx * p - qy * q - qz * r, qw * p + qy * r - qz * q,
                                                       qw * q - qx * r + qz * p, qw * r + qx * q - qy * p])
        return out

    def step(self, x, duty, f_ext_n, tau_ext_nm, wind_m_s, dt_s) -> None:
        from scipy.integrate import solve_ivp

        P = self.P
        # the same zero-order holds as the compiled step: ESC speeds and battery current from the step's start
        v_bat, i_bat = pm.battery_terminal(P, x)
        w_ss = np.array([pm.rotor_speed_from_duty(P, float(d), v_bat) for d in duty])
        args = (w_ss, i_bat, np.array(f_ext_n), np.array(tau_ext_nm), np.array(wind_m_s))
        sol = solve_ivp(lambda t, s: self._rhs(s, *args), (0.0, dt_s), x.copy(), method="DOP853",
                        rtol=self.rtol, atol=self.atol)
        if not sol.success:  # pragma: no cover (solve_ivp does not fail on this smooth system)
            raise ConfigError(f"plant backend 'scipy': solve_ivp failed: {sol.message}")
        x[:] = sol.y[:, -1]
        x[st.X_QUAT:st.X_QUAT + 4] /= np.linalg.norm(st.quaternion(x))
        x[st.X_ROTOR:st.X_ROTOR + 4] = np.clip(st.rotor_speeds_rad_s(x), P[pm.P_WMIN], P[pm.P_WMAX])

    def stats(self) -> dict:
        return {"plant_rhs_evaluations": self.evaluations}


def _mujoco_backend(scene: str, params):
    from .mujoco_plant import MujocoBody  # its own module: the cfunc loads only when asked for
    from .scenes import resolve_scene

    resolve_scene(scene)  # an unknown name or a missing file: one line before anything runs
    return MujocoBody(scene, params.contact, plant_rate_hz=params.timing.plant_rate_hz)


#: name -> backend factory ``(scene, params)`` (``simulate --plant NAME``); only ``mujoco`` has scenes
PLANT_BACKENDS = {
    RigidBody.name: lambda scene, params: RigidBody(),
    NativeRigidBody.name: lambda scene, params: NativeRigidBody(),
    ScipyRigidBody.name: lambda scene, params: ScipyRigidBody(),
    "mujoco": _mujoco_backend,
}
#: the backends whose bodies have a cage that touches a scene (their class sets ``touches_scene``)
CONTACT_BACKENDS = ("mujoco",)


def make_plant_backend(name: str, params=None, scene: str | None = None) -> PlantBackend:
    """A new backend by name (one of :data:`PLANT_BACKENDS`); ``scene`` (``sim.scenes``) for the contact backend,
    whose cage and surfaces come from ``params.contact`` (default parameters when None). The rigid backends
    simulate free air and refuse any scene but ``air``."""
    from ..params import Params

    if name not in PLANT_BACKENDS:
        raise ConfigError(f"unknown plant backend '{name}' (known: {', '.join(PLANT_BACKENDS)})")
    if name not in CONTACT_BACKENDS and scene not in (None, "air"):
        raise ConfigError(f"plant '{name}' simulates free air only: scene '{scene}' needs --plant mujoco")
    return PLANT_BACKENDS[name]("air" if scene is None else scene, params if params is not None else Params())
