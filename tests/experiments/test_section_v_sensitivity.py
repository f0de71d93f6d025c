"""Fig. 17's sensitivity study: the gravel relief travels in the trial (its key, the worker's MuJoCo heightfield),
the thrust share moves the cage as Newton says (a skid against Coulomb friction and drag, integrated apart from
the simulator), the default cell is Fig. 17's run, and the outputs' structure on a tiny grid."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sphere_mpc.experiments.runner import InlineExecutor, Trial, TrialStore, run_trials
from sphere_mpc.experiments.studies import Context, StudyConfig, make_config
from sphere_mpc.experiments.studies.section_v_sensitivity import (
    BUMP_HEIGHTS_M,
    THRUST_FRACTIONS,
    Cell,
    SensitivityStudy,
    flips_text,
)
from sphere_mpc.experiments.studies.section_v_surfaces import SurfacesStudy
from sphere_mpc.experiments.trials import trial_params
from sphere_mpc.params import load_params

mujoco = pytest.importorskip("mujoco")

TINY = StudyConfig(quick=True, claim_seeds=3)
TUNED = {"pid": {"angle_gains": [[7000.0, 5.0, 12000.0], [1500.0, 2.0, 100.0], [3000.0, 1.0, 100.0]]}}


def _ctx(cfg: StudyConfig = TINY) -> tuple[Context, object]:
    p = load_params(None)
    return Context(cfg=cfg, sets=[p], available={"pid", "mpc-pid"}, tuned={p.name: TUNED}), p


def _run(trials: list[Trial], tmp_path) -> list[dict]:
    return run_trials(trials, TrialStore(tmp_path), InlineExecutor(), progress=False)


def test_the_bump_height_reaches_the_workers_heightfield_and_the_trial_key():
    from sphere_mpc.model.plant import pack_params
    from sphere_mpc.sim.backends import make_plant_backend

    ctx, p = _ctx()
    cells = [Cell("gravel", 0.0, 0.8), Cell("gravel", 0.005, 0.8), Cell("gravel", 0.02, 0.7)]
    trials = SensitivityStudy(ctx, p, cells).trials()
    first = {c: next(t for t in trials if t.label.startswith(c.label + "|")) for c in cells}
    assert len({t.key for t in first.values()}) == len(cells)
    for c, t in first.items():
        back = Trial(**json.loads(json.dumps(t.config())))  # what a Dask worker receives
        assert back.key == t.key
        assert t.scenario["thrust_fraction"] == c.thrust_fraction
        # the worker's parameter set and the MuJoCo model compiled from it: the heightfield's top is the bump
        params = trial_params(back)
        backend = make_plant_backend(back.plant, params, back.scene)
        backend.bind(pack_params(params))
        m = backend.model
        hid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_HFIELD, "gravel")
        top_m = float(m.hfield_size[hid][2]) * float(np.max(m.hfield_data))
        assert top_m == pytest.approx(max(c.bump_m, 1e-6), rel=1e-3)  # 0: scenes.py's 1 µm floor
    same_but_bump = Trial(**{**first[cells[1]].config(), "params": first[cells[0]].params})
    assert same_but_bump.key != first[cells[1]].key  # the bump alone changes the key


def _skid_distance_m(p, thrust_fraction: float, tilt_deg: float, mu: float, t_s: float, v0_m_s: float = 0.0
                     ) -> float:
    """Distance a cage held at ``tilt_deg`` slides in ``t_s`` from ``v0_m_s``: m dv/dt = f m g tan(tilt)
    - mu (1 - f) m g - b v - c v^2 (tilt-compensated thrust: it carries f m g vertically, the floor the rest;
    linear and quadratic drag), integrated by scipy; 0 from rest when the push does not beat static friction."""
    from scipy.integrate import solve_ivp

    v = p.vehicle
    m, g = v.mass_kg, v.gravity_m_s2
    push = thrust_fraction * m * g * math.tan(math.radians(tilt_deg)) - mu * (1 - thrust_fraction) * m * g
    if push <= 0 and v0_m_s == 0:
        return 0.0
    sol = solve_ivp(lambda t, y: [y[1], (push - v.drag_linear_n_s_m * y[1] - v.drag_quadratic_n_s2_m2 * y[1] ** 2) / m],
                    (0.0, t_s), [0.0, v0_m_s], rtol=1e-9, atol=1e-12)
    return float(sol.y[0, -1])


def test_the_thrust_share_moves_the_cage_as_coulomb_and_drag_say(tmp_path):
    """Hardwood, MPC-PID at its 10° target: at thrust 0.6 the push (0.106 m g) is below static friction
    (0.3 x 0.4 m g = 0.12 m g): the cage stays (the tilt itself rolls the centre a few cm); at 0.9 it skids, and
    from 1 s (the attitude settled; the tilting itself rolled the cage into motion) to the end it covers what the
    force balance at the tilt it held gives from the speed it had at 1 s."""
    ctx, p = _ctx()
    study = SensitivityStudy(ctx, p, [Cell("hardwood", None, 0.6), Cell("hardwood", None, 0.9)])
    study.specs = [s for s in study.specs if s.label == "MPC-PID"]
    study.seeds = study.seeds[:1]
    stuck, skid = _run(study.trials(), tmp_path)
    mu = p.contact.hardwood_friction
    assert _skid_distance_m(p, 0.6, 10.0, mu, 3.5) == 0.0
    assert stuck["ground_distance_m"] < 0.2
    ser = {k: np.array(v, dtype=float) for k, v in skid["series"].items()}
    t, after = ser["t_s"], ser["t_s"] >= 1.0
    tilt_deg = float(np.mean(ser["angle_deg"][after]))  # the attitude held (10° +- the loop's error)
    assert tilt_deg == pytest.approx(10.0, abs=0.5)
    path = np.cumsum(np.hypot(np.diff(ser["x_m"]), np.diff(ser["y_m"])))
    i0 = int(np.argmax(after))
    v0 = (path[i0] - path[i0 - 2]) / (t[i0 + 1] - t[i0 - 1])  # central difference at t[i0]
    travelled = path[-1] - path[i0 - 1]
    expected = _skid_distance_m(p, 0.9, tilt_deg, mu, t[-1] - t[i0], v0)
    assert travelled == pytest.approx(expected, rel=0.02)


def test_the_default_cell_is_fig17s_gravel_run(tmp_path):
    """An explicit thrust fraction 0.8 and the parameter set's own bump: the same physics as Fig. 17's gravel case
    (other key, same numbers)."""
    ctx, p = _ctx()
    sens = SensitivityStudy(ctx, p, [Cell("gravel", p.contact.gravel_bump_height_m, 0.8)])
    fig17 = SurfacesStudy(ctx, p)
    a = next(t for t in sens.trials() if t.controller == "mpc-pid")
    b = next(t for t in fig17.trials() if t.scene == "gravel" and t.controller == "mpc-pid" and t.seed == a.seed)
    assert a.key != b.key
    ra, rb = _run([a, b], tmp_path)
    assert ra["series"] == rb["series"] and ra["contact_fraction"] == rb["contact_fraction"]


def test_grids_and_outputs_on_a_tiny_grid(tmp_path):
    ctx, p = _ctx()
    quick = SensitivityStudy(ctx, p)  # the quick grid: a cross through the defaults on gravel, two controllers
    assert [s.label for s in quick.specs] == ["PID", "MPC-PID"] and len(quick.seeds) == 2
    gravel = [c for c in quick.cells if c.surface == "gravel"]
    assert {c.thrust_fraction for c in gravel if c.bump_m != p.contact.gravel_bump_height_m} == {0.8}
    full_ctx, _ = _ctx(make_config(False))
    full = SensitivityStudy(full_ctx, p)
    assert len(full.cells) == len(BUMP_HEIGHTS_M) * len(THRUST_FRACTIONS) + 2 * len(THRUST_FRACTIONS)
    assert len(full.trials()) == len(full.cells) * 3 * len(full.seeds) and full.duration_s == 6.0

    cells = [Cell("gravel", 0.0, 0.8), Cell("gravel", 0.01, 0.8), Cell("lawn", None, 0.8)]
    study = SensitivityStudy(ctx, p, cells)
    study.seeds = study.seeds[:1]
    trials = study.trials()
    assert len(trials) == len(cells) * 2 and all(t.plant == "mujoco" for t in trials)
    sec = study.summary(_run(trials, tmp_path))
    tables = {t.name: t for t in sec.tables}
    assert set(tables) == {"fig17_sensitivity", "fig17_sensitivity_run_length"}
    rows = tables["fig17_sensitivity"].rows
    assert [(r["surface"], r["controller"]) for r in rows] == [(c.surface, s) for c in cells
                                                               for s in ("PID", "MPC-PID")]
    assert math.isnan(rows[-1]["bump_cm"]) and rows[2]["bump_cm"] == 1.0
    ends = tables["fig17_sensitivity_run_length"].rows  # the default cells only: gravel 1 cm and lawn, at 0.8
    assert [r["cell"] for r in ends] == ["gravel 1 cm, thrust 0.8"] * 2 + ["lawn, thrust 0.8"] * 2
    assert list(ends[0])[-1] == "good to 4 s" and all(r["good to 4 s"] == x["good"]
                                                    for r, x in zip(ends, rows[2:], strict=True))
    assert [f.name for f in sec.figures] == ["fig17_sensitivity"] and sec.figures[0].png[:4] == b"\x89PNG"
    assert any(par.startswith("MPC-PID (good = every seed good): on gravel at thrust 0.8, by bump height")
               for par in sec.paragraphs)
    assert study.claims(p.name) == []  # informative: no claim rows


def test_flips_text_names_where_the_verdict_holds():
    assert flips_text([0.0, 0.5, 1.0], [True, False, False], "{:g} cm") == "good at 0 cm; not at 0.5 cm, 1 cm"
    assert flips_text([0.6, 0.9], [True, True], "{:g}") == "good at every value (0.6, 0.9)"
    assert flips_text([0.6, 0.9], [False, False], "{:g}") == "good at none (0.6, 0.9)"
