"""``fly``'s live view in the terminal: attitude against target per axis, link round trip and loss, deadline
misses, the vehicle's status.

The control loop never waits for it: each cycle the loop replaces one immutable :class:`Snapshot` (one
attribute assignment, atomic under the GIL); a separate thread reads the latest snapshot and redraws it
``refresh_hz`` times a second with rich's ``Live`` (transient: the view disappears at the end, leaving the
terminal as it was). While it runs, the interpreter's thread switch interval is shortened so a redraw in
progress cannot hold the loop off the GIL for the default 5 ms (``benchmarks/bench_liveview.py`` measures
the loop's jitter with and without the view).
"""

from __future__ import annotations

import math
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

SWITCH_INTERVAL_S = 0.0005


@dataclass(frozen=True)
class Snapshot:
    t_s: float
    duration_s: float
    target_deg: tuple[float, float, float]  # roll, pitch, yaw
    attitude_deg: tuple[float, float, float]
    rtt_ms: float  # last TIMESYNC round trip (nan before the first)
    loss: float  # vehicle frames missing from the sequence numbers / frames expected
    deadline_misses: int
    cycles: int
    telemetry: str  # fresh | stale | predicted | hold
    vehicle_status: int | None


def _status_name(status: int | None) -> str:
    if status is None:
        return "unknown"
    states = mavlink2.enums["MAV_STATE"]
    return states[status].name.removeprefix("MAV_STATE_") if status in states else str(status)


def render(s: Snapshot):
    from rich.table import Table

    t = Table(title=f"sphere-mpc fly  t = {s.t_s:6.2f} / {s.duration_s:g} s", title_justify="left")
    for col in ("axis", "target deg", "attitude deg", "error deg"):
        t.add_column(col, justify="right")
    for name, ref, att in zip(("roll", "pitch", "yaw"), s.target_deg, s.attitude_deg, strict=True):
        t.add_row(name, f"{ref:8.2f}", f"{att:8.2f}", f"{att - ref:8.2f}")
    rtt = "-" if math.isnan(s.rtt_ms) else f"{s.rtt_ms:.1f} ms"
    status = _status_name(s.vehicle_status)
    failsafe = "[bold red]FAILSAFE[/]" if status == "CRITICAL" else status
    t.caption = (f"rtt {rtt}   loss {100 * s.loss:.1f} %   deadline misses {s.deadline_misses}/{s.cycles}   "
                 f"telemetry {s.telemetry}   vehicle {failsafe}")
    t.caption_justify = "left"
    return t


class LiveView:
    """Redraws ``snapshot()`` (None: nothing yet) in its own thread until :meth:`stop`."""

    def __init__(self, snapshot: Callable[[], Snapshot | None], console=None, refresh_hz: float = 10.0) -> None:
        self._snapshot = snapshot
        self._console = console
        self._period_s = 1.0 / refresh_hz
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._saved_switch_s = sys.getswitchinterval()
        self.redraws = 0

    def start(self) -> LiveView:
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._thread = threading.Thread(target=self._run, name="fly-live-view", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        from rich.live import Live
        from rich.text import Text

        with Live(Text("connecting ..."), console=self._console, auto_refresh=False, transient=True,
                  redirect_stdout=False, redirect_stderr=False) as live:
            while not self._stop.is_set():
                snap = self._snapshot()
                if snap is not None:
                    live.update(render(snap), refresh=True)
                    self.redraws += 1
                self._stop.wait(self._period_s)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        sys.setswitchinterval(self._saved_switch_s)

    def __enter__(self) -> LiveView:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
