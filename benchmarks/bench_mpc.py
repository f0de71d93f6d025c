"""MPC step speed against CVXPY + OSQP and the closed-form floor, plus simulator speed (issue 3).

Prints one JSON object (the same as ``sphere-mpc bench --json``). ``--quick`` for a smoke run.
"""

from __future__ import annotations

import argparse
import json

from sphere_mpc.benchmark import run_bench


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    print(json.dumps(run_bench(quick=args.quick), indent=2))


if __name__ == "__main__":
    main()
