"""``sphere-mpc reproduce``: arguments and entry point (wired into ``sphere_mpc.cli`` by the main CLI).

Exit status: 0 done; 2 bad input (``--trials 0``, an unwritable output folder, a malformed parameter file,
an unreachable scheduler), one line on stderr and nothing touched; 1 a trial failed (finished trials stay
stored; rerun to resume); 130 interrupted by Ctrl-C, 143 by SIGTERM, 129 by SIGHUP (the trials in flight are
stopped, finished trials stay stored; rerun to resume). Another run on the same ``--out`` is refused (exit 2).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..atomic import ensure_output_dir, remove_stale_temp_files
from ..errors import ConfigError, SphereMpcError
from ..lifecycle import FolderBusyError, FolderLock, exit_status, interrupted_by, terminate_as_interrupt

PROG = "sphere-mpc reproduce"


def add_reproduce_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out", required=True, type=Path, help="output folder (report, figures, tables, trials)"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="fewer trials and shorter flights, the same studies (about 1-2 minutes)",
    )
    parser.add_argument(
        "--trials",
        type=int,
        default=None,
        help="seeded trials per Table IV row and controller and per ARPI controller "
        "(default 20 and 50; --quick 4 and 10)",
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="local worker processes (default: one per core)"
    )
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="run the trials on this Dask distributed scheduler instead",
    )
    parser.add_argument(
        "--params",
        default=None,
        metavar="NAME|FILE",
        help="parameter set (paper-corrected, paper-table2) or TOML file (default paper-corrected)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def _fail(msg: str, status: int = 2) -> int:
    print(f"{PROG}: error: {msg}", file=sys.stderr)
    return status


def run_reproduce(args: argparse.Namespace) -> int:
    from ..params import load_params
    from .runner import SchedulerError, TrialError, make_executor
    from .studies import make_config

    trials = getattr(args, "trials", None)
    workers = getattr(args, "workers", None)
    if trials is not None and trials < 1:
        return _fail(f"--trials must be >= 1, got {trials}")
    if workers is not None and workers < 1:
        return _fail(f"--workers must be >= 1, got {workers}")
    if workers is not None and args.scheduler:
        return _fail("give either --workers or --scheduler, not both")
    out = Path(args.out)
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            load_params(args.params)  # validate before touching anything
        executor = make_executor(workers, args.scheduler)  # an unreachable scheduler must not leave --out behind
    except (ConfigError, SchedulerError) as exc:
        return _fail(str(exc))
    try:
        ensure_output_dir(out)
    except ConfigError as exc:
        executor.close()
        return _fail(str(exc))
    for w in getattr(executor, "warnings", []):
        print(f"{PROG}: warning: {w}", file=sys.stderr)
    cfg = make_config(bool(args.quick), trials)
    command = {
        "out": str(out),
        "quick": bool(args.quick),
        "trials": trials,
        "workers": workers,
        "scheduler": args.scheduler,
        "params": args.params,
    }
    from .pipeline import run_pipeline

    try:
        with terminate_as_interrupt(), executor, FolderLock(out, "output folder"):
            # Holding the lock, no other run writes here: temporary files are a killed run's leftovers.
            remove_stale_temp_files(out)
            outcome = run_pipeline(
                out,
                cfg,
                args.params,
                executor,
                progress=not getattr(args, "no_progress", False),
                command=command,
            )
    except KeyboardInterrupt:
        return _fail(f"interrupted ({interrupted_by()}); finished trials are stored under {out / 'trials'}: "
                     "rerun to resume", exit_status())
    except FolderBusyError as exc:
        return _fail(str(exc))
    except TrialError as exc:
        return _fail(f"{exc} (finished trials are stored; rerun to resume)", 1)
    except SphereMpcError as exc:
        return _fail(str(exc), 1)
    except OSError as exc:
        return _fail(f"cannot write the report under '{out}': {exc}", 2)
    s = outcome.stats
    print(
        f"report: {outcome.out / 'report.html'} ({outcome.wall_s:.1f} s; {s.computed} trials computed, "
        f"{s.loaded} loaded)"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """Standalone entry (``python -m sphere_mpc.experiments.cli``); the package CLI wires the same."""
    parser = argparse.ArgumentParser(prog=PROG, description="Reproduce the paper's simulation study.")
    add_reproduce_arguments(parser)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed one usage line and the error
        return int(exc.code or 0)
    return run_reproduce(args)


if __name__ == "__main__":
    sys.exit(main())
