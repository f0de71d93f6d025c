import math
import warnings

import pytest

from sphere_mpc.errors import ConfigError, PhysicsWarning
from sphere_mpc.params import (
    GRAVITY_M_S2,
    NAMED_SETS,
    Params,
    inertia_triangle_violation,
    load_params,
    load_params_reporting_warnings,
    params_to_toml,
)


def test_named_sets_carry_table_ii():
    for name in NAMED_SETS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PhysicsWarning)
            p = load_params(name)
        v = p.vehicle
        assert (v.mass_kg, v.arm_length_m, v.thrust_coeff_n_s2, v.drag_torque_coeff_nm_s2) == (
            1.277, 0.110, 1.5784e-6, 1.4280e-8)
        assert v.rotor_thrust_max_n == 9.5
        assert v.inertia_kg_m2[1:] == (2.203e-2, 4.227e-2)


def test_table2_inertia_is_flagged_corrected_is_not():
    with pytest.warns(PhysicsWarning, match="triangle"):
        p = load_params("paper-table2")
    assert p.vehicle.inertia_kg_m2[0] == 8.810e-2
    assert inertia_triangle_violation(p.vehicle.inertia_kg_m2) is not None
    with warnings.catch_warnings():
        warnings.simplefilter("error", PhysicsWarning)
        q = load_params()  # default: corrected, no warning
    assert q.name == "paper-corrected"
    jx, jy, jz = q.vehicle.inertia_kg_m2
    assert jx == jy and jx <= jy + jz and jz <= jx + jy


def test_commands_report_each_physics_warning_as_one_line():
    import io

    buf = io.StringIO()
    with warnings.catch_warnings():
        warnings.simplefilter("error", PhysicsWarning)  # none may escape as a Python warning
        p = load_params_reporting_warnings("paper-table2", stream=buf)
        q = load_params_reporting_warnings(None, stream=buf)
    assert p.name == "paper-table2" and q.name == "paper-corrected"
    lines = buf.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: ") and "triangle" in lines[0]


def test_table3_gains_are_scaled_by_1000():
    p = Params()
    assert p.pid.angle_gains[0].kp == pytest.approx(3.5)
    assert p.pid.rate_gains[1].ki == pytest.approx(0.010)
    assert p.pid.mpc_rate_gains[2].kd == pytest.approx(0.1)


def test_hover_quantities():
    v = Params().vehicle
    assert v.hover_thrust_n == pytest.approx(1.277 * GRAVITY_M_S2)
    assert 4 * v.thrust_coeff_n_s2 * v.hover_rotor_speed_rad_s ** 2 == pytest.approx(v.hover_thrust_n)
    assert v.thrust_coeff_n_s2 * v.rotor_speed_max_rad_s ** 2 == pytest.approx(9.5)


def test_toml_round_trip(tmp_path):
    p = load_params()
    f = tmp_path / "p.toml"
    f.write_text(params_to_toml(p))
    q = load_params(f)
    assert q == p


def test_override_on_base(tmp_path):
    f = tmp_path / "o.toml"
    f.write_text('base = "paper-table2"\n[vehicle]\nmass_kg = 1.5\n'
                 '[pid]\nangle_gains = [[1000, 0, 0], [1, 2, 3], [4, 5, 6]]\n')
    with pytest.warns(PhysicsWarning):
        p = load_params(f)
    assert p.vehicle.mass_kg == 1.5 and p.vehicle.inertia_kg_m2[0] == 8.810e-2
    assert p.pid.angle_gains[0].kp == pytest.approx(1.0)


@pytest.mark.parametrize("text, match", [
    ('mass_kg = "heavy"\n[[[\n', "malformed TOML"),
    ("[vehicle]\nmass_kg = -1\n", "mass_kg"),
    ('[vehicle]\nmass_kg = "heavy"\n', "number"),
    ("[vehicle]\nmasss_kg = 1\n", "unknown parameter 'vehicle.masss_kg'"),
    ("[vehicle]\nrotor_thrust_max_n = 2.0\n", "cannot lift"),
    ("[battery]\nsoc_initial = 1.5\n", "soc_initial"),
    ("[timing]\nimu_rate_hz = 0\n", "imu_rate_hz"),
    ('base = "nope"\n', "unknown base"),
    ("[vehicle]\ninertia_kg_m2 = [1, 2]\n", "3 entries"),
])
def test_bad_files_raise_one_line_config_errors(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match) as exc:
        load_params(f)
    assert "\n" not in str(exc.value)


def test_missing_file():
    with pytest.raises(ConfigError, match="does not exist"):
        load_params("/nonexistent/params.toml")


def test_triangle_inequality_checker_against_definition():
    assert inertia_triangle_violation((1.0, 1.0, 1.0)) is None
    assert inertia_triangle_violation((2.0, 1.0, 1.0)) is None  # flat plate limit: J_x = J_y + J_z
    assert "J_z" in inertia_triangle_violation((1.0, 1.0, 2.0 + 1e-6))
    assert math.isclose(8.810e-2 - (2.203e-2 + 4.227e-2), 0.0238, rel_tol=1e-9)


def test_pid_tuned_set_changes_only_the_pid_gains_and_settles_faster():
    from dataclasses import replace as dc_replace

    from sphere_mpc.control import make_controller
    from sphere_mpc.sim import Scenario, simulate

    tuned, base = load_params("pid-tuned"), load_params()
    assert tuned.name == "pid-tuned"
    assert dc_replace(tuned, name=base.name, pid=base.pid) == base
    assert tuned.pid.angle_gains != base.pid.angle_gains and tuned.pid.mpc_rate_gains == base.pid.mpc_rate_gains
    sc = Scenario(kind="step", axis="pitch", duration_s=4.0)
    m_tuned = simulate(tuned, make_controller("pid", tuned), sc).metrics()
    m_base = simulate(base, make_controller("pid", base), sc).metrics()
    assert m_tuned["settling_time_s"] is not None
    assert m_base["settling_time_s"] is None or m_tuned["settling_time_s"] < m_base["settling_time_s"]
    assert m_tuned["rmse_deg"] < m_base["rmse_deg"]
