"""Four adjacent values of a row added at once: the force loop's adds into the bodies.

A pair adds its force, torques and dissipative parts to both bodies' rows.
Written as scalars, each value is a load, an add and a store; the compiler
does not join them into vector instructions (LLVM's SLP vectorizer, off in
numba, slowed the engine as a whole).  :func:`add4`, :func:`sub4` and
:func:`add_sub4` add four adjacent values as one ``<4 x double>`` load, add
and store.  Each of the four sums is the same IEEE operation on the same
operands as a scalar add, so results are the same bit for bit.
:func:`copy4` copies four adjacent values of a body's row (the pair's
inputs) the same way.
"""

from __future__ import annotations

import llvmlite.ir as ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

_V4 = ir.VectorType(ir.DoubleType(), 4)


def _is_rows(dst):
    return isinstance(dst, types.Array) and dst.ndim == 2 and dst.layout == "C" and dst.dtype == types.float64


def _is_values(src):
    return isinstance(src, types.Array) and src.ndim == 1 and src.layout == "C" and src.dtype == types.float64


def _integers(*ts):
    return all(isinstance(t, types.Integer) for t in ts)


def item_pointer(context, builder, aryty, ary, inds, indtys):
    """Pointer to ary[inds] in an intrinsic's code (indices of types indtys; no
    wraparound, no bounds check)."""
    a = context.make_array(aryty)(context, builder, ary)
    inds = [context.cast(builder, v, t, types.intp) for v, t in zip(inds, indtys)]
    return cgutils.get_item_pointer2(context, builder, data=a.data,
                                     shape=cgutils.unpack_tuple(builder, a.shape),
                                     strides=cgutils.unpack_tuple(builder, a.strides),
                                     layout=aryty.layout, inds=inds, wraparound=False, boundscheck=False)


def _pointer(context, builder, aryty, ary, inds, indtys):
    """``<4 x double>*`` at ary[inds] (:func:`item_pointer`)."""
    return builder.bitcast(item_pointer(context, builder, aryty, ary, inds, indtys), _V4.as_pointer())


def _update(builder, ptr, s, op):
    """*ptr = *ptr op s (op: the IR builder's fadd or fsub)."""
    builder.store(op(builder.load(ptr, align=8), s), ptr, align=8)


def _one_row(name):
    """The intrinsic ``dst[i, k:k+4] op= src[o:o+4]`` (op: fadd or fsub)."""

    def typer(typingctx, dst, i, k, src, o):
        if not (_is_rows(dst) and _is_values(src) and _integers(i, k, o)):
            return None

        def codegen(context, builder, signature, args):
            dty, ity, kty, sty, oty = signature.args
            pd = _pointer(context, builder, dty, args[0], args[1:3], (ity, kty))
            ps = _pointer(context, builder, sty, args[3], args[4:5], (oty,))
            _update(builder, pd, builder.load(ps, align=8), getattr(builder, name))
            return context.get_dummy_value()

        return types.void(dst, i, k, src, o), codegen

    return typer


add4 = intrinsic(_one_row("fadd"))
add4.__doc__ = "``dst[i, k:k+4] += src[o:o+4]`` (C-contiguous float64 arrays: dst 2-D, src 1-D)."
sub4 = intrinsic(_one_row("fsub"))
sub4.__doc__ = "``dst[i, k:k+4] -= src[o:o+4]`` (as :func:`add4`)."


@intrinsic
def add_sub4(typingctx, dst, i, j, k, src, o):
    """``dst[i, k:k+4] += s`` and ``dst[j, k:k+4] -= s``, s = src[o:o+4] read once
    (i != j: a pair's two bodies; as :func:`add4`)."""
    if not (_is_rows(dst) and _is_values(src) and _integers(i, j, k, o)):
        return None

    def codegen(context, builder, signature, args):
        dty, ity, jty, kty, sty, oty = signature.args
        pi = _pointer(context, builder, dty, args[0], (args[1], args[3]), (ity, kty))
        pj = _pointer(context, builder, dty, args[0], (args[2], args[3]), (jty, kty))
        s = builder.load(_pointer(context, builder, sty, args[4], args[5:6], (oty,)), align=8)
        _update(builder, pi, s, builder.fadd)
        _update(builder, pj, s, builder.fsub)
        return context.get_dummy_value()

    return types.void(dst, i, j, k, src, o), codegen


@intrinsic
def copy4(typingctx, dst, o, src, i, k):
    """``dst[o:o+4] = src[i, k:k+4]`` (as :func:`add4`, the roles swapped)."""
    if not (_is_values(dst) and _is_rows(src) and _integers(o, i, k)):
        return None

    def codegen(context, builder, signature, args):
        dty, oty, sty, ity, kty = signature.args
        pd = _pointer(context, builder, dty, args[0], args[1:2], (oty,))
        ps = _pointer(context, builder, sty, args[2], args[3:5], (ity, kty))
        builder.store(builder.load(ps, align=8), pd, align=8)
        return context.get_dummy_value()

    return types.void(dst, o, src, i, k), codegen
