"""Sensors, link, scheduler and the PID closed loop."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from sphere_mpc.control import make_controller
from sphere_mpc.control.base import Command, CommandMode
from sphere_mpc.errors import ConfigError
from sphere_mpc.model import plant as pm
from sphere_mpc.params import Params, TimingParams
from sphere_mpc.sim import LinkChannel, Scenario, VehicleSim, simulate
from sphere_mpc.sim import kernel as K


def test_low_pass_filter_matches_analytic_exponential():
    p = Params()
    veh = VehicleSim(p)
    S = np.zeros(K.S_LEN)
    x = pm.initial_state(p)
    x[10] = 1.0  # a constant 1 rad/s roll rate held by the sampled state (a unit step into the filter)
    F = veh.F.copy()
    F[K.F_NOISE_ON] = 0.0
    raw, tmp, xi = np.empty(9), np.empty(9), np.empty(19)
    ts = 1.0 / p.timing.imu_rate_hz
    tau = p.sensors.filter_time_constant_s
    for n in range(1, 41):
        K.imu_sample(veh.P, F, S, x, x, 0.0, np.zeros(9), raw, tmp, xi)
        assert S[K.S_MEAS + 3] == pytest.approx(1.0 - math.exp(-n * ts / tau), rel=1e-12)


def test_command_reaches_flight_controller_at_arrival_tick():
    p = Params()
    veh = VehicleSim(p, rate_gains=p.pid.rate_gains)
    cmd = Command(CommandMode.RATES, np.array([0.3, 0.0, 0.0]), 12.0)
    arrival = 0.0123  # not a multiple of any loop period
    veh.push_command(cmd, arrival)
    first_tick = math.ceil(arrival * veh.base_hz)
    veh.advance_ticks(first_tick)  # ticks 0 .. first_tick-1 are all before the arrival
    assert veh.commands_delivered == 0
    veh.advance_ticks(1)
    assert veh.commands_delivered == 1
    assert veh.S[K.S_T_LAST_CMD] == arrival
    assert veh.S[K.S_SETPOINT + 1] == 0.3


def test_loss_rate_within_binomial_bounds():
    n, q = 20000, 0.2
    link = LinkChannel(0.0, q, np.random.default_rng(5))
    lost = sum(link.send(i * 0.01) is None for i in range(n))
    lo, hi = stats.binom.ppf([1e-6, 1 - 1e-6], n, q)
    assert lo <= lost <= hi
    assert link.dropped == lost and link.sent == n


@pytest.mark.parametrize("latency_s, loss", [(-0.001, 0.0), (math.inf, 0.0), (math.nan, 0.0), (0.0, 1.0),
                                             (0.0, -0.1), (0.0, math.nan)])
def test_link_channel_rejects_bad_latency_and_loss(latency_s, loss):
    with pytest.raises(ConfigError):
        LinkChannel(latency_s, loss)


@pytest.mark.parametrize("timing", [TimingParams(), TimingParams(plant_rate_hz=1200, imu_rate_hz=500,
                                                                 inner_rate_hz=250, outer_rate_hz=50)])
def test_scheduler_tick_counts_are_exact(timing):
    p = replace(Params(), timing=timing)
    veh = VehicleSim(p, rate_gains=p.pid.rate_gains)
    seconds = 60
    for _ in range(seconds * timing.outer_rate_hz):
        veh.advance_ticks(veh.base_hz // timing.outer_rate_hz)
    c = veh.counters()
    assert c["base_ticks"] == seconds * timing.base_rate_hz
    assert c["plant_ticks"] == seconds * timing.plant_rate_hz
    assert c["imu_ticks"] == seconds * timing.imu_rate_hz
    assert c["inner_ticks"] == seconds * timing.inner_rate_hz
    assert veh.t_s == seconds


def test_pid_settles_30_deg_roll_step_and_is_deterministic():
    p = Params()
    sc = Scenario(kind="step", axis="roll", angle_deg=30.0, duration_s=6.0, seed=3)
    a = simulate(p, make_controller("pid", p), sc)
    b = simulate(p, make_controller("pid", p), sc)
    m = a.metrics()
    assert abs(m["final_error_deg"]) < 1.0
    assert m["settling_time_s"] is not None and m["settling_time_s"] < 5.0
    assert np.array_equal(a.log, b.log)
    c = simulate(p, make_controller("pid", p), replace(sc, seed=4))
    assert not np.array_equal(a.log, c.log)  # the seed reaches the noise


class ScriptedController:
    """Open loop: a time-varying rate command that ignores the measurement (so two runs differ only by
    when the flight controller receives each command)."""

    name = "scripted"
    voltage_compensation = True

    def __init__(self, params):
        from sphere_mpc.control.base import ControllerStats

        self.inner_rate_gains = params.pid.rate_gains
        self.stats = ControllerStats()
        self.hover = params.vehicle.hover_thrust_n

    def reset(self):
        pass

    def set_input_delay(self, delay_s):
        pass

    def update(self, t_s, measurement, reference):
        return Command(CommandMode.RATES, np.array([0.2 * math.sin(7 * t_s), 0.0, 0.0]), self.hover + t_s)


@pytest.mark.parametrize("latency_s, shift", [(0.030, 6), (0.0125, 3)])
def test_simulated_commands_reach_the_flight_controller_exactly_latency_later(latency_s, shift):
    """Through simulate: the flight controller's set-point log with latency L equals the undelayed one
    shifted by L (12.5 ms is not a multiple of the 5 ms log period: the command sent at t is in use from
    the first log sample at or after t + L, i.e. 15 ms later)."""
    p = Params()
    sc = Scenario(kind="hover", duration_s=1.0)
    a = simulate(p, ScriptedController(p), sc)
    b = simulate(p, ScriptedController(p), replace(sc, latency_s=latency_s))
    for col in ("sp0", "sp_thrust_n"):
        assert np.array_equal(b.column(col)[shift:], a.column(col)[:-shift])
    assert np.all(b.column("sp_thrust_n")[:shift] == p.vehicle.hover_thrust_n)  # nothing arrived yet


def test_latency_delays_the_response_by_the_latency():
    """Noise-free: with a latency L, the angle leaves zero L later than without (same controller)."""
    p = replace(Params(), sensors=replace(Params().sensors, noise=False))
    sc = Scenario(kind="step", angle_deg=10.0, duration_s=1.5, step_time_s=0.5)

    def departure(latency):
        r = simulate(p, make_controller("pid", p), replace(sc, latency_s=latency))
        roll = np.degrees(r.euler_rad[:, 0])
        return r.t_s[np.flatnonzero(np.abs(roll) > 0.05)[0]]

    t0, t1 = departure(0.0), departure(0.030)
    assert t1 - t0 == pytest.approx(0.030, abs=0.006)  # within one inner-loop period + one log sample


def test_collision_disturbance_jumps_the_body_rate():
    p = replace(Params(), sensors=replace(Params().sensors, noise=False))
    sc = Scenario(kind="disturbance", duration_s=1.5, disturbance_time_s=1.0, disturbance_rate_deg_s=120.0)
    r = simulate(p, make_controller("pid", p), sc)
    i = np.searchsorted(r.t_s, 1.0)
    jump = np.degrees(r.rates_rad_s[i + 1, 0] - r.rates_rad_s[i - 1, 0])
    assert jump == pytest.approx(120.0, rel=0.1)


@pytest.mark.parametrize("kwargs, match", [
    ({"kind": "spin"}, "unknown scenario"), ({"axis": "sideways"}, "unknown axis"),
    ({"duration_s": 0.0}, "duration"), ({"duration_s": -1.0}, "duration"),
    ({"latency_s": -0.005}, "latency"), ({"loss": 1.0}, "loss"), ({"loss": -0.1}, "loss"),
])
def test_bad_scenarios(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        Scenario(**kwargs)


def test_scenario_round_trip():
    sc = Scenario(kind="tracking", seed=7, latency_s=0.01)
    assert Scenario.from_dict(sc.to_dict()) == sc
    times, vals = sc.step_schedule()
    assert np.all(np.diff(times) >= 1.0) and np.all(np.abs(vals) <= math.radians(30))
    assert np.array_equal(Scenario.from_dict(sc.to_dict()).step_schedule()[1], vals)


def test_wind_gusts_are_first_order_with_the_stated_spread():
    """Ornstein-Uhlenbeck gusts: stationary std and lag-1 autocorrelation exp(-dt / T) (closed forms)."""
    from sphere_mpc.sim import Wind

    p = Params()
    veh = VehicleSim(p, seed=2, wind=Wind(mean_m_s=(1.0, 0.0, 0.0), gust_std_m_s=1.5, gust_time_constant_s=0.5))
    w = veh._make_wind(400_000)
    g = w[20_000:, 0] - 1.0
    assert np.std(g) == pytest.approx(1.5, rel=0.05)
    a = np.corrcoef(g[:-1], g[1:])[0, 1]
    assert a == pytest.approx(math.exp(-1e-3 / 0.5), abs=2e-4)
    assert np.mean(w[:, 1]) == pytest.approx(0.0, abs=0.1)
