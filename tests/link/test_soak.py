"""Soak (issue 12, section 5): ``fly`` against ``sitl`` (two processes, 127.0.0.1) for 10 minutes of wall time
at 30 % loss and 20 ms latency each way.

Holds: deadline misses no more than the bench's noise allows, measured alongside by a probe process that
runs a 100 Hz loop of about the controller's cost (0.5 ms of arithmetic) on the same machine: at most twice the
probe's misses plus 0.1 % of the cycles (on a shared, overloaded 2-core machine the flight's misses follow the
load, not the link); the ground station's resident memory grows by at most
``MEMORY_BOUND_MIB`` after the first tenth of the flight (it keeps per-cycle figures for its report, about
0.4 KiB a cycle: 60,000 cycles ~ 24 MiB), the final error within 1 deg, and complete logs (every .tlog holds
exactly the frames its process counted; one time-series row per cycle).

``SPHERE_MPC_SOAK_S`` sets the flight's duration (default 600) so it can be smoke-run short.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest
from linkhelpers import free_udp_port
from pymavlink import mavutil

DURATION_S = float(os.environ.get("SPHERE_MPC_SOAK_S", "600"))
MEMORY_BOUND_MIB = 64.0
MISS_FRACTION = 0.001
PROBE = """
import sys, time
period, work, misses, n = 0.01, 0.0005, 0, 0
t0 = time.perf_counter()
while True:
    release = t0 + n * period
    while time.perf_counter() < release:
        time.sleep(max(0.0, release - time.perf_counter()))
    end = time.perf_counter() + work
    while time.perf_counter() < end:
        pass
    late = time.perf_counter() - release
    if late > period:
        misses += int(late // period)
        n += int(late // period)
    n += 1
    if n % 100 == 0:
        print(n, misses, flush=True)
"""


def _rss_mib(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _tlog_count(path) -> int:
    m = mavutil.mavlink_connection(str(path))
    n = 0
    while (msg := m.recv_match()) is not None:
        n += msg.get_type() != "BAD_DATA"
    m.close()
    return n


@pytest.mark.slow
@pytest.mark.timeout(int(DURATION_S) + 300)  # the suite's 600 s default would cut the 10-minute flight short
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc for the memory figures")
def test_soak_fly_against_sitl_at_30_percent_loss_and_20_ms(tmp_path):
    port = free_udp_port()
    link = [sys.executable, "-m", "sphere_mpc.link"]
    sitl = subprocess.Popen([*link, "sitl", "--udp", f"127.0.0.1:{port}", "--loss", "0.3", "--latency-ms", "20",
                             "--log", str(tmp_path / "sitl"), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    probe = subprocess.Popen([sys.executable, "-c", PROBE], stdout=subprocess.PIPE, text=True)
    try:
        time.sleep(2.0)
        fly = subprocess.Popen([*link, "fly", "--connect", f"udp:127.0.0.1:{port}", "--controller", "mpc-pid",
                                "--scenario", "step", "--angle-deg", "20", "--duration-s", f"{DURATION_S:g}",
                                "--connect-timeout-s", "30", "--log", str(tmp_path / "fly"), "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        samples: list[tuple[float, float]] = []
        t0 = time.monotonic()
        while fly.poll() is None:
            rss = _rss_mib(fly.pid)
            if rss is not None:
                samples.append((time.monotonic() - t0, rss))
            time.sleep(1.0)
        out, _ = fly.communicate(timeout=60)
    finally:
        probe.kill()
        probe_lines = probe.communicate(timeout=10)[0].split()

        sitl.send_signal(signal.SIGTERM)
        sitl_out, _ = sitl.communicate(timeout=30)
    assert fly.returncode == 0
    res = json.loads(out)
    vehicle = json.loads(sitl_out)
    n = res["cycles"]
    probe_cycles, probe_misses = int(probe_lines[-2]), int(probe_lines[-1])
    allowed = 2 * probe_misses + MISS_FRACTION * n
    # memory: from the first tenth of the flight (connected, warmed up) to its end
    flight_start = samples[-1][0] - DURATION_S
    settled = [rss for t, rss in samples if t >= flight_start + 0.1 * DURATION_S]
    growth_mib = max(settled) - settled[0]
    fly_tlog = _tlog_count(tmp_path / "fly" / "fly.tlog")
    sitl_tlog = _tlog_count(tmp_path / "sitl" / "sitl.tlog")
    with open(tmp_path / "fly" / "fly-timeseries.csv") as fh:
        rows = sum(1 for _ in csv.reader(fh)) - 1
    print(json.dumps({"duration_s": DURATION_S, "cycles": n, "deadline_misses": res["deadline_misses"],
                      "allowed_misses": allowed, "probe_misses": probe_misses, "probe_cycles": probe_cycles,
                      "final_error_deg": res["final_error_deg"], "rss_growth_mib": growth_mib,
                      "rss_mib_end": samples[-1][1], "fly_tlog": fly_tlog,
                      "fly_counted": res["msgs_sent"] + res["msgs_received"], "sitl_tlog": sitl_tlog,
                      "sitl_counted": vehicle["msgs_sent"] + vehicle["msgs_received"], "rows": rows,
                      "msgs_dropped": res["msgs_dropped"], "jitter_ms_p99": res["period_jitter_ms_p99"],
                      "link_rtt_ms_median": res["link_rtt_ms_median"],
                      "failsafe_entries": vehicle["failsafe_entries"]}))
    assert res["stop_reason"] == "completed" and n >= 0.99 * DURATION_S * 100
    assert abs(res["final_error_deg"]) < 1.0
    assert vehicle["failsafe_entries"] <= 1  # only at the end, when the ground station stops sending
    assert growth_mib <= MEMORY_BOUND_MIB, growth_mib
    assert fly_tlog == res["msgs_sent"] + res["msgs_received"]  # logs complete
    assert sitl_tlog == vehicle["msgs_sent"] + vehicle["msgs_received"]
    assert rows == n
    assert res["deadline_misses"] <= allowed, (res["deadline_misses"], probe_misses, probe_cycles)
