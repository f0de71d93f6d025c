"""The contact backend (``sim.mujoco_plant``) against independent truth.

Free flight: the compiled rigid body (itself tested against an independent Newton-Euler solve in
test_backends.py), with a tolerance derived from the one modelling difference. Contact: closed forms of
rigid-sphere mechanics (rolling, sliding, rolling resistance, an incline, momentum through a wall hit), with the
cage's inertia. The contact tests drive the backend's compiled step directly (``Bare``): rotors without thrust,
torque or momentum and no drag, so that the only forces are gravity, a known push and the contacts.
"""

import ctypes
import dataclasses
import math

import numpy as np
import pytest

from sphere_mpc.control import make_controller
from sphere_mpc.model import plant as pm
from sphere_mpc.model import state as st
from sphere_mpc.params import ContactParams, Params
from sphere_mpc.sim import Disturbance, Scenario, Wind, simulate
from sphere_mpc.sim.backends import PlantBackend, PlantKind
from sphere_mpc.sim.mujoco_plant import MujocoBody, mujoco_plant_step

DT_S = 1e-3
R_M = 0.2  # ContactParams' cage radius
_DPTR = ctypes.POINTER(ctypes.c_double)


def _held_torque(P, x, wind):
    """The body torques that depend on the rigid state (gyroscopic -w x h, rotational damping, the drag's moment
    from the centre of pressure): the terms the MuJoCo step holds over a step. Obtained as the shared torque at
    ``x`` minus the same at rest in the air (body rates 0, velocity = wind), where those terms vanish."""
    wr, dx, z = np.zeros(pm.W_LEN), np.zeros(st.N_STATE), np.zeros(3)
    pm.actuation(P, x, np.zeros(4), z, z, wind, 0.0, wr, dx)
    full = wr[pm.W_TORQUE:pm.W_TORQUE + 3].copy()
    rest = x.copy()
    rest[st.X_VEL:st.X_VEL + 3] = wind
    rest[st.X_RATE:st.X_RATE + 3] = 0.0
    pm.actuation(P, rest, np.zeros(4), z, z, wind, 0.0, wr, dx)
    return full - wr[pm.W_TORQUE:pm.W_TORQUE + 3]


class HeldTermBound:
    """First-order bound of the free-flight difference, accumulated along a trajectory (see the docstring of
    test_free_flight_open_loop_agrees_with_the_rigid_backend_within_the_held_term_bound)."""

    def __init__(self, P):
        self.P, self.J = P, np.array([P[pm.P_JX], P[pm.P_JY], P[pm.P_JZ]])
        self.prev, self.variation, self.attitude_rad = None, np.zeros(3), 0.0

    def rate_rad_s(self):
        return DT_S / 2 * self.variation / self.J

    def add(self, x, wind):
        g = _held_torque(self.P, x, wind)
        if self.prev is not None:
            self.variation += np.abs(g - self.prev)
        self.prev = g
        self.attitude_rad += DT_S * float(np.linalg.norm(self.rate_rad_s()))


def _angle_between_rad(qa, qb):
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(qa, qb)))))


