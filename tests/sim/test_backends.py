"""The plant seam: every backend kind behind the same flight-controller loop.

Oracles: the compiled rigid body stepped from Python through the PYTHON kind and through the NATIVE kind
(same arithmetic, so the runs must agree bit for bit: any slip in the seam's tick order, held inputs,
collision timing or counters shows), and an independent Newton-Euler model integrated by solve_ivp (a second
method: agreement to a tolerance derived below).
"""

import math

import numpy as np
import pytest

from sphere_mpc.control import make_controller
from sphere_mpc.errors import ConfigError
from sphere_mpc.model import plant as pm
from sphere_mpc.model import state as st
from sphere_mpc.params import Params
from sphere_mpc.sim import Disturbance, Scenario, VehicleSim, Wind, simulate
from sphere_mpc.sim import kernel as K
from sphere_mpc.sim.backends import (
    PLANT_BACKENDS,
    NativeRigidBody,
    PlantBackend,
    PlantKind,
    RigidBody,
    ScipyRigidBody,
    make_plant_backend,
)


class PythonRk4(PlantBackend):
    """The compiled RK4 step called from Python: the PYTHON path with the default backend's arithmetic."""

    name = "python-rk4"
    kind = PlantKind.PYTHON

    def __init__(self):
        self.work = np.zeros((6, st.N_STATE))
        self.steps = 0

    def step(self, x, duty, f_ext_n, tau_ext_nm, wind_m_s, dt_s):
        self.steps += 1
        pm.rk4_step(self.P, x, duty, f_ext_n, tau_ext_nm, wind_m_s, dt_s, self.work)

    def stats(self):
        return {"python_steps": self.steps}


def _busy_scenario(**kw):
    """Everything the loop holds over a plant step: gusts, a torque and a force pulse, a collision."""
    dist = (Disturbance("torque", 0.4, (0.2, -0.1, 0.05), 0.15), Disturbance("force", 0.7, (1.0, 0.5, -2.0), 0.2),
            Disturbance("rate_jump", 1.0, (0.8, -0.4, 0.2)))
    return Scenario(kind="step", duration_s=1.5, seed=7, wind=Wind((1.0, -0.5, 0.0), 0.6, 0.3), disturbances=dist,
                    latency_s=0.013, **kw)


@pytest.mark.parametrize("backend_cls", [PythonRk4, NativeRigidBody])
@pytest.mark.parametrize("controller", ["pid", "mpc-pid"])
def test_every_backend_kind_runs_the_same_loop_bit_for_bit(backend_cls, controller):
    p = Params()
    sc = _busy_scenario()
    ref = simulate(p, make_controller(controller, p), sc)
    other = simulate(p, make_controller(controller, p), sc, plant=backend_cls())
    assert np.array_equal(ref.log, other.log)
    for name in ("imu_ticks", "plant_ticks", "inner_ticks", "base_ticks"):
        assert other.counters[name] == ref.counters[name]
    if backend_cls is PythonRk4:
        assert other.counters["python_steps"] == ref.counters["plant_ticks"] == round(sc.duration_s * 1000)


def test_python_kind_resumes_mid_call_at_odd_tick_counts():
    """advance_ticks over spans that end between plant ticks, IMU ticks and inner ticks."""
    p = Params()
    a = VehicleSim(p, seed=3, rate_gains=p.pid.rate_gains, disturbances=(Disturbance("rate_jump", 0.0123, (1, 0, 0)),))
    b = VehicleSim(p, seed=3, rate_gains=p.pid.rate_gains, disturbances=(Disturbance("rate_jump", 0.0123, (1, 0, 0)),),
                   backend=PythonRk4())
    rng = np.random.default_rng(0)
    for _ in range(60):
        n = int(rng.integers(1, 9))
        a.advance_ticks(n)
        b.advance_ticks(n)
        assert np.array_equal(a.x, b.x) and np.array_equal(a.S, b.S)
    assert np.array_equal(a.log_rows(), b.log_rows())


def test_independent_rigid_body_agrees_with_the_compiled_one_open_loop():
    """Same held inputs, two integrators and two rigid-body codes: RK4 at 1 ms against DOP853 at rtol 1e-10.

    RK4's local error at 1 ms is ~ dt^5 |x^(5)| ~ 1e-13 per step here; over 1500 steps that is ~1e-10, and
    solve_ivp's tolerance adds ~1e-10: 1e-7 leaves a wide margin and still catches any term that differs.
    """
    p = Params()
    P = pm.pack_params(p)
    x0 = pm.initial_state(p)
    x0[st.X_RATE:st.X_RATE + 3] = [0.8, -0.4, 0.2]
    x0[st.X_VEL:st.X_VEL + 3] = [1.0, 0.5, -0.2]
    duty = np.array([600.0, 640.0, 620.0, 610.0])
    f_ext, tau_ext, wind = np.array([0.3, -0.2, 0.5]), np.array([0.01, -0.02, 0.005]), np.array([1.0, -0.5, 0.0])
    a, b = x0.copy(), x0.copy()
    backend = ScipyRigidBody()
    backend.bind(P)
    work = np.zeros((6, st.N_STATE))
    for _ in range(1500):
        pm.rk4_step(P, a, duty, f_ext, tau_ext, wind, 1e-3, work)
        backend.step(b, duty, f_ext, tau_ext, wind, 1e-3)
    assert np.max(np.abs(a - b)) < 1e-7
    assert np.linalg.norm(st.body_rates_rad_s(a) - st.body_rates_rad_s(x0)) > 0.1  # it did tumble


