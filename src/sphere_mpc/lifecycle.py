"""How a run ends: signals taken like Ctrl-C, worker processes that die with their parent, and an exclusive lock
on an output folder.

* :func:`terminate_as_interrupt`: SIGTERM (and SIGHUP, unless it was ignored, e.g. under ``nohup``) raise
  :class:`KeyboardInterrupt` in the main thread, so ``kill`` takes the same clean path as Ctrl-C; the signal is
  remembered (:func:`exit_status`: 128 + its number, 130 for Ctrl-C) and a second one during the clean-up is
  ignored so the clean-up completes.
* :func:`die_with_parent`: a worker initializer. On Linux the kernel kills the worker when its parent dies
  (``prctl(PR_SET_PDEATHSIG, SIGKILL)``, which also covers ``kill -9`` of the parent); everywhere a watchdog
  thread ends the worker once its parent is gone (its parent pid changes), within ``_WATCHDOG_PERIOD_S``.
* :class:`FolderLock`: an exclusive ``fcntl.flock`` on ``DIR/.lock``, held for the run's lifetime. The kernel
  drops it when the holder dies however it dies, so holding it proves no other live run writes in ``DIR``.

POSIX only (Linux, macOS: where the package runs); the lock needs ``fcntl``.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

from .errors import ConfigError


class FolderBusyError(ConfigError):
    """Another live process holds the folder's lock."""


_WATCHDOG_PERIOD_S = 0.5
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>

_received: list[int] = []


def exit_status(default: int = 130) -> int:
    """128 + the number of the signal that interrupted the run (SIGTERM 143, SIGHUP 129); ``default`` for
    Ctrl-C (a KeyboardInterrupt no signal handler of ours raised)."""
    return 128 + _received[0] if _received else default


def interrupted_by() -> str:
    """'SIGTERM' / 'SIGHUP' for the signal that interrupted the run, 'Ctrl-C' otherwise."""
    return signal.Signals(_received[0]).name if _received else "Ctrl-C"


def _on_terminate(signum: int, frame: object) -> None:
    if _received:
        return  # already interrupted: let the clean-up finish
    _received.append(signum)
    raise KeyboardInterrupt


def install_terminate_as_interrupt() -> dict[int, object]:
    """From now on SIGTERM and SIGHUP raise KeyboardInterrupt in the main thread, once (later ones are ignored,
    so the clean-up that KeyboardInterrupt starts is not cut short); SIGHUP stays ignored if it was (``nohup``).
    Returns the previous handlers. Does nothing outside the main thread (Python delivers signals to it only)."""
    previous: dict[int, object] = {}
    if threading.current_thread() is not threading.main_thread():
        return previous
    _received.clear()
    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is None:
            continue
        old = signal.getsignal(sig)
        if sig != signal.SIGTERM and old is signal.SIG_IGN:
            continue
        previous[sig] = old
        signal.signal(sig, _on_terminate)
    return previous


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """:func:`install_terminate_as_interrupt` for the block; the previous handlers are restored after it."""
    previous = install_terminate_as_interrupt()
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)  # type: ignore[arg-type]


def die_with_parent(parent_pid: int) -> None:
    """Make this (worker) process end when ``parent_pid``, its parent, ends: see the module docstring."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watchdog below still applies
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)

    def watchdog() -> None:
        # An orphan is re-parented (to init or a subreaper): its parent pid changes.
        while os.getppid() == parent_pid:
            threading.Event().wait(_WATCHDOG_PERIOD_S)
        os._exit(1)

    threading.Thread(target=watchdog, name="parent-watchdog", daemon=True).start()


class FolderLock:
    """An exclusive, non-blocking lock on ``folder/.lock`` for as long as it is held (use as a context manager).

    Raises FolderBusyError (a ConfigError, one line: the CLI's exit 2) when another live process holds it.
    The lock file stays (removing it would race with a process that just opened it); it holds the holder's pid
    for the message.
    """

    NAME = ".lock"

    def __init__(self, folder: str | Path, what: str = "folder") -> None:
        self.path = Path(folder) / self.NAME
        self.what = what
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        import fcntl

        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode("ascii", "replace").strip()
            os.close(fd)
            pid = f" (pid {holder})" if holder.isdigit() else ""
            raise FolderBusyError(f"another run{pid} is using the {self.what} '{self.path.parent}': "
                              "wait for it to end or choose another --out") from None
        except BaseException:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing drops the flock
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