class Bare:
    """The backend's compiled step called from Python with held inputs."""

    def __init__(self, scene, contact=None, *, thrust=False, gravity=True, params=None):
        p = params or Params()
        P = pm.pack_params(p)
        if not thrust:  # rotors without thrust, yaw reaction or momentum; no drag, no rotational damping
            for i in (pm.P_CT, pm.P_CM, pm.P_JR, pm.P_DRAG_LIN, pm.P_DRAG_QUAD, pm.P_ROT_LIN, pm.P_ROT_QUAD):
                P[i] = 0.0
        if not gravity:
            P[pm.P_G] = 0.0
        self.P, self.m, self.J, self.g = P, P[pm.P_MASS], P[pm.P_JY], P[pm.P_G]
        self.backend = MujocoBody(scene, contact or ContactParams())
        self.backend.bind(P)
        self.ctx = self.backend.native_step()[1]
        self.x = pm.initial_state(p)
        self.duty, self.f_ext, self.tau_ext, self.wind = np.zeros(4), np.zeros(3), np.zeros(3), np.zeros(3)

    def start(self, pos, vel=(0, 0, 0), rates=(0, 0, 0)):
        self.x[st.X_POS:st.X_POS + 3] = pos
        self.x[st.X_VEL:st.X_VEL + 3] = vel
        self.x[st.X_RATE:st.X_RATE + 3] = rates
        self.backend.reset(self.x)

    def touch_n(self):
        return float(self.backend.data.sensordata[self.backend._sadr])

    def step(self, n=1):
        a = [v.ctypes.data_as(_DPTR) for v in (self.P, self.x, self.duty, self.f_ext, self.tau_ext, self.wind)]
        for _ in range(n):
            mujoco_plant_step.ctypes(a[0], len(self.P), a[1], a[2], a[3], a[4], a[5], DT_S, self.ctx)

    def stick_gain(self):
        return self.backend.floats[10]  # FL_STICK_GAIN


def _on_floor(scene="hardwood", **contact):
    """At rest on a flat floor, settled (300 ms: the 10 ms critically damped cage is at rest to round-off); the
    cage centre at the centre of mass, and hardwood without rolling resistance (clean closed forms)."""
    c = ContactParams(**{"cage_center_offset_m": 0.0, "hardwood_rolling_resistance": 0.0, **contact})
    b = Bare(scene, c)
    b.start((0.0, 0.0, R_M + 1e-4))
    b.step(300)
    return b


# ---- free flight ---------------------------------------------------------------------------------------------

def test_free_flight_open_loop_agrees_with_the_rigid_backend_within_the_held_term_bound():
    """Tumbling (2 s, rates up to ~7 rad/s) under a fixed duty sequence, with wind: MuJoCo (scene air, RK4)
    against the compiled rigid body's RK4.

    Derivation. The actuator and battery states take the same RK4 step in both; the rotors' thrust and torques
    enter both as the RK4-weighted mean of the four stages (equal velocity increments; what differs is O(dt^3)
    per step in position and attitude). The one modelling difference: the rigid-state-dependent torques g(x)
    (gyroscopic -w x h, rotational damping, the drag moment at the centre of pressure) are held at the step's
    start instead of evaluated per stage. The rate increment per step then misses (dt^2/2) dg/dt / J, which summed
    over the run is at most (dt/2) TV(g) / J per axis (TV: total variation of g along the trajectory). The
    attitude error is at most the time integral of that rate error. The bound is first order (it neglects the
    error's own propagation through the dynamics), measured on the reference trajectory as it goes. The
    measured gap must lie below the bound and within 100x of it (docs/contact.md has the numbers).
    """
    p = Params()
    P = pm.pack_params(p)
    mj = Bare("air", thrust=True, params=p)
    x0 = pm.initial_state(p)
    x0[st.X_RATE:st.X_RATE + 3] = [0.8, -0.4, 0.2]
    x0[st.X_VEL:st.X_VEL + 3] = [1.0, 0.5, -0.2]
    mj.x[:] = x0
    mj.backend.reset(mj.x)
    mj.wind[:] = (3.0, -1.0, 0.0)
    ref, work = x0.copy(), np.zeros((6, st.N_STATE))
    rng = np.random.default_rng(1)
    bound = HeldTermBound(P)
    bound.add(ref, mj.wind)
    gap_att, gap_rate = 0.0, 0.0
    for k in range(2000):
        if k % 100 == 0:
            mj.duty[:] = rng.uniform(450, 750, 4)
        pm.rk4_step(P, ref, mj.duty, mj.f_ext, mj.tau_ext, mj.wind, DT_S, work)
        mj.step()
        bound.add(ref, mj.wind)
        gap_att = max(gap_att, _angle_between_rad(st.quaternion(ref), st.quaternion(mj.x)))
        gap_rate = max(gap_rate, float(np.max(np.abs(st.body_rates_rad_s(ref) - st.body_rates_rad_s(mj.x)))))
    assert np.linalg.norm(st.body_rates_rad_s(ref)) > 3.0  # it tumbled
    rate_bound = float(np.max(bound.rate_rad_s()))
    assert bound.attitude_rad / 100 < gap_att < bound.attitude_rad
    assert rate_bound / 100 < gap_rate < rate_bound
    # the actuator states do not depend on the rigid body: the same RK4 step, to round-off
    assert np.max(np.abs(ref[st.X_ROTOR:st.X_ROTOR + 4] - mj.x[st.X_ROTOR:st.X_ROTOR + 4])) < 1e-9


