"""Scenario references beyond held steps: segments (hold / ramp / sine) and interpolated samples equal their
analytic forms, the simulator samples them every cycle over the times the controller asks for, the files are
validated with one-line errors and printed back so that a run reruns from its files."""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest

from sphere_mpc import sim
from sphere_mpc.cli import main
from sphere_mpc.control.base import Command, CommandMode, ControllerStats
from sphere_mpc.errors import ConfigError
from sphere_mpc.params import Params
from sphere_mpc.sim.scenarios import FIXED_TRACKING_PROFILE, Reference, Scenario, Segment, scenario_to_toml


def test_segments_equal_the_analytic_ramp_and_sine():
    ref = Reference(segments=(Segment("hold", 1.0, 5.0), Segment("ramp", 2.0, -15.0),
                              Segment("sine", 3.0, 2.0, amplitude_deg=10.0, frequency_hz=0.25, phase_deg=30.0)))
    t = np.linspace(0.0, 8.0, 801)
    want = np.where(t < 1.0, 5.0, np.where(t < 3.0, 5.0 + (-20.0) * (t - 1.0) / 2.0,
                                           2.0 + 10.0 * np.sin(2 * np.pi * 0.25 * (t - 3.0) + np.pi / 6)))
    end = 2.0 + 10.0 * math.sin(2 * math.pi * 0.25 * 3.0 + math.pi / 6)
    want = np.where(t >= 6.0, end, want)  # after the last piece: its end value, held
    np.testing.assert_allclose(np.degrees(ref.angle_rad(t)), want, atol=1e-9)
    times, vals = ref.steps(10.0)
    np.testing.assert_allclose(times, [0.0])
    np.testing.assert_allclose(np.degrees(vals), [5.0])


def test_samples_are_linearly_interpolated_and_held_outside():
    ref = Reference(t_s=(0.5, 1.0, 3.0), angle_deg=(0.0, 10.0, -10.0))
    t = np.array([0.0, 0.5, 0.75, 1.0, 2.0, 3.0, 9.0])
    np.testing.assert_allclose(np.degrees(ref.angle_rad(t)), [0.0, 0.0, 5.0, 10.0, 0.0, -10.0, -10.0], atol=1e-12)


def test_fixed_tracking_profile_is_the_default_and_the_same_for_every_seed():
    a, b = Scenario(kind="tracking", seed=1, duration_s=30), Scenario(kind="tracking", seed=2, duration_s=30)
    t = np.arange(0.0, 30.0, 0.01)
    np.testing.assert_array_equal(a.reference_at(t), b.reference_at(t))
    deg = np.degrees(a.reference_at(t)[:, 1])
    assert 10.0 <= np.max(np.abs(deg)) <= 15.0 + 1e-9
    np.testing.assert_allclose(deg[t >= 12.0][:1200], deg[:1200], atol=1e-9)  # repeats every 12 s
    assert a.angle_reference() is FIXED_TRACKING_PROFILE
    r1, r2 = (Scenario(kind="tracking", tracking_profile="random-steps", seed=s) for s in (1, 2))
    assert not np.array_equal(r1.reference_at(t[:500]), r2.reference_at(t[:500]))


def test_initial_offsets_are_seeded_and_reach_the_plant():
    sc = Scenario(kind="hover", seed=3, duration_s=0.05, initial_attitude_sd_deg=2.0, initial_rate_sd_deg_s=5.0)
    att, rates = sc.initial_offsets()
    assert np.array_equal(att, sc.initial_offsets()[0]) and not np.array_equal(
        att, Scenario(kind="hover", seed=4, initial_attitude_sd_deg=2.0).initial_offsets()[0])
    assert Scenario(kind="hover").initial_offsets()[0].tolist() == [0.0, 0.0, 0.0]
    res = sim.simulate(Params(), _Spy(), sc)
    np.testing.assert_allclose(res.euler_rad[0], att, atol=2e-3)  # the first logged row, 5 ms in


class _Spy:
    """Records the references it is given; asks for a preview at odd offsets."""

    name = "spy"
    inner_rate_gains = Params().pid.rate_gains
    voltage_compensation = True

    def __init__(self, offsets=()):
        self.preview_offsets_s = np.asarray(offsets, dtype=float)
        self.stats = ControllerStats()
        self.seen: list[tuple[float, np.ndarray]] = []

    def reset(self):
        self.seen.clear()

    def set_input_delay(self, delay_s):
        pass

    def update(self, t_s, measurement, reference):
        self.seen.append((t_s, np.array(reference)))
        return Command(CommandMode.RATES, np.zeros(3), Params().vehicle.hover_thrust_n)


