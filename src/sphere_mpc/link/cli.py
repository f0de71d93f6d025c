"""``sphere-mpc sitl`` and ``sphere-mpc fly``: argument definitions and entry points (exit status 0/1/2).

Exit status: 0 done; 1 the flight could not start (vehicle silent or refusing our packets) or the port
closed mid-flight; 2 bad input (one line on stderr: missing serial device, port in use, unreadable key
file, a non-loopback address without ``--allow-remote``, bad values).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

from ..errors import ConfigError, LinkError, SphereMpcError
from ..lifecycle import install_terminate_as_interrupt
from ..params import load_params_reporting_warnings
from .budget import DEFAULT_BAUD, Rates, budget_warning


def _eprint(prog: str, msg: str) -> None:
    print(f"{prog}: {msg}", file=sys.stderr, flush=True)


def _sigterm_as_interrupt() -> None:
    """SIGTERM (kill) and SIGHUP (closed terminal) end the loops like Ctrl-C: cleanly, logs flushed and closed,
    socket closed, report printed; a second signal during that clean-up is ignored so it completes."""
    install_terminate_as_interrupt()


def _finite_number(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"'{text}' is not finite")
    return v


# ---- sitl ---------------------------------------------------------------------------------------------
def add_sitl_arguments(parser: argparse.ArgumentParser) -> None:
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--udp", metavar="HOST:PORT", help="listen on UDP (default host 127.0.0.1)")
    where.add_argument("--serial", metavar="DEVICE", help="serial device, e.g. /dev/ttyUSB0")
    parser.add_argument("--baud", type=int, default=None, help=f"serial baud rate (default {DEFAULT_BAUD})")
    parser.add_argument("--latency-ms", type=_finite_number, default=0.0,
                        help="inject this one-way latency on both directions (ms)")
    parser.add_argument("--loss", type=_finite_number, default=0.0,
                        help="inject this probability of losing each frame, both directions")
    parser.add_argument("--seed", type=int, default=0, help="seed of sensor noise and injected loss")
    parser.add_argument("--key", metavar="FILE", help="32-byte MAVLink 2 signing key: reject unsigned packets")
    parser.add_argument("--signing-state", metavar="FILE",
                        help="with --key: keep the replay protection's timestamps here across restarts "
                             "(default: KEY.signing-state.json beside the key file)")
    parser.add_argument("--params", metavar="FILE|NAME", help="parameter set or TOML file")
    parser.add_argument("--plant", choices=("rigid", "mujoco"), default="rigid",
                        help="plant backend: the compiled rigid body in free air (default), or the caged vehicle "
                             "on MuJoCo in --scene")
    parser.add_argument("--scene", metavar="NAME|FILE.xml", default=None,
                        help="with --plant mujoco: air, lawn, hardwood, gravel, room, or an MJCF file "
                             "(default air)")
    parser.add_argument("--start", choices=("air", "ground"), default="air",
                        help="air: hover level at 1 m (default); ground: at rest on the floor under the scene's "
                             "origin (--plant mujoco), until the ground station's altitude hold lifts it")
    parser.add_argument("--failsafe-timeout-s", type=_finite_number, default=0.5,
                        help="no valid command for this long -> level and hold (default 0.5 s, at most 60 s)")
    parser.add_argument("--failsafe-descent-m-s", type=_finite_number, default=0.0,
                        help="descend at this rate in failsafe (default 0: hold altitude)")
    parser.add_argument("--duration-s", type=_finite_number, default=None,
                        help="stop after this long (default: run until Ctrl-C / SIGTERM)")
    parser.add_argument("--log", metavar="DIR",
                        help="write sitl-timeseries.csv, sitl-events.csv and sitl.tlog (MAVLink log) here")
    parser.add_argument("--json", action="store_true", help="print the report as JSON on exit")
    parser.add_argument("--allow-remote", action="store_true", help="allow a non-loopback UDP address")
    parser.add_argument("--no-preview", action="store_true",
                        help="MPC: hold the current reference over the horizon (default: the scenario's reference "
                             "over the horizon, Alg. 2 line 14)")


# PX4's COM_OF_LOSS_T allows at most 60 s: a longer timeout is no failsafe at all (1e308 turned it off)
MAX_FAILSAFE_TIMEOUT_S = 60.0


def build_sitl(args: argparse.Namespace):
    """Validate ``args`` and build (SitlFlightController, description); raises ConfigError/LinkError."""
    from .security import default_signing_state_path, load_key
    from .sitl import SitlConfig, SitlFlightController, make_vehicle
    from .transport import SerialTransport, UdpTransport, parse_host_port

    if args.latency_ms < 0 or args.latency_ms > 10_000:
        raise ConfigError(f"--latency-ms must be in [0, 10000], got {args.latency_ms:g}")
    if not 0.0 <= args.loss < 1.0:
        raise ConfigError(f"--loss must be in [0, 1), got {args.loss:g}")
    if not 0 < args.failsafe_timeout_s <= MAX_FAILSAFE_TIMEOUT_S:
        raise ConfigError(f"--failsafe-timeout-s must be in (0, {MAX_FAILSAFE_TIMEOUT_S:g}] s, "
                          f"got {args.failsafe_timeout_s:g}")
    if args.failsafe_descent_m_s < 0:
        raise ConfigError("--failsafe-descent-m-s must be >= 0")
    if args.udp is not None and args.baud is not None:
        raise ConfigError("--baud applies to --serial only")
    if args.seed < 0:
        raise ConfigError("--seed must be >= 0")
    if args.duration_s is not None and args.duration_s <= 0:
        raise ConfigError(f"--duration-s must be > 0 (omit it to run until Ctrl-C), got {args.duration_s:g}")
    params = load_params_reporting_warnings(args.params)
    key = load_key(args.key) if args.key else None
    if args.signing_state and not key:
        raise ConfigError("--signing-state needs --key")
    state_path = (Path(args.signing_state) if args.signing_state else default_signing_state_path(args.key)
                  ) if key else None
    cfg = SitlConfig(params=params, key=key, latency_s=args.latency_ms / 1000.0, loss_probability=args.loss,
                     seed=args.seed, failsafe_timeout_s=args.failsafe_timeout_s,
                     failsafe_descent_m_s=args.failsafe_descent_m_s,
                     log_dir=Path(args.log) if args.log else None, signing_state_path=state_path,
                     plant=args.plant, scene=args.scene, start=args.start)
    # the plant and its scene first: a bad scene is one line before any port or log is opened
    vehicle = make_vehicle(cfg)
    if args.udp is not None:
        host, port = parse_host_port(args.udp, "--udp")
        transport = UdpTransport((host, port), allow_remote=args.allow_remote)
        where = "udp {}:{}".format(*transport.local_address)
    else:
        baud = args.baud if args.baud is not None else DEFAULT_BAUD
        transport = SerialTransport(args.serial, baud)
        where = f"serial {args.serial} at {baud} baud"
    try:
        sitl = SitlFlightController(cfg, transport, vehicle=vehicle)
    except BaseException:
        transport.close()
        raise
    return sitl, f"{where}, signing {'on' if key else 'off'}"


def run_sitl(args: argparse.Namespace) -> int:
    prog = "sphere-mpc sitl"
    try:
        sitl, where = build_sitl(args)
    except SphereMpcError as exc:
        _eprint(prog, f"error: {exc}")
        return 2
    _sigterm_as_interrupt()
    _eprint(prog, f"flight controller on {where}; {sitl.start_description()} (Ctrl-C to stop)")
    rc = 0
    try:
        sitl.run(duration_s=args.duration_s)
    except LinkError as exc:  # the serial port vanished
        _eprint(prog, f"link closed: {exc}")
        rc = 1
    except KeyboardInterrupt:
        pass
    finally:
        sitl.close_logs()
        sitl.transport.close()
    report = sitl.report()
    if args.json:
        print(json.dumps(report), flush=True)
    else:
        for k, v in report.items():
            if k != "events":
                print(f"{k}: {v}")
        for e in report["events"]:
            print(f"event: {e}")
        sys.stdout.flush()
    return rc


# ---- fly ----------------------------------------------------------------------------------------------
def add_fly_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--connect", required=True, metavar="udp:HOST:PORT|serial:DEVICE:BAUD")
    from ..control import CommandMode, registry

    # the link carries body-rate setpoints (SET_ATTITUDE_TARGET) to the vehicle's rate loop
    parser.add_argument("--controller", choices=registry.names(CommandMode.RATES), default="mpc-pid",
                        help="outer controller (those that command body rates)")
    parser.add_argument("--scenario", choices=("hover", "step", "tracking", "disturbance", "ground-roll"),
                        default="step", help="ground-roll: the attitude step with the collective thrust at "
                                             "--thrust-fraction of the hover thrust instead of the altitude hold "
                                             "(for a vehicle on the floor: sitl --plant mujoco --start ground)")
    parser.add_argument("--thrust-fraction", type=_finite_number, default=None,
                        help="ground-roll: share of the hover thrust, tilt-compensated (default 0.8)")
    parser.add_argument("--angle-deg", type=_finite_number, default=30.0)
    parser.add_argument("--axis", choices=("roll", "pitch", "yaw"), default="roll")
    parser.add_argument("--duration-s", type=_finite_number, default=5.0)
    parser.add_argument("--seed", type=int, default=0, help="seed of the tracking scenario's targets")
    parser.add_argument("--key", metavar="FILE", help="32-byte MAVLink 2 signing key")
    parser.add_argument("--params", metavar="FILE|NAME", help="parameter set or TOML file")
    parser.add_argument("--log", metavar="DIR",
                        help="write fly-timeseries.csv, fly-events.csv and fly.tlog (MAVLink log) here")
    parser.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    parser.add_argument("--connect-timeout-s", type=_finite_number, default=5.0)
    parser.add_argument("--allow-remote", action="store_true", help="allow a non-loopback UDP address")
    parser.add_argument("--no-preview", action="store_true",
                        help="MPC: hold the current reference over the horizon (default: the scenario's reference "
                             "over the horizon, Alg. 2 line 14)")


def build_fly(args: argparse.Namespace):
    from ..control import registry
    from ..sim.scenarios import Scenario
    from .ground import FlyConfig, GroundStation
    from .security import load_key
    from .transport import SerialTransport, UdpTransport, parse_connect

    kind, target = parse_connect(args.connect, allow_remote=args.allow_remote)
    if args.connect_timeout_s <= 0:
        raise ConfigError("--connect-timeout-s must be > 0")
    params = load_params_reporting_warnings(args.params)
    if args.thrust_fraction is not None and args.scenario != "ground-roll":
        raise ConfigError("--thrust-fraction applies to --scenario ground-roll only")
    scenario = Scenario(kind=args.scenario, axis=args.axis, angle_deg=args.angle_deg, duration_s=args.duration_s,
                        seed=args.seed, thrust_fraction=args.thrust_fraction)
    key = load_key(args.key) if args.key else None
    if params.mpc.max_solve_time_s is None:  # real time: a step slower than 80 % of the period is a time-out
        params = replace(params, mpc=replace(params.mpc, max_solve_time_s=0.8 / params.timing.outer_rate_hz))
    switches = {}
    if args.no_preview:
        if "preview" not in registry.entry(args.controller).switches:
            raise ConfigError(f"--no-preview does not apply to controller '{args.controller}'")
        switches["preview"] = False
    controller = registry.make_controller(args.controller, params, **switches)
    warning = None
    if kind == "udp":
        host, port = target
        bind_host = "127.0.0.1" if host in ("127.0.0.1", "localhost") or host.startswith("127.") else (
            "::" if ":" in host else "0.0.0.0")
        transport = UdpTransport((bind_host, 0), remote=(host, port), allow_remote=args.allow_remote)
    else:
        device, baud = target
        rate = float(params.timing.outer_rate_hz)
        warning = budget_warning(baud, Rates(command_hz=rate), signed=key is not None)
        transport = SerialTransport(device, baud)
    cfg = FlyConfig(params=params, scenario=scenario, key=key, log_dir=Path(args.log) if args.log else None,
                    connect_timeout_s=args.connect_timeout_s)
    try:
        return GroundStation(cfg, transport, controller), warning
    except BaseException:
        transport.close()
        raise


def run_fly(args: argparse.Namespace) -> int:
    from .ground import ConnectError, FlyStopReason

    prog = "sphere-mpc fly"
    try:
        gs, warning = build_fly(args)
    except SphereMpcError as exc:
        _eprint(prog, f"error: {exc}")
        return 2
    if warning:
        _eprint(prog, f"warning: {warning}")
    _sigterm_as_interrupt()
    try:
        try:
            gs.connect()
        except ConnectError as exc:
            _eprint(prog, f"error: {exc}")
            return 1
        except KeyboardInterrupt:
            _eprint(prog, "interrupted before the flight started")
            return 1
        view = None
        if not args.json and sys.stdout.isatty():  # a live view for a person; --json output stays as it was
            from .liveview import LiveView

            view = LiveView(lambda: gs.snapshot).start()
        try:
            result = gs.fly()
        except LinkError as exc:
            _eprint(prog, f"error: {exc}")
            return 1
        finally:
            if view is not None:
                view.stop()
    finally:
        gs.close_logs()
        gs.transport.close()
    if args.json:
        print(json.dumps(result), flush=True)
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
        sys.stdout.flush()
    return 1 if result["stop_reason"] is FlyStopReason.LINK_CLOSED else 0


def main(argv: list[str] | None = None) -> int:
    """``python -m sphere_mpc.link {sitl,fly} ...`` (the same commands as ``sphere-mpc sitl/fly``)."""
    parser = argparse.ArgumentParser(prog="python -m sphere_mpc.link")
    sub = parser.add_subparsers(dest="command", required=True)
    add_sitl_arguments(sub.add_parser("sitl", help="run the SITL flight controller"))
    add_fly_arguments(sub.add_parser("fly", help="fly the outer controller against a live link"))
    args = parser.parse_args(argv)
    return run_sitl(args) if args.command == "sitl" else run_fly(args)
