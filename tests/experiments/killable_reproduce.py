"""`reproduce`'s real entry point (signals, store lock, worker pool) with the studies replaced by sleeping toy
trials: a fast stand-in to kill. Usage: python killable_reproduce.py N SLEEP_S REPRODUCE-ARGS..."""

from __future__ import annotations

import sys
import time
from types import SimpleNamespace

from repro_toy import toy_trials

from sphere_mpc.experiments import pipeline
from sphere_mpc.experiments.cli import main
from sphere_mpc.experiments.runner import RunStats, TrialStore, run_trials


def _toy_pipeline(out, cfg, params, executor, progress=True, command=None):
    t0, stats = time.monotonic(), RunStats()
    run_trials(toy_trials(int(sys.argv[1]), float(sys.argv[2])), TrialStore(out), executor, progress=False,
               stats=stats)
    return SimpleNamespace(out=out, wall_s=time.monotonic() - t0, stats=stats)


if __name__ == "__main__":
    pipeline.run_pipeline = _toy_pipeline
    sys.exit(main(sys.argv[3:]))
