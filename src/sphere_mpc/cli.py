"""The ``sphere-mpc`` command.

Every error a user can cause (bad flag, bad file, bad value) ends as one line on stderr and exit
status 2; warnings (e.g. an inertia that violates the triangle inequality) are one line each.
"""

from __future__ import annotations

import os

# The MPC's matrices are small: multi-threaded BLAS only adds hand-off cost (10x slower on 2 cores).
# Set before numpy is imported anywhere; the controllers also limit threads with threadpoolctl.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

from . import __version__  # noqa: E402
from .atomic import atomic_write_text, ensure_output_dir  # noqa: E402
from .errors import ConfigError, LinkError, SphereMpcError  # noqa: E402
from .params import load_params_reporting_warnings  # noqa: E402

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the default prints the whole usage block first)."""

    def error(self, message: str):  # noqa: D102
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _json_safe(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    if hasattr(obj, "item"):  # numpy scalar
        return _json_safe(obj.item())
    return obj


def print_json(obj) -> None:
    print(json.dumps(_json_safe(obj), allow_nan=False, sort_keys=False))


def _add_params_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", default=None, metavar="NAME|FILE",
                   help="parameter set: 'paper-corrected' (default), 'paper-table2', or a TOML file")


def add_scenario_arguments(p: argparse.ArgumentParser, *, with_controller: bool = True) -> None:
    """Scenario flags. Defaults are None so that a ``--scenario-file`` value is only overridden by a flag
    the user actually gave; unset fields take :class:`~sphere_mpc.sim.Scenario`'s defaults."""
    from .control import registry
    from .sim import AXES, KINDS

    if with_controller:
        p.add_argument("--controller", default="pid", choices=registry.names(),
                       help="outer controller: " + "; ".join(f"{e.name}: {e.description}"
                                                             for e in map(registry.entry, registry.names())))
    p.add_argument("--scenario", default=None, choices=KINDS,
                   help="default: step; tracking = Table IV's fixed 10-15 deg profile (tracking_profile in a "
                        "--scenario-file: fixed | random-steps)")
    p.add_argument("--axis", default=None, choices=AXES, help="default: roll")
    p.add_argument("--angle-deg", type=float, default=None,
                   help="step size / random-steps tracking amplitude (default 30)")
    p.add_argument("--duration-s", type=float, default=None, help="default 5")
    p.add_argument("--latency-ms", type=float, default=None, help="command latency to the flight controller")
    p.add_argument("--loss", type=float, default=None, help="command packet loss probability in [0, 1)")
    p.add_argument("--seed", type=int, default=None, help="default 0")
    p.add_argument("--speed-m-s", type=float, default=None,
                   help="wall-hit: approach speed (default 2 m/s)")
    p.add_argument("--wall-angle-deg", type=float, default=None,
                   help="wall-hit: approach angle from the wall's normal, about the vertical (default 0: head-on)")
    p.add_argument("--thrust-fraction", type=float, default=None,
                   help="collective thrust as a share of the hover thrust, tilt-compensated, instead of the "
                        "altitude hold (default: ground-roll 0.8, other kinds the altitude hold)")
    p.add_argument("--scenario-file", default=None, metavar="TOML",
                   help="scenario as TOML (any Scenario field: wind, disturbances, mass_scale, ...); flags override")


def add_switch_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-delay-comp", action="store_true", help="MPC: no input-delay compensation")
    p.add_argument("--no-suppression", action="store_true", help="MPC: no disturbance suppression (Alg. 2)")
    p.add_argument("--no-voltage-comp", action="store_true", help="flight controller: no eq. 12 compensation")
    p.add_argument("--relinearize", action="store_true", help="MPC: re-linearise every cycle (Alg. 2 line 5)")
    p.add_argument("--no-preview", action="store_true",
                   help="MPC: hold the current reference over the horizon (default: the reference's preview, "
                        "Alg. 2 line 14)")


#: switch -> (flag, the value the flag sets)
SWITCH_FLAGS = {"delay_compensation": ("--no-delay-comp", False), "suppression": ("--no-suppression", False),
                "voltage_compensation": ("--no-voltage-comp", False), "relinearize": ("--relinearize", True),
                "preview": ("--no-preview", False)}


def switches_from_args(args: argparse.Namespace, params, accepted: tuple[str, ...] | None = None) -> dict:
    """Ablation switches: a flag overrides the params file; absent flags keep the params' values.

    With ``accepted`` (the controller's switches, from the registry) the result holds those only, and a flag of
    a switch the controller does not have is a ConfigError (``--no-suppression`` with the PID changes nothing).
    """
    m = params.mpc
    out = {}
    for name, (flag, value) in SWITCH_FLAGS.items():
        given = bool(getattr(args, flag[2:].replace("-", "_")))
        if accepted is not None and name not in accepted:
            if given:
                raise ConfigError(f"{flag} does not apply to controller '{args.controller}' "
                                  f"(its switches: {', '.join(accepted) or 'none'})")
            continue
        out[name] = value if given else getattr(m, name, True)  # no params field (preview): on
    return out


