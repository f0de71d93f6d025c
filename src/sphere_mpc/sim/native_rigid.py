"""The numba rigid body as a ``NATIVE`` plant step (``sim.native`` contract), for :class:`.backends.NativeRigidBody`.

Its own module because a ``cfunc`` compiles (or loads from numba's cache) when it is defined: only code that
asks for this backend pays for it.
"""

from __future__ import annotations

import numba
import numpy as np

from ..model.plant import N_STATE, rk4_step
from .native import NATIVE_STEP_SIGNATURE


@numba.cfunc(NATIVE_STEP_SIGNATURE, cache=True, error_model="numpy")
def native_rigid_step(P, n_p, x, duty, f_ext, tau_ext, wind, dt, ctx):  # pragma: no cover (compiled)
    work = np.empty((6, N_STATE))
    rk4_step(numba.carray(P, (n_p,)), numba.carray(x, (N_STATE,)), numba.carray(duty, (4,)),
             numba.carray(f_ext, (3,)), numba.carray(tau_ext, (3,)), numba.carray(wind, (3,)), dt, work)
