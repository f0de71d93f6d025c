"""The ``--log`` CSV files of ``sitl`` and ``fly`` (one writer, shared by both ends of the link)."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from ..errors import ConfigError


class CsvLog:
    """A line-buffered CSV file: every row reaches the OS when written (a killed process loses nothing)."""

    def __init__(self, path: Path, header: list[str]) -> None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(path, "w", newline="", buffering=1, encoding="utf-8")  # noqa: SIM115
        except OSError as exc:
            why = exc.strerror or type(exc).__name__
            raise ConfigError(f"--log: cannot write to the folder '{path.parent}': {why}") from None
        self._w = csv.writer(self._fh)
        self._w.writerow(header)

    def row(self, values: list[Any]) -> None:
        self._w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in values])

    def close(self) -> None:
        self._fh.close()