def scenario_from_args(args: argparse.Namespace):
    from .sim import Scenario

    data: dict = {}
    if getattr(args, "scenario_file", None):
        data = load_scenario_file(args.scenario_file)
    flags = {"kind": args.scenario, "axis": args.axis, "angle_deg": args.angle_deg, "duration_s": args.duration_s,
             "latency_s": None if args.latency_ms is None else args.latency_ms / 1000.0, "loss": args.loss,
             "seed": args.seed, "speed_m_s": getattr(args, "speed_m_s", None),
             "wall_angle_deg": getattr(args, "wall_angle_deg", None),
             "thrust_fraction": getattr(args, "thrust_fraction", None)}
    data.update({k: v for k, v in flags.items() if v is not None})
    kind = data.get("kind", "step")
    for flag, key in (("--speed-m-s", "speed_m_s"), ("--wall-angle-deg", "wall_angle_deg")):
        if flags[key] is not None and kind != "wall-hit":  # (a thrust share with wall-hit: Scenario refuses it)
            raise ConfigError(f"{flag} applies to --scenario wall-hit only, not '{kind}'")
    return Scenario.from_dict(data)


def load_scenario_file(path_str: str) -> dict:
    import tomllib

    path = Path(path_str)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"scenario file '{path}' does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read scenario file '{path}': {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"malformed TOML in '{path}': {exc}") from None
    return data.get("scenario", data)


def cmd_simulate(args: argparse.Namespace) -> int:
    from .control import registry
    from .sim import StopReason, simulate
    from .sim.backends import CONTACT_BACKENDS, make_plant_backend
    from .sim.contact_scenarios import check_start
    from .sim.vehicle import log_divider

    params = load_params_reporting_warnings(args.params)
    entry = registry.entry(args.controller)
    scenario = scenario_from_args(args)
    plant = make_plant_backend(args.plant, params, args.scene)
    log_divider(params, args.log_rate_hz)  # refuse a bad rate before anything is written
    check_start(params, scenario, plant)  # ... and a scene that fails to compile or has no place to start
    switches = switches_from_args(args, params, entry.switches)
    controller = entry.build(params, **switches)
    out = Path(args.out) if args.out else None
    if out is not None:
        ensure_output_dir(out)
    result = simulate(params, controller, scenario, plant=plant, log_rate_hz=args.log_rate_hz)
    metrics = result.metrics()
    metrics["switches"] = switches
    metrics["plant"] = plant.name
    if args.plant in CONTACT_BACKENDS:
        metrics["scene"] = args.scene or "air"
        metrics["contact_fraction"] = result.counters["contact_fraction"]
        metrics["max_contact_force_n"] = result.counters["max_contact_force_n"]
        if scenario.kind == "wall-hit":  # the first touch after free flight: the hit
            metrics["impact_time_s"] = result.counters["impact_time_s"]
            metrics["impact_speed_m_s"] = result.counters["impact_speed_m_s"]
    metrics["log_rate_hz"] = args.log_rate_hz or params.timing.inner_rate_hz
    if result.stop_reason is not StopReason.COMPLETED:
        print(f"warning: the run stopped early: {result.stop_reason} at t={result.t_s[-1]:.3f} s "
              f"(metrics cover the run so far)", file=sys.stderr)
    if out is not None:
        from .experiments.plots import plot_runs
        from .params import params_to_toml
        from .sim.scenarios import scenario_to_toml

        stem = f"{args.controller}_{scenario.kind}_{scenario.axis}_seed{scenario.seed}"
        # what it takes to rerun this exact run: --params FILE --scenario-file FILE with the same controller
        atomic_write_text(out / f"{stem}.params.toml", params_to_toml(params))
        atomic_write_text(out / f"{stem}.scenario.toml", scenario_to_toml(scenario))
        metrics["csv"] = str(result.write_csv(out / f"{stem}.csv"))
        metrics["plot"] = str(plot_runs([result], out / f"{stem}.png"))
        atomic_write_text(out / f"{stem}.json", json.dumps(_json_safe(metrics), indent=2) + "\n")
    if args.json:
        print_json(metrics)
    else:
        _print_summary(metrics)
    return 0


