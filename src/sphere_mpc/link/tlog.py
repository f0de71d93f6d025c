"""The ``--log`` MAVLink telemetry log (``.tlog``), the format MAVProxy and QGroundControl write.

Each record is an 8-byte big-endian count of microseconds since the UNIX epoch (the time the frame was
received or sent) followed by the raw MAVLink 2 frame, so pymavlink's ``mavutil.mavlink_connection(path)``,
``mavlogdump.py`` and MAVExplorer read it unchanged. Both directions go into one file, as MAVProxy's do:
the frame's sender system id says which (vehicle 1: telemetry, ground station 255: commands).

Buffered (a frame is ~50 bytes, hundreds a second), flushed about once a second and at ``close()``: a
killed process loses at most the last second; a clean end loses nothing.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path

from ..errors import ConfigError

_STAMP = struct.Struct(">Q")
FLUSH_PERIOD_S = 1.0


class TlogWriter:
    def __init__(self, path: Path, clock=time.time) -> None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(path, "wb")  # noqa: SIM115 - kept open for the run, closed in close()
        except OSError as exc:
            why = exc.strerror or type(exc).__name__
            raise ConfigError(f"--log: cannot write to the folder '{path.parent}': {why}") from None
        self.path = path
        self._clock = clock
        self._next_flush_s = clock() + FLUSH_PERIOD_S
        self.frames = 0

    def write(self, raw: bytes) -> None:
        now = self._clock()
        self._fh.write(_STAMP.pack(int(now * 1e6)) + raw)
        self.frames += 1
        if now >= self._next_flush_s:
            self._fh.flush()
            self._next_flush_s = now + FLUSH_PERIOD_S

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
