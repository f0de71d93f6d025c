"""A toy trial function for the engine's tests (the shipped studies use the real simulator)."""

from __future__ import annotations

import sys
import time

import numpy as np

from sphere_mpc.experiments.runner import Trial

TOY_FN = "repro_toy:toy_trial"


def toy_trial(trial: Trial) -> dict:
    """A seeded 'tracking error' whose value depends on the whole configuration."""
    sc = dict(trial.scenario)
    if sc.get("sleep_s"):
        time.sleep(float(sc["sleep_s"]))
    if sc.get("fail"):
        raise RuntimeError("toy failure")
    rng = np.random.default_rng(trial.seed)
    gain = float(trial.switches.get("gain", 1.0))
    e = rng.normal(0.0, 1.0, 200) * gain + float(sc.get("bias", 0.0))
    out = {"rmse_deg": float(np.sqrt(np.mean(e**2))), "max_error_deg": float(np.max(np.abs(e))),
           "seed": trial.seed}
    if trial.series:
        out["series"] = {"t_s": list(np.arange(5) * 0.1), "e": [float(x) for x in e[:5]]}
    return out


def toy_trials(n: int, sleep_s: float = 0.0, study: str = "toy") -> list[Trial]:
    return [Trial(study=study, label=f"row{i % 3}", params_name="toy", params={"a": 1.0, "b": [1, 2]},
                  controller=("pid", "mpc-pid")[i % 2], switches={"gain": 1.0 + 0.1 * (i % 3)},
                  scenario={"sleep_s": sleep_s, "bias": 0.5}, seed=1000 + i, fn=TOY_FN) for i in range(n)]


def main() -> None:  # used by the kill/resume test: python -m repro_toy OUT N SLEEP WORKERS
    import json
    from pathlib import Path

    from sphere_mpc.experiments.runner import RunStats, TrialStore, make_executor, run_trials

    out, n, sleep_s, workers = Path(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
    stats = RunStats()
    with make_executor(workers) as ex:
        res = run_trials(toy_trials(n, sleep_s), TrialStore(out), ex, progress=False, stats=stats)
    print(json.dumps({"computed": stats.computed, "loaded": stats.loaded, "n": len(res)}))


if __name__ == "__main__":
    main()
