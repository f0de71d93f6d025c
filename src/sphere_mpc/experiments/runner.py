"""The trial engine: independent, seeded, content-addressed trials, run locally or on a Dask cluster.

A :class:`Trial` is plain data (the full parameter set, the controller and its switches, the scenario, the
seed, and the plant backend and scene by name). Its key is the SHA-256 of a canonical JSON of that
configuration plus the package version, so a finished trial is found again whatever executor ran it. Each
finished trial is stored as one JSON file ``DIR/trials/<key[:2]>/<key>.json``, written atomically (a
temporary file in the same folder, then ``os.replace``): a killed run leaves no half-written file under a
final name, and a rerun loads every finished trial instead of recomputing it (:class:`RunStats` counts both).
A killed writer's temporary file is removed by the next run, at its start, while it holds the folder's lock
(``experiments/cli.py``).

Executors: local worker processes (``ProcessPoolExecutor``, one per core by default, started under
:func:`deterministic_env`), an existing Dask distributed scheduler (``tcp://HOST:PORT``), or in-process
(``InlineExecutor``, for tests). The results come back in the
order of the trials given, whatever finished first, so tables built from them are byte-identical for every
executor and worker count.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import importlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .. import __version__
from ..atomic import atomic_write_text
from ..errors import ConfigError, SphereMpcError
from ..lifecycle import die_with_parent

#: trial function used by the shipped studies (the real simulator)
SIM_TRIAL_FN = "sphere_mpc.experiments.trials:run_sim_trial"


class TrialError(SphereMpcError, RuntimeError):
    """A trial function raised: names the trial (finished trials stay stored)."""


class SchedulerError(SphereMpcError, ConnectionError):
    """The Dask scheduler could not be reached."""


@dataclass(frozen=True)
class Trial:
    """One independent, seeded simulation (plain data; everything that changes its result is in here).

    ``params`` is the full parameter set in its TOML form (``tomllib.loads(params_to_toml(p))``), so a
    trial can be rebuilt anywhere; ``params_name`` is for display. ``fn`` names the trial function as
    ``module:function`` (it must be importable on every worker).
    """

    study: str
    label: str
    params_name: str
    params: Mapping[str, Any]
    controller: str
    switches: Mapping[str, Any] = field(default_factory=dict)
    scenario: Mapping[str, Any] = field(default_factory=dict)
    seed: int = 0
    series: bool = False  # also return (downsampled) time series
    fn: str = SIM_TRIAL_FN
    #: the plant backend (``sim.backends.PLANT_BACKENDS``) and its scene (``sim.scenes``; None: free air), built
    #: on the worker: names only, so the trial stays plain data
    plant: str = "rigid"
    scene: str | None = None

    def config(self) -> dict[str, Any]:
        """Everything that determines the result, as plain JSON-able data."""
        return _plain(asdict(self))

    @property
    def key(self) -> str:
        return trial_key(self)


def _plain(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        raise ConfigError(f"trial configuration holds a non-finite number {obj!r}")
    return obj


def canonical_json(obj: Any) -> str:
    """Deterministic JSON: sorted keys, no whitespace, shortest round-trip floats."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


#: the source that determines a trial's result (a change to any of it must not reuse stored results)
_RESULT_SOURCES = ("model", "control", "sim", "params.py", "errors.py", "experiments/trials.py")
_FINGERPRINT: str | None = None


def code_fingerprint() -> str:
    """SHA-256 over the package source that computes a trial (model, control, sim, params, trial function).

    Part of every trial key besides the package version, so stored results are never reused after the code
    that made them changed (during development the version string does not move). The QP solver's version
    and build are hashed too: a rebuilt DAQP changes the last bits of the solutions.
    """
    global _FINGERPRINT
    if _FINGERPRINT is None:
        root = Path(__file__).resolve().parent.parent
        h = hashlib.sha256()
        for rel in _RESULT_SOURCES:
            p = root / rel
            files = sorted(p.rglob("*.py")) if p.is_dir() else [p] if p.exists() else []
            for f in files:
                h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes() + b"\0")
        h.update(_qp_solver_build().encode())
        _FINGERPRINT = h.hexdigest()
    return _FINGERPRINT


