"""Calling a compiled plant step by its address from inside the compiled flight-controller loop.

A plant backend of kind ``NATIVE`` (:mod:`.backends`) hands the loop the address of a C-ABI function::

    void step(double *P, int64 n_P, double *x, double *duty, double *f_ext, double *tau_ext, double *wind,
              double dt_s, int64 ctx)

(a numba ``@cfunc``, a function of a C library, or one that calls MuJoCo's ``mj_step``) and an opaque context
(e.g. the address of its model and data). The call goes through :func:`call_plant_step`, an LLVM indirect call
on an address that is an ordinary run-time integer: nothing is baked into the loop, so the loop stays in
numba's on-disk cache (a ctypes function or a numba dispatcher passed as an argument would be compiled anew in
every process, or not cached at all).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

#: numba signature of a native plant step (for ``numba.cfunc``)
NATIVE_STEP_SIGNATURE = types.void(types.CPointer(types.float64), types.int64, types.CPointer(types.float64),
                                   types.CPointer(types.float64), types.CPointer(types.float64),
                                   types.CPointer(types.float64), types.CPointer(types.float64), types.float64,
                                   types.int64)


@intrinsic
def call_plant_step(typingctx, fn_addr, P, x, duty, f_ext, tau_ext, wind, dt_s, ctx):
    """``fn_addr(P, len(P), x, duty, f_ext, tau_ext, wind, dt_s, ctx)`` for 1-d float64 arrays that are
    contiguous (whole arrays or unit-stride slices: the callee gets their data pointers); ``fn_addr`` and ``ctx``
    are int64."""
    for a in (P, x, duty, f_ext, tau_ext, wind):
        if not (isinstance(a, types.Array) and a.ndim == 1 and a.dtype == types.float64):
            return None
    if not (isinstance(fn_addr, types.Integer) and isinstance(ctx, types.Integer)):
        return None
    sig = types.void(fn_addr, P, x, duty, f_ext, tau_ext, wind, dt_s, ctx)

    def codegen(context, builder, signature, args):
        addr, ap, ax, ad, af, at, aw, adt, actx = args
        dptr = ir.DoubleType().as_pointer()
        i64 = ir.IntType(64)
        fnty = ir.FunctionType(ir.VoidType(), [dptr, i64, dptr, dptr, dptr, dptr, dptr, ir.DoubleType(), i64])
        fn = builder.inttoptr(addr, fnty.as_pointer())
        arrs = [context.make_array(t)(context, builder, v)
                for t, v in zip(signature.args[1:7], (ap, ax, ad, af, at, aw), strict=True)]
        n_p = builder.extract_value(arrs[0].shape, 0)
        builder.call(fn, [arrs[0].data, n_p, *(a.data for a in arrs[1:]), adt, actx])
        return context.get_dummy_value()

    return sig, codegen
