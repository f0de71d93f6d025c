"""Atomic file writes (temporary file in the same folder, fsync, rename): a killed process never leaves a
half-written file under a final name. Used by every module that writes results."""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

from .errors import ConfigError

# mkstemp creates 0600 files; results should get the permissions any new file gets (0666 minus the umask).
# Read once at import (os.umask can only be read by setting it).
_UMASK = os.umask(0)
os.umask(_UMASK)

#: the names this module's temporary files get: ``.<final name>.<mkstemp's 8 random characters>.tmp`` (and the
#: write probe's ``.write-probe.<random>.tmp``); only these are ever removed as stale
_TEMP_NAME = re.compile(r"\..+\.[a-z0-9_]{8}\.tmp")


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` so that ``path`` either is absent (or unchanged) or holds all of it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def ensure_output_dir(out: str | Path) -> Path:
    """Create the folder ``out`` if needed and prove it is writable, before any work goes into it (raises
    ConfigError with one line otherwise: the CLI's exit 2)."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create output folder '{out}': {exc.strerror or exc}") from None
    if not out.is_dir():
        raise ConfigError(f"output path '{out}' is not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=out, prefix=".write-probe.", suffix=".tmp")
        os.close(fd)
        try:
            os.unlink(probe)
        except FileNotFoundError:  # a starting run removing stale temporary files took it first
            pass
    except OSError as exc:
        raise ConfigError(f"output folder '{out}' is not writable: {exc.strerror or exc}") from None
    return out


def is_temp_name(name: str) -> bool:
    """True for the name of a temporary file this module creates (and nothing else)."""
    return _TEMP_NAME.fullmatch(name) is not None


def remove_stale_temp_files(folder: str | Path) -> int:
    """Remove this module's temporary files left anywhere under ``folder`` by a killed process; their count.

    Only call it while no other process can be writing under ``folder`` (the caller holds its lock): a live
    writer's temporary file would be removed before its rename. Other files are never touched.
    """
    n = 0
    for dirpath, _dirs, files in os.walk(folder):
        for name in files:
            if is_temp_name(name):
                try:
                    os.unlink(os.path.join(dirpath, name))
                    n += 1
                except FileNotFoundError:
                    pass
    return n