def trial_key(trial: Trial) -> str:
    """SHA-256 of the canonical configuration (seed included), the package version and the code fingerprint."""
    doc = {"trial": trial.config(), "version": __version__, "code": code_fingerprint()}
    return hashlib.sha256(canonical_json(doc).encode()).hexdigest()


class TrialStore:
    """Finished trials as one JSON file each under ``root/trials``."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.dir = self.root / "trials"

    def path(self, key: str) -> Path:
        return self.dir / key[:2] / f"{key}.json"

    def load(self, key: str) -> dict[str, Any] | None:
        """The stored result of ``key``, or None when absent (or unreadable: it is then recomputed)."""
        p = self.path(key)
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(doc, dict) or doc.get("key") != key or not isinstance(doc.get("result"), dict):
            return None
        return doc["result"]

    def save(self, trial: Trial, result: Mapping[str, Any], wall_s: float) -> None:
        key = trial.key
        doc = {"key": key, "version": __version__, "code": code_fingerprint(), "trial": trial.config(),
               "result": result,
               "meta": {"wall_s": wall_s}}
        atomic_write_text(self.path(key), json.dumps(doc, sort_keys=True, indent=1))

    def count(self) -> int:
        return sum(1 for _ in self.dir.glob("*/*.json")) if self.dir.exists() else 0


@dataclass
class RunStats:
    """How many trials a run computed and how many it loaded from the store."""

    computed: int = 0
    loaded: int = 0
    compute_wall_s: float = 0.0  # summed wall time of the computed trials (on their workers)

    def add(self, other: RunStats) -> None:
        self.computed += other.computed
        self.loaded += other.loaded
        self.compute_wall_s += other.compute_wall_s


def resolve_fn(name: str) -> Callable[[Trial], dict[str, Any]]:
    mod, _, attr = name.partition(":")
    if not mod or not attr:
        raise ConfigError(f"trial function must be 'module:function', got {name!r}")
    return getattr(importlib.import_module(mod), attr)


_BLAS_LIMITED = False
_BLAS_SETTERS = ("openblas_set_num_threads", "openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                 "scipy_openblas_set_num_threads64_", "MKL_Set_Num_Threads")


def single_threaded_blas() -> None:
    """Run BLAS on one thread in this process (once per process).

    A multi-threaded BLAS splits sums differently for different thread counts, so the same trial gives
    different last bits on a 2-thread local worker and on a Dask worker (which runs BLAS single-threaded):
    fixing one thread everywhere makes results identical whatever executor ran them. Trials are parallel
    across processes, so nothing is lost. Works on the OpenBLAS/MKL that numpy and scipy load (Linux).
    """
    global _BLAS_LIMITED
    if _BLAS_LIMITED:
        return
    import ctypes

    import numpy  # noqa: F401 - load the BLAS libraries before looking for them
    import scipy.linalg  # noqa: F401

    libs: set[str] = set()
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                path = line.split()[-1] if line.strip() else ""
                low = path.lower()
                if ".so" in low and ("openblas" in low or "mkl_rt" in low):
                    libs.add(path)
    except OSError:
        pass
    for path in sorted(libs):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _BLAS_SETTERS:
            fn = getattr(lib, name, None)
            if fn is not None:
                fn(1)
    _BLAS_LIMITED = True


def execute_trial(trial: Trial) -> tuple[dict[str, Any], float]:
    """Run one trial (on whichever worker): its result dict and its wall time in seconds."""
    single_threaded_blas()
    t0 = time.perf_counter()
    result = resolve_fn(trial.fn)(trial)
    if not isinstance(result, dict):
        raise TypeError(f"trial function {trial.fn} returned {type(result).__name__}, not dict")
    # A result must survive JSON unchanged: store exactly what the tables will read.
    result = json.loads(json.dumps(result))
    return result, time.perf_counter() - t0


class Executor:
    """Where trials run. Use as a context manager; ``submit_all`` yields (index, result, wall_s)."""

    description = "executor"

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(abort=exc_type is not None)

    def close(self, abort: bool = False) -> None:
        """Release the workers; ``abort`` (an exception or a signal ends the run): stop the trials in flight
        instead of waiting for them (their results would be thrown away)."""

    def run(self, trials: Sequence[Trial]) -> Iterable[tuple[int, dict[str, Any], float]]:
        raise NotImplementedError


class InlineExecutor(Executor):
    """In this process, one after the other."""

    description = "inline (1 process)"

    def run(self, trials: Sequence[Trial]) -> Iterable[tuple[int, dict[str, Any], float]]:
        for i, t in enumerate(trials):
            result, wall = execute_trial(t)
            yield i, result, wall


def deterministic_env() -> dict[str, str]:
    """Environment under which a worker computes bit-identical results whatever its heap layout.

    numpy's SIMD loops (AVX2/AVX-512 dispatch) handle an array's unaligned head separately, so the order of
    a floating-point reduction, and with it the last bits, depends on where the array happens to lie in
    memory. The MPC-PID's closed loop amplifies such bits (on ``paper-table2`` up to a different outcome),
    so trials run in worker processes started with numpy's runtime SIMD dispatch off (the baseline
    instructions stay) and single-threaded BLAS. Must be set before numpy is imported: it applies to
    processes started from here, not to this one.
    """
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__ as dispatch
    except ImportError:  # numpy 1.x
        from numpy.core._multiarray_umath import __cpu_dispatch__ as dispatch  # type: ignore[no-redef]
    env = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    if dispatch:
        env["NPY_DISABLE_CPU_FEATURES"] = " ".join(dispatch)
    return env


class ProcessExecutor(Executor):
    """Local worker processes (one pool for the executor's lifetime), started under
    :func:`deterministic_env` (this process's environment is updated so the workers inherit it)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.description = f"local processes ({workers} worker{'s' if workers > 1 else ''})"
        self._pool: cf.ProcessPoolExecutor | None = None

    def _get_pool(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            import multiprocessing as mp

            os.environ.update(deterministic_env())
            # Workers die with this process however it ends (kill -9 included): see lifecycle.die_with_parent.
            # (PR_SET_PDEATHSIG fires when the *thread* that started a worker ends: the pool starts its
            # workers in the thread that submits, the run's own.)
            self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"),
                                                initializer=die_with_parent, initargs=(os.getpid(),))
        return self._pool

    def close(self, abort: bool = False) -> None:
        if self._pool is not None:
            if abort:
                for proc in list((getattr(self._pool, "_processes", None) or {}).values()):
                    proc.terminate()  # a worker holds no file of ours: its result only ever reaches us
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def run(self, trials: Sequence[Trial]) -> Iterable[tuple[int, dict[str, Any], float]]:
        pool = self._get_pool()
        futures = {pool.submit(execute_trial, t): i for i, t in enumerate(trials)}
        try:
            for fut in cf.as_completed(futures):
                i = futures[fut]
                try:
                    result, wall = fut.result()
                except cf.process.BrokenProcessPool:
                    raise
                except Exception as exc:
                    raise TrialError(f"trial {trials[i].study}/{trials[i].label} seed {trials[i].seed} "
                                     f"failed: {type(exc).__name__}: {exc}") from exc
                yield i, result, wall
        finally:
            for fut in futures:
                fut.cancel()


class DaskExecutor(Executor):
    """An existing Dask distributed scheduler."""

    def __init__(self, address: str, connect_timeout_s: float = 5.0) -> None:
        if not address.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")):
            raise ConfigError(f"--scheduler must look like tcp://HOST:PORT, got {address!r}")
        from distributed import Client

        self.address = address
        try:
            self.client = Client(address, timeout=connect_timeout_s, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise SchedulerError(
                f"cannot reach the Dask scheduler at {address} within {connect_timeout_s:g} s "
                f"({type(exc).__name__})") from None
        n = len(self.client.scheduler_info().get("workers", {}))
        self.description = f"dask distributed {address} ({n} workers)"
        self.warnings: list[str] = []
        want = deterministic_env().get("NPY_DISABLE_CPU_FEATURES")
        if want:
            envs = self.client.run(_npy_disabled_features)
            bad = sorted(w for w, v in envs.items() if v != want)
            if bad:
                self.warnings.append(
                    f"{len(bad)} of {len(envs)} Dask workers were not started with NPY_DISABLE_CPU_FEATURES="
                    f"'{want}': their MPC-PID results may differ in the last bits from a local run "
                    "(see docs/reproduce.md)")
        mine = _qp_solver_build()
        builds = self.client.run(_qp_solver_build)
        other = sorted({v for v in builds.values() if v != mine})
        if other:
            self.warnings.append(
                f"Dask workers run another QP solver build ({', '.join(other)}; here: {mine}): their results may "
                "differ in the last bits and are stored under this machine's trial keys (see docs/reproduce.md)")

    def close(self, abort: bool = False) -> None:
        self.client.close()  # the trials in flight are cancelled by run(); the cluster's workers are not ours

    def run(self, trials: Sequence[Trial]) -> Iterable[tuple[int, dict[str, Any], float]]:
        from distributed import as_completed

        futures = self.client.map(execute_trial, list(trials), key=[f"trial-{t.key}" for t in trials],
                                  pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            with self.client.as_current():
                done = as_completed(futures)
            for fut in done:
                i = index[fut.key]
                try:
                    result, wall = fut.result()
                except Exception as exc:
                    raise TrialError(f"trial {trials[i].study}/{trials[i].label} seed {trials[i].seed} "
                                     f"failed: {type(exc).__name__}: {exc}") from exc
                yield i, result, wall
        finally:
            self.client.cancel(futures)


def _qp_solver_build() -> str:
    """This process's QP solver build (a module-level function: Dask workers call their own)."""
    from ..control.mpc import qp_solver_build

    return qp_solver_build()


def _npy_disabled_features() -> str | None:
    return os.environ.get("NPY_DISABLE_CPU_FEATURES")


def make_executor(workers: int | None = None, scheduler: str | None = None) -> Executor:
    """Local worker processes (default: one per core; also for 1, so every trial runs under
    :func:`deterministic_env`) or a Dask scheduler."""
    if scheduler:
        return DaskExecutor(scheduler)
    if workers is None:
        workers = os.cpu_count() or 1
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    return ProcessExecutor(workers)


def run_trials(trials: Sequence[Trial], store: TrialStore, executor: Executor, *, progress: bool = True,
               desc: str = "trials", stats: RunStats | None = None) -> list[dict[str, Any]]:
    """Results of ``trials`` in their order: loaded from ``store`` when finished, else computed and stored.

    Each computed result is stored the moment it arrives, so an interrupted run keeps everything finished.
    Duplicate trials (same key) are computed once. ``stats`` (if given) is incremented.
    """
    from tqdm import tqdm

    stats = stats if stats is not None else RunStats()
    keys = [t.key for t in trials]
    results: dict[str, dict[str, Any]] = {}
    todo: list[Trial] = []
    claimed: set[str] = set()
    for t, k in zip(trials, keys, strict=True):
        if k in results or k in claimed:
            continue
        r = store.load(k)
        if r is not None:
            results[k] = r
            stats.loaded += 1
        else:
            claimed.add(k)
            todo.append(t)
    if todo:
        bar = tqdm(total=len(todo), desc=desc, file=sys.stderr, disable=not progress, leave=False,
                   mininterval=0.5, unit="trial")
        try:
            for i, result, wall in executor.run(todo):
                store.save(todo[i], result, wall)
                results[todo[i].key] = result
                stats.computed += 1
                stats.compute_wall_s += wall
                bar.update(1)
        finally:
            bar.close()
    return [results[k] for k in keys]
