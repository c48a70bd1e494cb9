"""A cache hint for the compiled kernels: fetch a body's row before it is read.

The force loop reads the rows of each pair's partner j; in a large target
those reads miss the cache.  :func:`prefetch_at` asks the processor to load
the cache line of a value a few pairs ahead (LLVM's ``llvm.prefetch``),
:func:`prefetch_row` that of a row's first value.  It is a hint only: it
reads and changes nothing, so results are the same bit for bit.
"""

from __future__ import annotations

import llvmlite.ir as ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from .simd import item_pointer


@intrinsic
def prefetch_at(typingctx, arr, i, k):
    """Hint the cache line of ``arr[i, k]`` (a 2-D array, i and k integers) into the cache."""
    if not (isinstance(arr, types.Array) and arr.ndim == 2 and isinstance(i, types.Integer)
            and isinstance(k, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        aryty, ity, kty = signature.args
        ptr = item_pointer(context, builder, aryty, args[0], args[1:3], (ity, kty))
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]),
                                            "llvm.prefetch.p0i8")
        # read (0), high temporal locality (3), data cache (1)
        builder.call(fn, [builder.bitcast(ptr, i8p), ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return types.void(arr, i, k), codegen


@njit(cache=True, inline="always")
def prefetch_row(arr, i):
    """Hint the cache line of ``arr[i, 0]`` (a 2-D array, i an integer) into the cache."""
    prefetch_at(arr, i, 0)