class RecordingRigid(PlantBackend):
    """The compiled rigid RK4 step called from Python (bit-identical to the default backend, test_backends.py),
    accumulating the held-term bound along the closed-loop trajectory with the wind the loop hands it."""

    name = "recording-rigid"
    kind = PlantKind.PYTHON

    def bind(self, P):
        super().bind(P)
        self.work = np.zeros((6, st.N_STATE))
        self.bound = HeldTermBound(P)

    def step(self, x, duty, f_ext_n, tau_ext_nm, wind_m_s, dt_s):
        self.bound.add(x, wind_m_s)
        pm.rk4_step(self.P, x, duty, f_ext_n, tau_ext_nm, wind_m_s, dt_s, self.work)


_GUSTS = Wind((2.0, -1.0, 0.0), 1.0, 0.3)


@pytest.mark.parametrize("controller", ["pid", "mpc-pid"])
@pytest.mark.parametrize("case", ["roll-step-gusts", "yaw-spin-up"])
def test_free_flight_closed_loop_agrees_with_the_rigid_backend(controller, case):
    """Closed loop: a 30 deg roll step in gusts, and a yaw step with a 6 rad/s yaw-rate hit (the rotors spin up
    and down hard: spin-up reaction and gyroscopic torque at their largest). Same seed, so the same sensor noise.

    The held-term bound of the open-loop test, accumulated along the closed-loop reference trajectory, bounds the
    attitude gap; the loop's feedback removes most of the gap (it sees the attitude and corrects it), so here the
    bound is loose (measured 160-7000x) and only the upper side is checked; its tightness is the open-loop test's.
    """
    p = Params()
    if case == "roll-step-gusts":
        sc = Scenario(kind="step", angle_deg=30, duration_s=2.0, seed=3, wind=_GUSTS)
    else:
        sc = Scenario(kind="step", axis="yaw", angle_deg=30, duration_s=2.0, seed=3, wind=_GUSTS,
                      disturbances=(Disturbance("rate_jump", 1.0, (3.0, -2.0, 6.0)),))
    rec = RecordingRigid()
    ref = simulate(p, make_controller(controller, p), sc, plant=rec)
    mj = simulate(p, make_controller(controller, p), sc, plant=MujocoBody("air"))
    assert mj.log.shape == ref.log.shape
    gap = float(np.max(np.abs(mj.euler_rad - ref.euler_rad)))
    assert 0.0 < gap < rec.bound.attitude_rad
    assert mj.counters["contact_fraction"] == 0.0


# ---- contact against closed forms ------------------------------------------------------------------------------

def test_a_pushed_sphere_rolls_at_the_closed_form_acceleration_and_v_equals_omega_r():
    """A horizontal force F through the centre (cage centre at the centre of mass, no rolling resistance):
    m a = F - f, J alpha = f R, a = alpha R  ->  a = F / (m + J / R^2), friction f = F - m a.

    Slip tolerance: in the stick phase our friction is viscous, f = k v_slip (k the stick gain), so while the
    push lasts the contact point creeps at exactly v_slip = f / k (~3 mm/s here); once the push ends f -> 0 and
    v = omega R to round-off (the slip halves each step: k is half the deadbeat gain).
    """
    b = _on_floor()
    F = 2.0
    b.f_ext[:] = (F, 0.0, 0.0)
    b.step(200)  # past the stick transient (the slip converges by half per step)
    v0 = b.x[st.X_VEL]
    b.step(800)
    a_closed = F / (b.m + b.J / R_M**2)
    assert (b.x[st.X_VEL] - v0) / 0.8 == pytest.approx(a_closed, rel=1e-9)
    f = F - b.m * a_closed
    slip = b.x[st.X_VEL] - b.x[st.X_Q] * R_M
    assert slip == pytest.approx(f / b.stick_gain(), rel=1e-6)
    b.f_ext[:] = 0.0
    b.step(100)
    v, w = b.x[st.X_VEL], b.x[st.X_Q]
    assert v > 1.0
    assert abs(v - w * R_M) < 1e-9 * v
    assert abs(b.x[st.X_VEL + 1]) < 1e-12 and abs(b.x[st.X_P]) < 1e-12  # straight, no sideways roll


