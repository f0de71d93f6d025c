"""One controller registry: a new controller is one module plus one ``register`` line, and every command, the
conformance test and the simulator pick it up."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import toy_controller

import sphere_mpc.control
from sphere_mpc import cli
from sphere_mpc.control import CommandMode, Controller, make_controller, registry
from sphere_mpc.errors import ConfigError, ControllerError
from sphere_mpc.params import Params
from sphere_mpc.sim import Scenario, StopReason, simulate

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


@pytest.fixture
def toy():
    entry = toy_controller.register()
    try:
        yield entry
    finally:
        registry.unregister(toy_controller.NAME)


def test_the_conformance_test_covers_a_newly_registered_controller():
    """Run the unchanged conformance and poisoning tests with the toy controller registered (a pytest plugin, in a
    subprocess so the registration does not leak into this session): its cases for the toy are collected and pass."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, "-m", "pytest", "-p", "toy_plugin", "-p", "no:cacheprovider", "-q", "-rA",
                        "-m", "not slow", "-k", toy_controller.NAME, str(HERE / "test_contract.py"),
                        str(HERE / "test_poison.py")],
                       capture_output=True, text=True, timeout=300, cwd=ROOT, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    passed = {line.split()[1] for line in r.stdout.splitlines() if line.startswith("PASSED ")}
    name = toy_controller.NAME
    assert passed == {f"tests/control/test_contract.py::{t}[{name}]" for t in
                      ("test_contract", "test_bad_measurement_is_rejected_and_logged",
                       "test_switches_are_applied_or_refused", "test_preview_contract")} | {
        f"tests/control/test_poison.py::{t}[{name}]" for t in
        ("test_no_call_sequence_poisons_the_controller", "test_refused_delay_leaves_the_delay_in_force",
         "test_largest_delay_is_accepted_and_more_refused")} | {
        f"tests/control/test_poison.py::test_non_finite_cycle_time_is_refused_and_forgotten[{t}-{name}]"
        for t in ("nan", "inf", "-inf")}


def test_a_registered_controller_flies_in_simulate_and_every_command_offers_it(toy):
    # CONTROLLERS (the public name) is read from the registry on each access
    assert toy_controller.NAME in sphere_mpc.control.CONTROLLERS
    assert toy_controller.NAME in registry.names(CommandMode.RATES)
    params = Params()
    c = make_controller(toy_controller.NAME, params)
    assert isinstance(c, Controller)
    res = simulate(params, c, Scenario(kind="step", axis="roll", angle_deg=10.0, duration_s=2.0))
    assert res.stop_reason is StopReason.COMPLETED and res.controller_name == toy_controller.NAME
    roll_deg = np.degrees(res.euler_rad[:, 0])
    t = res.t_s
    t_step = float(Scenario(kind="step").step_schedule()[0][0])
    # roll' ~ K (ref - roll) (the 200 Hz rate loop is much faster): a first-order step with time constant 1/K;
    # the loop's own lags (filter, rate loop, 10 ms outer period) only delay it a little
    tau = 1.0 / toy_controller.GAIN_PER_S
    at_tau = float(np.interp(t_step + tau, t, roll_deg))
    assert 0.45 * 10.0 < at_tau < 0.70 * 10.0  # 1 - 1/e = 63 % without any lag
    assert abs(roll_deg[-1] - 10.0) < 0.3  # after > 5 time constants
    # the commands read the registry when their parsers are built
    args = cli.build_parser().parse_args(["simulate", "--controller", toy_controller.NAME])
    assert args.controller == toy_controller.NAME
    args = cli.build_parser().parse_args(["fly", "--connect", "udp:127.0.0.1:1", "--controller",
                                          toy_controller.NAME])
    assert args.controller == toy_controller.NAME


def test_torque_controllers_cannot_fly_over_the_link():
    assert "mpc" in registry.names() and "mpc" not in registry.names(CommandMode.RATES)
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["fly", "--connect", "udp:127.0.0.1:1", "--controller", "mpc"])


def test_registry_refuses_what_it_cannot_honour(toy):
    with pytest.raises(ConfigError, match="already registered"):
        toy_controller.register()
    with pytest.raises(ConfigError, match="unknown switch"):
        registry.register("other", toy_controller.ToyPAttitude, switches=("warp_drive",), description="x")
    assert "other" not in registry.names()
    with pytest.raises(ConfigError, match="unknown controller 'lqr' \\(known: pid, mpc, mpc-pid, .*toy"):
        make_controller("lqr", Params())
    with pytest.raises(ConfigError, match="controller 'pid' has no switch suppression \\(it accepts: "
                                          "voltage_compensation\\)"):
        make_controller("pid", Params(), suppression=False)
    with pytest.raises(ConfigError, match="unknown controller switch"):
        make_controller("pid", Params(), warp_drive=True)
    # None means "as configured": accepted for any switch, and changes nothing
    assert make_controller("pid", Params(), suppression=None, voltage_compensation=None).voltage_compensation


def test_cli_refuses_a_switch_the_controller_does_not_have(capsys):
    rc = cli.main(["simulate", "--controller", "pid", "--no-suppression", "--duration-s", "0.1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert err == ["sphere-mpc simulate: error: --no-suppression does not apply to controller 'pid' "
                   "(its switches: voltage_compensation)"]


def test_demo_fails_on_a_controller_that_cannot_be_built(tmp_path, monkeypatch, capsys):
    def broken(params, **switches):
        raise ImportError("No module named 'daqp'")

    monkeypatch.setitem(registry._ENTRIES, "mpc", replace(registry.entry("mpc"), factory=broken))
    with pytest.raises(ControllerError, match="controller 'mpc' cannot be built: ImportError"):
        make_controller("mpc", Params())
    rc = cli.main(["demo", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert err == ["sphere-mpc demo: error: controller 'mpc' cannot be built: ImportError: No module named 'daqp'"]
    assert not (tmp_path / "step30_roll.json").exists()


def test_voltage_compensation_is_part_of_the_contract():
    """The simulator reads the switch from the protocol: a controller without it is not a Controller."""

    class NoSwitch:
        name = "x"
        inner_rate_gains = None
        stats = None

        def reset(self): ...
        def set_input_delay(self, delay_s): ...
        def update(self, t_s, measurement, reference): ...

    assert not isinstance(NoSwitch(), Controller)
    for name in ("pid", "mpc-pid"):
        for on in (True, False):
            assert make_controller(name, Params(), voltage_compensation=on).voltage_compensation is on
