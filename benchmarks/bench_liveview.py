"""``fly``'s control-loop jitter with and without the terminal live view (issue 12, section 4).

A SITL runs in its own process (``sphere-mpc sitl`` on 127.0.0.1); the ground station flies the same step in
this process, alternately without the view and with it drawing to a pseudo-terminal (what a person's
terminal is), ``--repeats`` times each. Prints one JSON object: per run the release lateness (p50, p99,
max, ms), deadline misses and the view's redraws. The view must not slow the loop: its p99 within the
spread of the runs without it, and no extra deadline misses.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time

from sphere_mpc.control import make_controller
from sphere_mpc.link.ground import FlyConfig, GroundStation
from sphere_mpc.link.liveview import LiveView
from sphere_mpc.link.transport import UdpTransport
from sphere_mpc.params import load_params
from sphere_mpc.sim.scenarios import Scenario


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def fly_once(port: int, duration_s: float, view: bool) -> dict:
    from rich.console import Console

    params = load_params()
    client = UdpTransport(remote=("127.0.0.1", port))
    sc = Scenario(kind="step", axis="roll", angle_deg=20.0, duration_s=duration_s)
    gs = GroundStation(FlyConfig(params, sc, connect_timeout_s=30.0), client, make_controller("mpc-pid", params))
    master, slave = os.openpty()
    tty = os.fdopen(slave, "w")
    drain = True

    def _drain() -> None:  # the terminal reads what the view writes
        while drain:
            try:
                os.read(master, 65536)
            except OSError:
                return

    import threading

    threading.Thread(target=_drain, daemon=True).start()
    try:
        gs.connect()
        lv = LiveView(lambda: gs.snapshot, console=Console(file=tty, force_terminal=True, width=100))
        if view:
            lv.start()
        try:
            res = gs.fly()
        finally:
            if view:
                lv.stop()
    finally:
        drain = False
        client.close()
        tty.close()
        os.close(master)
    return {"view": view, "p50_ms": res["period_jitter_ms_p50"], "p99_ms": res["period_jitter_ms_p99"],
            "max_ms": res["period_jitter_ms_max"], "deadline_misses": res["deadline_misses"],
            "cycles": res["cycles"], "redraws": lv.redraws, "final_error_deg": res["final_error_deg"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    port = _free_port()
    sitl = subprocess.Popen([sys.executable, "-m", "sphere_mpc.link", "sitl", "--udp", f"127.0.0.1:{port}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)
        runs = [fly_once(port, args.duration_s, view) for _ in range(args.repeats) for view in (False, True)]
    finally:
        sitl.terminate()
        sitl.wait(timeout=10)
    print(json.dumps({"cpus": os.cpu_count(), "duration_s": args.duration_s, "runs": runs}, indent=2))


if __name__ == "__main__":
    main()
