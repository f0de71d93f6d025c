"""The studies package: claims assembled per parameter set in a fixed study order; variant specs flagged by
fields (not by their labels); the paper's numbers the claims quote."""

from __future__ import annotations

from sphere_mpc.experiments.studies import (
    PAPER_TABLE4,
    TABLE4_ROWS,
    Context,
    DelayStudy,
    DisturbanceStudy,
    StepStudy,
    Study,
    StudyConfig,
    VoltageStudy,
    claims_rows,
)
from sphere_mpc.experiments.studies.paper_values import paper_table4_rows_mpc_pid_lower
from sphere_mpc.params import Params


class _Stub(Study):
    def __init__(self, ctx: Context, tag: str) -> None:
        super().__init__(ctx)
        self.tag = tag

    def claims(self, set_name: str) -> list[dict]:
        return [{"claim": f"{self.tag} {i}", "params": set_name, "verdict": "holds"} for i in range(2)]


def test_claims_rows_take_sets_in_order_and_studies_in_the_claims_order():
    ctx = Context(StudyConfig(quick=True), [Params()], {"pid", "mpc-pid"})
    # dicts in another order than the claims table's: table4, step, disturbance, delay, arpi, voltage
    per_set = {
        "a": {n: _Stub(ctx, n) for n in ("voltage", "arpi", "step", "table4", "delay", "disturbance")},
        "b": {n: _Stub(ctx, n) for n in ("step", "table4")},
    }
    per_set["a"]["extra"] = _Stub(ctx, "extra")  # a study the order does not name: its rows come last
    rows = claims_rows(per_set)
    got = [(r["params"], r["claim"]) for r in rows if r["verdict"] != "not testable"]
    want = [("a", f"{n} {i}") for n in ("table4", "step", "disturbance", "delay", "arpi", "voltage", "extra")
            for i in range(2)]
    want += [("b", f"{n} {i}") for n in ("table4", "step") for i in range(2)]
    assert got == want
    untestable = [r for r in rows if r["verdict"] == "not testable"]  # once, on the main set, each with its fix
    assert untestable and all(r["params"] == "a" and r["testable_if"] for r in untestable)


def test_variant_specs_say_by_field_what_they_switch_off():
    """A spec flagged ``ablation`` switches a mechanism of its ``base`` controller off, and only those do."""
    params = Params()
    ctx = Context(StudyConfig(quick=True), [params], {"pid", "mpc-pid"})
    specs = [s for cls in (StepStudy, DisturbanceStudy, VoltageStudy) for s in cls(ctx, params).specs]
    specs += DelayStudy(ctx, params).fig8_specs
    assert len(specs) > 8
    bases = {"PID", "MPC-PID"}
    for s in specs:
        switched_off = any(v is False for v in s.switches.values())
        assert s.ablation == switched_off, s.label
        assert s.color_label in bases | {"PID (tuned)", "MPC-PID, Tm look-ahead 1 step"}, s.label
        if s.base is not None:
            assert s.base in bases and s.kind == {"PID": "pid", "MPC-PID": "mpc-pid"}[s.base], s.label


def test_paper_table4_has_mpc_pid_lower_in_every_row():
    """The paper's Table IV: MPC-PID's mean RMSE below its PID's in all eight conditions (the bold values)."""
    assert set(PAPER_TABLE4) == set(TABLE4_ROWS) and len(TABLE4_ROWS) == 8
    assert paper_table4_rows_mpc_pid_lower() == 8


def test_suppression_study_pairs_seeds_and_reads_the_measures_it_names():
    """Synthetic results with known numbers: the claims compare per-seed pairs of the named measure and the sweep
    ratio is on / off IAE for the same seeds; a failed sweep run is marked as destabilised."""
    from sphere_mpc.experiments.studies.suppression import CASES, SuppressionStudy

    params = Params()
    ctx = Context(StudyConfig(quick=True), [params], {"pid", "mpc-pid", "mpc", "mpc-offset-free"})
    st = SuppressionStudy(ctx, params)
    trials = st.trials()
    results = []
    for t in trials:
        case, label = t.label.split("|")
        on = label == "MPC-PID"
        kind = CASES[case.removeprefix("sweep ")][0]
        offset = 0.05 if label.startswith("Offset-free") else 0.8
        r = {"ok": True, "peak_deviation_deg": 2.0 if on else 3.0, "iae_deg_s": 1.0, "final_error_deg": -offset}
        if case.startswith("sweep"):
            r["iae_deg_s"] = 1.0 if "suppression off" in label else 0.5
            if "Dvalue 4" in label:
                r = {"ok": False}
        results.append(r)
        assert kind in {"pulse", "sustained", "gust", "collision"}
    st.summary(results)
    rows = {r["claim"]: r for r in st.claims("p")}
    pulse = rows["Algorithm 2's suppression reduces the peak error of a torque pulse"]
    assert pulse["verdict"] == "holds"
    # 2 pulse cases x 3 seeds, every pair on minus off = 2 - 3: a zero-width interval at -1
    assert pulse["n"] == 6 and pulse["ci_low"] == pulse["ci_high"] == -1.0
    sustained = [r for c, r in rows.items() if c.startswith("Offset-free MPC removes")]
    assert len(sustained) == 2 and all(r["verdict"] == "holds" for r in sustained)
    ratios = st.numbers["sweep"]
    assert all((v != v) if g == 4.0 else v == 0.5 for (_, g, _), v in ratios.items())
