"""Section V on the contact vehicle: the metrics against analytic signals, the verdicts on synthetic paired samples
with a known answer, and the quick section-V studies end to end on the MuJoCo plant (trials as plain data that
name their plant and scene, figures, tables, claim rows, report)."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from sphere_mpc.experiments import stats
from sphere_mpc.experiments.report import Report, claims_section, write_report
from sphere_mpc.experiments.runner import ProcessExecutor, Trial, TrialStore, make_executor, run_trials
from sphere_mpc.experiments.studies import SECTION_V, Context, StudyConfig, claims_rows
from sphere_mpc.experiments.studies.common import paired_claim
from sphere_mpc.experiments.studies.section_v import ground_speed_m_s, onset_s, return_time_s, window_errors
from sphere_mpc.experiments.studies.section_v_delay import about_verdict
from sphere_mpc.params import load_params

pytest.importorskip("mujoco")


# ---- metrics against closed forms ------------------------------------------------------------------------------
def test_return_time_of_an_exponential_decay_is_tau_ln_of_amplitude_over_band():
    dt, tau, amp, t0 = 1e-3, 0.4, 12.0, 2.0
    t = np.arange(0.0, 6.0, dt)
    a = np.where(t < t0, amp, amp * np.exp(-(t - t0) / tau))
    rt, censored = return_time_s(t, a, t0, 0.0, 1.0)
    assert not censored
    assert rt == pytest.approx(tau * math.log(amp / 1.0), abs=dt)  # 0.994 s


def test_return_time_counts_the_last_exit_and_censors_a_run_that_ends_outside():
    t = np.linspace(0.0, 4.0, 4001)
    a = np.where((t > 2.5) & (t < 2.7), 3.0, 0.0)  # back inside at once, out again 0.5-0.7 s later, then in
    assert return_time_s(t, a, 2.0)[0] == pytest.approx(0.7, abs=2e-3)
    rt, censored = return_time_s(t, np.full_like(t, 5.0), 1.0)  # never returns: the rest of the run, a bound
    assert censored and rt == pytest.approx(3.0)
    assert return_time_s(t, np.zeros_like(t), 1.0) == (0.0, False)
    a_nan = np.where(t > 3.9, np.nan, 0.0)  # a run that ends non-finite did not return
    assert return_time_s(t, a_nan, 1.0)[1]


def test_onset_of_a_delayed_ramp():
    # level until 0.5 s + delay 0.08 s, then a ramp of 12 deg over 0.6 s: 10 % of the way after 0.08 + 0.06 s
    t = np.arange(0.0, 2.0, 1e-3)
    a = np.clip((t - 0.58) / 0.6, 0.0, 1.0) * 12.0
    assert onset_s(t, a, 0.5, 12.0, 0.1) == pytest.approx(0.14, abs=2e-3)
    assert math.isnan(onset_s(t, np.zeros_like(t), 0.5, 12.0))


def test_window_errors_of_a_sine_and_speed_on_a_circle():
    t = np.linspace(0.0, 10.0, 100_001)
    ser = {"t_s": t, "angle_deg": 3.0 * np.sin(2 * np.pi * t) + 1.0, "ref_deg": np.zeros_like(t)}
    w = window_errors(ser, 2.0, 8.0)  # whole periods: mean 1, RMS sqrt(1 + 9/2), peak 4
    assert w["mean_deg"] == pytest.approx(1.0, abs=1e-3)
    assert w["rms_deg"] == pytest.approx(math.sqrt(1.0 + 4.5), abs=1e-3)
    assert w["max_abs_deg"] == pytest.approx(4.0, abs=1e-6)
    r, omega = 2.0, 0.7  # 1.4 m/s around a circle: the path's length over time, not the chord
    ser.update(x_m=r * np.cos(omega * t), y_m=r * np.sin(omega * t))
    assert ground_speed_m_s(ser, 1.0) == pytest.approx(r * omega, rel=1e-6)


# ---- verdicts on synthetic paired samples with a known answer ----------------------------------------------------
def test_paired_verdicts_on_synthetic_samples():
    rng = np.random.default_rng(1)
    b = rng.normal(2.0, 0.5, 12)  # shared per-seed spread (common random numbers)
    noise = rng.normal(0.0, 0.02, 12)
    better = paired_claim("c", "Fig. 12", "", "s", a=list(b - 0.5 + noise), b=list(b), a_label="A", b_label="B",
                          unit="°")
    assert better["verdict"] == stats.HOLDS and better["ci_high"] < 0
    same = paired_claim("c", "Fig. 12", "", "s", a=list(b + noise), b=list(b), a_label="A", b_label="B", unit="°")
    assert same["verdict"] == stats.DOES_NOT_HOLD  # within the 2 % resolution of mean(b) ~ 0.04
    worse = paired_claim("c", "Fig. 12", "", "s", a=list(b + 0.3 + noise), b=list(b), a_label="A", b_label="B",
                         unit="°")
    assert worse["verdict"] == stats.DOES_NOT_HOLD and worse["ci_low"] > 0
    two = paired_claim("c", "Fig. 12", "", "s", a=[1.0, 2.0], b=[2.0, 3.0], a_label="A", b_label="B", unit="°")
    assert two["verdict"] == stats.INCONCLUSIVE  # no interval below 3 pairs


def test_about_verdict_reads_about_1p5_s_as_1_to_2_s():
    def iv(lo, hi):
        return stats.Interval((lo + hi) / 2, lo, hi, 5, 0.95)

    assert about_verdict(iv(1.2, 1.8), 1.5, 0.5, 0) == stats.HOLDS
    assert about_verdict(iv(0.6, 0.8), 1.5, 0.5, 0) == stats.DOES_NOT_HOLD
    assert about_verdict(iv(2.2, 2.6), 1.5, 0.5, 3) == stats.DOES_NOT_HOLD  # a lower bound above 2 s: decided
    assert about_verdict(iv(0.6, 0.8), 1.5, 0.5, 3) == stats.INCONCLUSIVE  # censored: only a bound
    assert about_verdict(iv(0.8, 1.6), 1.5, 0.5, 0) == stats.INCONCLUSIVE


# ---- the quick studies end to end on the contact plant -----------------------------------------------------------
TINY = StudyConfig(quick=True, arpi_trials=3, claim_seeds=3, step_s=1.5)


@pytest.fixture(scope="module")
def section_v_run(tmp_path_factory):
    p = load_params(None)
    # a stand-in for the tuned PID (the optimiser is not part of this test): roll angle kp and kd doubled
    tuned = {"pid": {"angle_gains": [[7000.0, 5.0, 12000.0], [1500.0, 2.0, 100.0], [3000.0, 1.0, 100.0]]}}
    ctx = Context(cfg=TINY, sets=[p], available={"pid", "mpc-pid", "mpc", "mpc-offset-free"}, tuned={p.name: tuned})
    studies = {cls.name: cls(ctx, p) for cls in SECTION_V}
    lists = {n: s.trials() for n, s in studies.items()}
    out = tmp_path_factory.mktemp("section_v")
    flat = [t for tl in lists.values() for t in tl]
    with ProcessExecutor(2) as ex:  # workers under the deterministic environment, as in a real run
        results = run_trials(flat, TrialStore(out), ex, progress=False)
    sections, k = [], 0
    for n, s in studies.items():
        sections.append(s.summary(results[k:k + len(lists[n])]))
        k += len(lists[n])
    claims = claims_rows({p.name: studies})
    write_report(Report("t", [], [claims_section(claims), *sections], {}), out)
    return out, lists, flat, results, claims


def test_contact_trials_give_identical_results_on_dask(section_v_run, tmp_path, dask_cluster):
    """A trial names its plant and scene; a Dask worker builds the MuJoCo backend itself and gets the same numbers
    (one trial per study: tracking, pushes, delay, each surface, ARPI, a lost attitude)."""
    _, _, flat, results, _ = section_v_run
    pick, seen = [], set()
    for i, t in enumerate(flat):
        if (t.study, t.scene) not in seen:
            seen.add((t.study, t.scene))
            pick.append(i)
    lost = next(i for i, t in enumerate(flat) if t.study == "contact_torque" and t.controller == "mpc-offset-free")
    pick.append(lost)
    with make_executor(scheduler=dask_cluster.scheduler_address) as ex:
        again = run_trials([flat[i] for i in pick], TrialStore(tmp_path), ex, progress=False)
    assert again == [results[i] for i in pick]


def test_trials_are_plain_data_naming_the_contact_plant_and_scene(section_v_run):
    _, lists, flat, results, _ = section_v_run
    assert all(t.plant == "mujoco" for t in flat)
    scenes = {t.scene for t in flat}
    assert scenes == {"hardwood", "lawn", "gravel"}
    t = flat[0]
    back = Trial(**json.loads(json.dumps(t.config())))  # survives JSON: a Dask worker can rebuild it
    assert back.key == t.key
    assert Trial(**{**t.config(), "scene": "lawn"}).key != t.key  # the scene is part of the trial's identity
    # every run touched its floor (contact) and reported it
    assert all(r["ok"] and r["contact_fraction"] > 0 for r in results)
    hardwood = [r for t, r in zip(flat, results, strict=True) if t.scene == "hardwood" and t.study == "fig12"]
    assert all(r["contact_fraction"] > 0.9 for r in hardwood)  # rolling on a flat floor: in contact throughout


def test_figures_tables_claims_and_report_of_section_v(section_v_run):
    out, _, _, _, claims = section_v_run
    figs = {p.stem for p in (out / "figures").glob("*.png")}
    assert {"fig12_ground_tracking", "fig13_push", "fig14_large_push", "fig15_ground_delay", "fig16_delays",
            "fig17_surfaces", "fig18_ground_arpi", "contact_torque"} <= figs
    rows = json.loads((out / "tables" / "claims.json").read_text())["rows"]
    assert rows == json.loads(json.dumps(claims))
    figs_claimed = {m.group(1) for r in rows for m in [re.search(r"Fig\. (1[2-7])", r["paper ref"])] if m}
    assert figs_claimed == {"12", "13", "14", "15", "16", "17"}
    assert sum(bool(re.search(r"Fig\. 1[2-7]", r["paper ref"])) for r in rows) >= 5
    assert all(r["verdict"] in stats.VERDICTS and r["paper ref"] for r in rows)
    md = (out / "report.md").read_text()
    for n in range(12, 19):
        assert f"Fig. {n}" in md
    surfaces = json.loads((out / "tables" / "fig17_surfaces.json").read_text())["rows"]
    assert [r["surface, target"] for r in surfaces[::3]] == ["lawn 12°", "hardwood 10°", "gravel 15°"]
    assert {r["controller"] for r in surfaces} == {"PID", "PID (tuned)", "MPC-PID"}
    fig15 = [r for r in rows if r["claim"].startswith("Fig. 15: MPC-PID returns to the initial angle about")]
    assert len(fig15) == 1 and fig15[0]["unit"] == "s"


def test_push_turns_the_attitude_by_about_30_deg_and_the_ground_arpi_is_amplitude_over_iae(section_v_run):
    out, _, flat, results, _ = section_v_run
    pushes = json.loads((out / "tables" / "fig13_14_pushes.json").read_text())["rows"]
    large = [r for r in pushes if r["case"].startswith("large") and r["controller"] == "MPC-PID"][0]
    assert 25.0 < large["peak_deviation_deg"] < 36.0  # the calibration the study relies on still holds
    for t, r in zip(flat, results, strict=True):  # ARPI: the step's amplitude over the IAE of the same run
        if t.study == "fig18":
            assert r["arpi"] == pytest.approx(abs(t.scenario["angle_deg"]) / r["iae_deg_s"], rel=1e-9)


def test_the_contact_torque_study_really_skids(section_v_run):
    """Its premise: with the attitude held the cage cannot roll, so it slides: ground speed far above what the
    body's roll rate could roll (R |p|), while the roll error stays small (MPC-PID)."""
    _, _, flat, results, _ = section_v_run
    radius_m = load_params(None).contact.cage_radius_m
    for t, r in zip(flat, results, strict=True):
        if t.study != "contact_torque" or not t.label.endswith("|MPC-PID"):
            continue
        ser = r["series"]
        tt, x, y = np.array(ser["t_s"]), np.array(ser["x_m"]), np.array(ser["y_m"])
        late = tt > tt[-1] - 1.5
        speed = np.sum(np.hypot(np.diff(x[late]), np.diff(y[late]))) / (tt[late][-1] - tt[late][0])
        rolling = radius_m * np.radians(np.mean(np.abs(np.array(ser["rate_deg_s"])[late])))
        assert speed > 0.5 and rolling < 0.1 * speed, (t.label, speed, rolling)