@pytest.mark.parametrize("offsets", [(), (0.013, 0.05, 0.4)])
def test_simulator_samples_the_reference_every_cycle_over_the_asked_times(offsets):
    ref = Reference(segments=(Segment("ramp", 1.0, 10.0), Segment("sine", 2.0, 10.0, amplitude_deg=5.0,
                                                                   frequency_hz=1.0)))
    sc = Scenario(kind="hover", duration_s=3.0, reference=ref)
    spy = _Spy(offsets)
    sim.simulate(Params(), spy, sc)
    assert len(spy.seen) == 300
    for t, r in spy.seen[::7]:
        tt = t + np.asarray(offsets) if offsets else np.array([t])
        want = np.degrees(ref.angle_rad(tt))
        got = np.degrees(r[..., 1])
        np.testing.assert_allclose(np.atleast_1d(got), want, atol=1e-9)
        assert r.shape == ((len(offsets), 4) if offsets else (4,))


def test_reference_file_round_trips_and_reruns(tmp_path, capsys):
    f = tmp_path / "sc.toml"
    f.write_text('[scenario]\nkind = "hover"\nduration_s = 2\n[scenario.reference]\n'
                 '[[scenario.reference.segments]]\nkind = "ramp"\nduration_s = 1\nangle_deg = 12\n'
                 '[[scenario.reference.segments]]\nkind = "sine"\nduration_s = 1\nangle_deg = 12\n'
                 'amplitude_deg = 3\nfrequency_hz = 0.5\n')
    assert main(["simulate", "--controller", "mpc-pid", "--scenario-file", str(f), "--out", str(tmp_path / "a"),
                 "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    stem = tmp_path / "a" / "mpc-pid_hover_roll_seed0"
    assert main(["simulate", "--controller", "mpc-pid", "--scenario-file", f"{stem}.scenario.toml", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["rmse_deg"] == first["rmse_deg"]
    sc = Scenario(reference=Reference(t_s=(0.0, 1.0), angle_deg=(0.0, 5.0)))
    back = Scenario.from_dict(tomllib.loads(scenario_to_toml(sc))["scenario"])
    assert back == sc


@pytest.mark.parametrize("body, words", [
    ('t_s = [0.0, 1.0, 1.0]\nangle_deg = [0, 1, 2]', "increase strictly"),
    ('t_s = [0.0, 1.0]\nangle_deg = [0, 100]', "angle_deg[1] = 100.0 deg is out of range"),
    ('t_s = [0.0, 1.0]\nangle_deg = [0]', "same length"),
    ('t_s = [0.0, nan]\nangle_deg = [0, 1]', "finite"),
    ('segments = [{kind = "jump", duration_s = 1}]', "unknown reference segment kind"),
    ('segments = [{kind = "sine", duration_s = 1, angle_deg = 50, amplitude_deg = 40}]', "beyond"),
    ('segments = [{kind = "hold", duration_s = -1}]', "duration_s = -1 s is out of range"),
    ('segments = [{kind = "hold", duration_s = 1, angle = 3}]', "unknown reference segment key"),
    ('speed = 3', "unknown scenario reference key"),
    ('', "either segments or samples"),
])
def test_bad_reference_files_are_refused_in_one_line(tmp_path, capsys, body, words):
    f = tmp_path / "s.toml"
    f.write_text(f'[scenario]\nkind = "hover"\n[scenario.reference]\n{body}\n')
    assert main(["simulate", "--scenario-file", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "\n" not in err and "Traceback" not in err


def test_bad_scenario_fields_are_config_errors():
    with pytest.raises(ConfigError, match="tracking_profile"):
        Scenario(kind="tracking", tracking_profile="zigzag")
    with pytest.raises(ConfigError, match="initial_attitude_sd_deg"):
        Scenario(initial_attitude_sd_deg=-1.0)


def test_the_readme_reference_example_loads():
    """README's scenario-file example is a valid file (the docs cannot drift from the format)."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    block = re.search(r"```toml\n(.*?)```", text, re.S).group(1)
    sc = Scenario.from_dict(tomllib.loads(block)["scenario"])
    np.testing.assert_allclose(np.degrees(sc.reference_at(np.array([0.5, 1.0, 1.5]))[:, 1]),
                               [5.0, 10.0, 10.0 + 5.0 * math.sin(2 * math.pi * 0.5 * 0.5)], atol=1e-9)
