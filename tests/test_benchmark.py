"""``sphere-mpc bench``'s contact-backend figures: the JSON contract and that each timed run flew what its key says
(no timing assertions: speed lives in the bench)."""

import pytest


@pytest.mark.slow
def test_bench_quick_reports_the_contact_backend_beside_the_rigid_one():
    from sphere_mpc.benchmark import run_bench

    res = run_bench(quick=True)
    for key in ("sim_pid_rtf", "sim_mpc_pid_rtf", "sim_mujoco_pid_rtf_flat", "sim_mujoco_pid_rtf_gravel",
                "sim_mujoco_mpc_pid_rtf_flat", "sim_mujoco_pid_rtf_air"):
        assert res[key] > 0, key
    # the ratios are within one run: each contact figure over the same controller's rigid figure
    assert res["sim_mujoco_pid_ratio_to_rigid"] == pytest.approx(res["sim_mujoco_pid_rtf_flat"] / res["sim_pid_rtf"])
    assert res["sim_mujoco_mpc_pid_ratio_to_rigid"] == pytest.approx(
        res["sim_mujoco_mpc_pid_rtf_flat"] / res["sim_mpc_pid_rtf"])
    assert res["sim_mujoco_pid_gravel_ratio_to_rigid"] == pytest.approx(
        res["sim_mujoco_pid_rtf_gravel"] / res["sim_pid_rtf"])
    # the ground rolls did roll on the floor; the tracking flight in air touched nothing
    for key in ("sim_mujoco_pid_rtf_flat", "sim_mujoco_pid_rtf_gravel", "sim_mujoco_mpc_pid_rtf_flat"):
        assert res[f"{key}_contact_fraction"] > 0.9, key
    assert res["sim_mujoco_pid_rtf_air_contact_fraction"] == 0.0