def test_a_sliding_sphere_decelerates_at_mu_g_until_it_rolls_at_the_closed_form_speed():
    """Thrown without spin at v0 on hardwood (mu 0.3): the friction mu m g decelerates the centre at mu g and
    spins the sphere up at mu m g R / J, until the contact point stops slipping at
    t* = v0 / (mu g (1 + m R^2 / J)), at v_roll = v0 / (1 + J / (m R^2)) (5/7 v0 for a solid sphere; the cage's
    J / (m R^2) is 0.43). Both must hold to round-off: the sliding friction is Coulomb's exactly, and the stick
    phase that follows has zero slip with no push."""
    b = _on_floor()
    mu, v0 = 0.30, 2.0
    b.x[st.X_VEL] = v0
    v, slip = [], []
    for _ in range(600):
        b.step()
        v.append(b.x[st.X_VEL])
        slip.append(b.x[st.X_VEL] - b.x[st.X_Q] * R_M)
    v, slip = np.array(v), np.array(slip)
    assert (v[10] - v[110]) / 0.1 == pytest.approx(mu * b.g, rel=1e-6)
    t_star = v0 / (mu * b.g * (1 + b.m * R_M**2 / b.J))
    assert 0.1 < t_star < 0.5
    v_roll = v0 / (1 + b.J / (b.m * R_M**2))
    assert v[-1] == pytest.approx(v_roll, rel=1e-9)
    assert b.x[st.X_Q] * R_M == pytest.approx(v_roll, rel=1e-9)
    # Coulomb sliding ends where the slip, falling at mu g (1 + m R^2 / J), reaches mu N / k: there the viscous
    # stick phase takes over (and halves the slip every step); that is within a step of the closed form
    slip_rate = mu * b.g * (1 + b.m * R_M**2 / b.J)
    stick_from_s = (np.argmax(slip < mu * b.m * b.g / b.stick_gain()) + 1) * DT_S
    assert abs(stick_from_s - (t_star - mu * b.m * b.g / b.stick_gain() / slip_rate)) <= DT_S


def test_rolling_resistance_decelerates_a_rolling_sphere_at_c_g_over_one_plus_j_over_m_r2():
    """Rolling at 1 m/s on lawn (c = 0.10): the resistance moment c N R opposes the rolling; with the friction f
    keeping the roll, m a = f and J a / R = -f R - c N R, so a = -c g / (1 + J / (m R^2)) (slowing down)."""
    b = _on_floor("lawn")
    c = ContactParams().lawn_rolling_resistance
    b.x[st.X_VEL] = 1.0
    b.x[st.X_Q] = 1.0 / R_M
    b.step(100)
    v1 = b.x[st.X_VEL]
    b.step(500)
    a = (b.x[st.X_VEL] - v1) / 0.5
    assert a < 0
    assert a == pytest.approx(-c * b.g / (1 + b.J / (b.m * R_M**2)), rel=1e-6)