@pytest.mark.parametrize("controller", ["pid", "mpc-pid"])
def test_independent_rigid_body_agrees_with_the_compiled_one_in_the_loop(controller):
    """The same, closed through the flight controller and the outer loop (gusts, a push, a torque, a collision).

    The loop turns the integrators' ~1e-9 difference into up to ~1e-7 rad where a rate or rotor limit switches
    one sample earlier or later (measured: PID 1.1e-7 rad, MPC-PID 9e-10 rad): the bounds leave a factor 10.
    """
    p = Params()
    dist = (Disturbance("force", 0.7, (1.0, 0.5, -2.0), 0.2), Disturbance("rate_jump", 1.0, (0.8, -0.4, 0.2)),
            Disturbance("torque", 0.4, (0.05, -0.03, 0.02), 0.15))
    sc = Scenario(kind="step", angle_deg=15, duration_s=1.5, seed=7, wind=Wind((1.0, -0.5, 0.0), 0.6, 0.3),
                  disturbances=dist)
    ref = simulate(p, make_controller(controller, p), sc)
    backend = ScipyRigidBody()
    other = simulate(p, make_controller(controller, p), sc, plant=backend)
    assert other.log.shape == ref.log.shape
    assert np.max(np.abs(other.euler_rad - ref.euler_rad)) < 1e-6
    assert np.max(np.abs(other.z_m - ref.z_m)) < 1e-5
    assert other.counters["plant_rhs_evaluations"] > other.counters["plant_ticks"]


def test_collision_jumps_the_body_rates_once_at_its_tick_on_every_backend():
    p = Params()
    jump = np.array([0.5, -0.25, 0.125])
    for backend in (RigidBody(), PythonRk4(), NativeRigidBody()):
        veh = VehicleSim(p, disturbances=(Disturbance("rate_jump", 0.01, tuple(jump)),), backend=backend)
        veh.advance_to(0.009)  # the plant step ending at 0.010 has not run yet
        before = st.body_rates_rad_s(veh.x).copy()
        veh.advance_to(0.0095)  # ... now it has (plant ticks every 1 ms), and the jump with it
        after = st.body_rates_rad_s(veh.x)
        # level hover: one 1 ms step changes the rates by far less than the jump
        assert np.allclose(after - before, jump, atol=1e-6), backend.name
        veh.advance_to(0.05)
        assert abs(st.body_rates_rad_s(veh.x)[0] - after[0]) < 0.5  # not applied twice


def test_backend_registry_and_bad_backends():
    assert set(PLANT_BACKENDS) >= {"rigid", "rigid-native", "scipy"}
    assert isinstance(make_plant_backend("rigid"), RigidBody)
    with pytest.raises(ConfigError, match="unknown plant backend 'mujoko'"):
        make_plant_backend("mujoko")
    with pytest.raises(ConfigError, match="PlantBackend"):
        VehicleSim(Params(), backend=object())


def test_native_backend_without_a_step_is_refused_at_construction():
    class Broken(PlantBackend):
        name = "broken"
        kind = PlantKind.NATIVE

    with pytest.raises(NotImplementedError, match="no native step"):
        VehicleSim(Params(), backend=Broken())


def test_log_rate_is_chosen_by_the_user_and_checked():
    p = Params()
    sc = Scenario(kind="step", duration_s=1.0)
    fast = simulate(p, make_controller("pid", p), sc, log_rate_hz=1000)
    default = simulate(p, make_controller("pid", p), sc)
    assert np.allclose(np.diff(fast.t_s), 1e-3) and np.allclose(np.diff(default.t_s), 5e-3)
    # the same run, sampled more densely: every default row is in the fast log
    idx = np.searchsorted(fast.t_s, default.t_s)
    assert np.array_equal(fast.log[idx, 1:9], default.log[:, 1:9])
    for bad in (300, 0, -5, math.nan, 2000):
        with pytest.raises(ConfigError, match="log rate"):
            VehicleSim(p, log_rate_hz=bad)
    assert K.LOG_COLUMNS[0] == "t_s"