def _print_summary(m: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"{m['controller']} / {m['scenario']} {m['axis']} (seed {m['seed']}, params {m['params']})")
    t.add_column("metric")
    t.add_column("value", justify="right")
    for k, v in m.items():
        if k in ("controller", "scenario", "axis", "seed", "params", "switches"):
            continue
        t.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
    Console(stderr=False).print(t)


def cmd_params(args: argparse.Namespace) -> int:
    from .params import params_to_toml

    params = load_params_reporting_warnings(args.params)
    sys.stdout.write(params_to_toml(params))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """30 deg roll step with every controller that exists; plot and JSON to --out."""
    from .control import registry
    from .experiments.plots import plot_runs
    from .sim import Scenario, simulate

    params = load_params_reporting_warnings(args.params)
    out = Path(args.out)
    ensure_output_dir(out)
    sc = Scenario(kind="step", axis="roll", angle_deg=30.0, duration_s=5.0)
    results = []
    for name in registry.names():  # a controller that cannot be built fails the command: none is dropped
        results.append(simulate(params, registry.make_controller(name, params), sc))
    plot = plot_runs(results, out / "step30_roll.png")
    summary = {r.controller_name: _json_safe(r.metrics()) for r in results}
    atomic_write_text(out / "step30_roll.json", json.dumps(summary, indent=2) + "\n")
    for r in results:
        m = r.metrics()
        print(f"{r.controller_name:8s} rmse {m['rmse_deg']:.2f} deg, overshoot {m['overshoot_deg']:.2f} deg, "
              f"settling {m['settling_time_s']} s, final error {m['final_error_deg']:.3f} deg")
    print(f"plot: {plot}")
    return 0


def _plant_backend_names() -> tuple[str, ...]:
    from .sim.backends import PLANT_BACKENDS

    return tuple(PLANT_BACKENDS)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sphere-mpc", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"sphere-mpc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("simulate", help="one closed-loop simulation; metrics as a table or JSON")
    add_scenario_arguments(p)
    add_switch_arguments(p)
    _add_params_argument(p)
    p.add_argument("--plant", default="rigid", choices=_plant_backend_names(),
                   help="plant backend: the compiled rigid body (default), the same called by address "
                        "(rigid-native), an independent solve_ivp rigid body (scipy, ~100x slower), or MuJoCo "
                        "with the caged sphere's contacts (mujoco: see --scene)")
    p.add_argument("--scene", default=None, metavar="NAME|FILE.xml",
                   help="contact backend's world: air (default), lawn, hardwood, gravel, room, or your own MJCF "
                        "file (the vehicle is inserted at its origin)")
    p.add_argument("--log-rate-hz", type=float, default=None,
                   help="rate of the logged time series and metrics (a divisor of the plant rate; "
                        "default the inner loop's 200 Hz)")
    p.add_argument("--out", default=None, help="write the time series (CSV), a plot (PNG) and metrics here")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("params", help="print a parameter set as TOML (loadable with --params)")
    _add_params_argument(p)
    p.set_defaults(func=cmd_params)

    p = sub.add_parser("demo", help="30 deg roll step with every controller; plot to --out")
    _add_params_argument(p)
    p.add_argument("--out", default="out/demo")
    p.set_defaults(func=cmd_demo)

    _add_optional(sub, "bench", "sphere_mpc.benchmark", "add_arguments", "main",
                  "MPC step and simulator speed benchmark (ratios against references)")
    _add_optional(sub, "reproduce", "sphere_mpc.experiments.cli", "add_reproduce_arguments", "run_reproduce",
                  "the paper's whole simulation study as a report")
    _add_optional(sub, "sitl", "sphere_mpc.link.cli", "add_sitl_arguments", "run_sitl",
                  "software-in-the-loop flight controller (real time, MAVLink 2)")
    _add_optional(sub, "fly", "sphere_mpc.link.cli", "add_fly_arguments", "run_fly",
                  "ground station: fly the outer controller over a live link")
    return parser


def _add_optional(sub, name: str, module: str, add_fn: str, run_fn: str, help_text: str) -> None:
    """Subcommands whose code lives in its own package (bench, reproduce, link); imported when the CLI starts."""
    import importlib

    mod = importlib.import_module(module)
    p = sub.add_parser(name, help=help_text)
    getattr(mod, add_fn)(p)
    run = getattr(mod, run_fn)
    p.set_defaults(func=lambda a, _run=run: _run(a))


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()  # imports the subcommands' modules: the solver guard may refuse DAQP here
    except SphereMpcError as exc:
        print(f"sphere-mpc: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except (ConfigError, LinkError, SphereMpcError) as exc:
        print(f"sphere-mpc {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"sphere-mpc {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `sphere-mpc simulate --json | head`: the reader left, nothing to report
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's final flush does not raise again
        return 141
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