def test_a_sphere_rolls_down_an_incline_at_g_sin_theta_over_one_plus_j_over_m_r2(tmp_path):
    """A user scene: a plane tilted 10 deg (friction 0.5, no rolling resistance, as the scene's own numerics).
    From rest the sphere rolls down at a = g sin(theta) / (1 + J / (m R^2)) along the slope (the needed
    friction ratio, tan(theta) (J/mR^2)/(1 + J/mR^2) = 0.05, is far below mu)."""
    theta = math.radians(10.0)
    scene = tmp_path / "slope.xml"
    scene.write_text('<mujoco><custom><numeric name="rolling_resistance" data="0"/>'
                     '<numeric name="ground_friction" data="0.5"/></custom>'
                     '<worldbody><geom name="slope" type="plane" size="50 50 0.1" euler="0 10 0"/></worldbody>'
                     '</mujoco>')
    b = Bare(str(scene), ContactParams(cage_center_offset_m=0.0))
    normal = np.array([math.sin(theta), 0.0, math.cos(theta)])
    downhill = np.array([math.cos(theta), 0.0, -math.sin(theta)])
    b.start(normal * (R_M + 1e-4))
    b.step(200)
    v1 = float(np.dot(b.x[st.X_VEL:st.X_VEL + 3], downhill))
    b.step(700)
    v2 = float(np.dot(b.x[st.X_VEL:st.X_VEL + 3], downhill))
    assert (v2 - v1) / 0.7 == pytest.approx(b.g * math.sin(theta) / (1 + b.J / (b.m * R_M**2)), rel=1e-6)
    assert abs(float(np.dot(b.x[st.X_VEL:st.X_VEL + 3], normal))) < 1e-6  # stays on the slope


@pytest.mark.parametrize("wall_friction", [0.0, 0.4])
def test_a_wall_hit_impulse_equals_the_change_of_momentum(wall_friction):
    """No gravity, no thrust: the cage flies at 2 m/s into the room's east wall, head on. The integral of the
    touch sensor's normal force over the steps equals m |dv| (implicitfast integrates the velocity with the force
    of the step's forward pass, which is what the sensor reports): to round-off. Without wall friction the angular
    impulse about the centre of mass is the normal force's through the cage centre, 2 cm above: J_y dq = -offset I
    (to the lever's turn during the hit)."""
    c = ContactParams(wall_friction=wall_friction)
    b = Bare("room", c, gravity=False)
    b.start((2.5, 0.0, 1.0), vel=(2.0, 0.0, 0.0))
    impulse, hit_steps, v_before = 0.0, 0, b.x[st.X_VEL]
    for _ in range(600):
        b.step()
        impulse += b.touch_n() * DT_S
        hit_steps += b.touch_n() > 0
    assert 0 < hit_steps < 50
    v_after = b.x[st.X_VEL]
    assert v_after < 0  # it bounced back
    assert impulse == pytest.approx(b.m * (v_before - v_after), rel=1e-9)
    if wall_friction == 0.0:
        # the lever turns with the body during the hit, by at most |q| x the hit's duration: its moment arm
        # shrinks by at most 1 - cos of that
        tilt_rad = abs(b.x[st.X_Q]) * hit_steps * DT_S
        assert b.x[st.X_Q] == pytest.approx(-c.cage_center_offset_m * impulse / b.J, rel=1 - math.cos(tilt_rad))
    else:  # friction at the contact point (R from the cage centre) acts too: some other pitch-rate change
        assert abs(b.x[st.X_Q]) > 0.1


# ---- determinism ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("scene", ["hardwood", "gravel"])
def test_the_same_seed_and_scene_give_bit_identical_runs(scene):
    p = Params()
    sc = Scenario(kind="ground-roll", angle_deg=10, duration_s=1.5, seed=11, thrust_fraction=0.8)
    runs = [simulate(p, make_controller("pid", p), sc, plant=MujocoBody(scene, p.contact)) for _ in range(2)]
    assert np.array_equal(runs[0].log, runs[1].log)
    assert runs[0].counters == runs[1].counters
    assert runs[0].counters["contact_fraction"] > 0.2
    other = simulate(p, make_controller("pid", p), dataclasses.replace(sc, seed=12), plant=MujocoBody(scene, p.contact))
    assert not np.array_equal(other.log, runs[0].log)  # the seed matters (sensor noise)
