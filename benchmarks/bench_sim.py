"""Simulator speed: real-time factor of a 10 s closed loop (1 kHz plant, 400 Hz IMU, 200/100 Hz loops).

Prints one JSON object. The reference is real time itself (RTF = simulated / wall seconds); the best of
``--repeats`` runs is reported with the median, so a busy machine shows as spread, not as a lower best.
Target (issue 2): PID >= 500x on one core of the 2-core CI machine.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics

from sphere_mpc.control import make_controller
from sphere_mpc.params import load_params
from sphere_mpc.sim import Scenario, simulate


def measure(controller: str, duration_s: float = 10.0, repeats: int = 5) -> dict:
    params = load_params()
    sc = Scenario(kind="tracking", duration_s=duration_s, seed=0)
    simulate(params, make_controller(controller, params), Scenario(duration_s=0.1))  # JIT / cache warm-up
    walls = [simulate(params, make_controller(controller, params), sc).wall_time_s for _ in range(repeats)]
    return {"controller": controller, "sim_time_s": duration_s, "wall_s_best": min(walls),
            "wall_s_median": statistics.median(walls), "rtf_best": duration_s / min(walls),
            "rtf_median": duration_s / statistics.median(walls)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", nargs="+", default=["pid", "mpc-pid"])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    out = {"machine": {"python": platform.python_version(), "machine": platform.machine(),
                       "processor": platform.processor() or platform.machine()},
           "runs": [measure(c, repeats=args.repeats) for c in args.controllers]}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
