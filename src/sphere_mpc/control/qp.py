"""The QP solver's lifecycle: DAQP (dense dual active set) models set up once, warm-updated, their status.

Each :class:`DaqpModels` key holds one persistent ``daqp.Model``: ``setup`` (which factors the Hessian) runs on
the key's first solve only; every later solve ``update``s the changed data (``f``, bounds, ``A``) and
warm-starts from the previous active set. :meth:`DaqpModels.reset` empties each model's working set once
without refactoring. A model whose solve failed is dropped, so the next cycle starts cold.

``daqp_build`` / ``qp_solver_build`` probe which DAQP binary runs (it changes the last bits of every result).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from enum import StrEnum

import numpy as np

from ..solver_build import daqp  # refuses a DAQP build this CPU cannot run (SIGILL)


class QpStatus(StrEnum):
    """The status of an MPC solve: DAQP's exit flag, or why no QP was solved; a ``str`` enum, so it compares equal
    to the old status strings. The free text of a failure (which solver exception, how long a time-out) is
    :attr:`~.mpc.MpcResult.detail`."""

    OPTIMAL = "optimal"  # flag 1
    SOFT_OPTIMAL = "soft-optimal"  # flag 2: optimal with soft constraints violated
    INFEASIBLE = "infeasible"
    CYCLING = "cycling"
    UNBOUNDED = "unbounded"
    ITERATION_LIMIT = "iteration-limit"
    NONCONVEX = "nonconvex"
    OVERDETERMINED_INITIAL_SET = "overdetermined-initial-set"
    TIME_LIMIT = "time-limit"
    # no QP solved (or its solution refused)
    NON_FINITE_INPUT = "non-finite input"
    NON_FINITE_SOLUTION = "non-finite solution"
    SOLVER_EXCEPTION = "solver exception"
    NOT_POSITIVE_DEFINITE = "hessian not positive definite"
    SINGULAR_FACTOR = "hessian factor singular"
    UNKNOWN_FLAG = "unknown solver flag"
    TIME_OUT = "time-out"  # the whole controller step missed mpc.max_solve_time_s

    @property
    def ok(self) -> bool:
        """True for the flags accepted as a solution (1 optimal, 2 optimal with soft constraints violated)."""
        return self in (QpStatus.OPTIMAL, QpStatus.SOFT_OPTIMAL)


_FLAG_STATUS = {1: QpStatus.OPTIMAL, 2: QpStatus.SOFT_OPTIMAL, -1: QpStatus.INFEASIBLE, -2: QpStatus.CYCLING,
                -3: QpStatus.UNBOUNDED, -4: QpStatus.ITERATION_LIMIT, -5: QpStatus.NONCONVEX,
                -6: QpStatus.OVERDETERMINED_INITIAL_SET, -7: QpStatus.TIME_LIMIT}
_OK_FLAGS = (1, 2)


def qp_status(flag: int) -> QpStatus:
    """The :class:`QpStatus` of DAQP exit flag ``flag``."""
    return _FLAG_STATUS.get(flag, QpStatus.UNKNOWN_FLAG)


class QpFailure:
    """A failed solve: its status, a line of detail and DAQP's iteration count when it got that far."""

    __slots__ = ("status", "detail", "iterations")

    def __init__(self, status: QpStatus, detail: str = "", iterations: int | None = None) -> None:
        self.status, self.detail, self.iterations = status, detail, iterations


class DaqpModels:
    """Persistent DAQP models by key (one per QP structure); see the module docstring."""

    def __init__(self, iter_limit: int = 1000) -> None:
        self.iter_limit = iter_limit
        self._models: dict[str, daqp.Model] = {}
        self._cold: set[str] = set()  # models whose next solve starts from an empty working set (reset)

    def reset(self) -> None:
        """Drop the warm starts: each model's next solve starts from an empty working set. The models and their
        factorisations are kept."""
        self._cold = set(self._models)

    def solve(self, key: str, setup: Callable[[daqp.Model], tuple], update: Callable[[daqp.Model], object],
              sense0: np.ndarray) -> tuple[np.ndarray, float, int, dict] | QpFailure:
        """Solve with model ``key``: ``setup(model)`` on first use, ``update(model)`` on every later solve (after
        :meth:`reset` its working set is emptied once by the constraint types ``sense0`` it was set up with).
        Returns ``(x, fval, flag, info)`` (``fval`` DAQP's objective ``x'Hx/2 + f'x``), or a :class:`QpFailure`;
        a model that failed is dropped so that the next solve starts cold. Never raises on solver trouble."""
        solver = self._models.get(key)
        try:
            if solver is None:
                solver = daqp.Model()
                flag, _ = setup(solver)
                if flag < 0:
                    return QpFailure(QpStatus.SOLVER_EXCEPTION, f"setup failed, DAQP flag {flag}")
                solver.settings = {"iter_limit": self.iter_limit}
                self._models[key] = solver
            else:
                update(solver)
                if key in self._cold:
                    solver.update(sense=sense0)
                    self._cold.discard(key)
            x, fval, flag, info = solver.solve()
        except Exception as exc:  # noqa: BLE001 - any solver exception becomes a failed result
            self._models.pop(key, None)
            return QpFailure(QpStatus.SOLVER_EXCEPTION, str(exc))
        x = np.asarray(x)
        if flag not in _OK_FLAGS or not math.isfinite(x.dot(x)):
            self._models.pop(key, None)
            status = QpStatus.NON_FINITE_SOLUTION if flag in _OK_FLAGS else qp_status(flag)
            return QpFailure(status, f"DAQP flag {flag}", int(info.get("iterations", 0)))
        return x, fval, flag, info


def daqp_build(path: str | None = None) -> str:
    """``"x86-64-v3"`` when the DAQP extension was compiled with ``-march=x86-64-v3`` (``make`` rebuilds it so
    when the CPU has it; the flags are recorded in the binary by ``-frecord-gcc-switches``, see
    tools/build-daqp-for-host), else ``"generic"`` (PyPI's wheel); ``"unknown"`` if unreadable."""
    if path is None:
        path = daqp.__file__
    try:
        with open(path, "rb") as fh:
            return "x86-64-v3" if b"-march=x86-64-v3" in fh.read() else "generic"
    except OSError:
        return "unknown"


@functools.cache
def qp_solver_build() -> str:
    """``"daqp VERSION BUILD"``: the solver binary behind every MPC result (its build changes the last bits).
    Cached: it reads the extension's file, and a process cannot swap the extension it has loaded."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        ver = version("daqp")
    except PackageNotFoundError:
        ver = "?"
    return f"daqp {ver} {daqp_build()}"
