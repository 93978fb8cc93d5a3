"""Eight-lane float32 loads and stores for numba kernels, as LLVM intrinsics.

numba compiles with LLVM's SLP vectoriser off, and its loop vectoriser turns a short loop of
variable length into a vector loop plus two epilogues whose exits mispredict on every run: in the
sky MLEM passes that per-run overhead, not the matrix stream, was the cost. These helpers emit one
unaligned 8-wide load / multiply / store each, so a loop over fixed blocks of 8 values is a
straight vector loop. The matrix operand ``a`` may be float32, uint16, or a (uint16, uint8) pair
of arrays holding 24-bit words (stored values in steps of the event's peak: half or three
quarters of the memory stream; converted to float32 in registers). Offsets may be
any integer type (unsigned ones are zero-extended: uint16 block pixels). No bounds checks: the
callers keep every block inside its arrays.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

LANES = 8
_V8 = ir.VectorType(ir.FloatType(), LANES)
_V8_U16 = ir.VectorType(ir.IntType(16), LANES)
_V8_U8 = ir.VectorType(ir.IntType(8), LANES)
_V8_I32 = ir.VectorType(ir.IntType(32), LANES)
_FAST = ("fast",)


def _block_ptr(context, builder, array_type, array, index, index_type, vector):
    data = context.make_array(array_type)(context, builder, array).data
    offset = context.cast(builder, index, index_type, types.intp)
    return builder.bitcast(builder.gep(data, [offset], inbounds=True), vector.as_pointer())


def _load_values(context, builder, array_type, array, index, index_type):
    """Eight values of ``array`` from ``index`` as <8 x float> (uint16 converted; a (uint16,
    uint8) pair of arrays is one 24-bit word per value, high and low, exact in float32)."""
    if isinstance(array_type, types.BaseTuple):
        high_type, low_type = array_type.types
        high = builder.extract_value(array, 0)
        low = builder.extract_value(array, 1)
        ph = _block_ptr(context, builder, high_type, high, index, index_type, _V8_U16)
        pl = _block_ptr(context, builder, low_type, low, index, index_type, _V8_U8)
        shift = ir.Constant(_V8_I32, [ir.Constant(ir.IntType(32), 8)] * LANES)
        word = builder.or_(
            builder.shl(builder.zext(builder.load(ph, align=2), _V8_I32), shift),
            builder.zext(builder.load(pl, align=1), _V8_I32),
        )
        return builder.sitofp(word, _V8)
    if array_type.dtype == types.uint16:
        ptr = _block_ptr(context, builder, array_type, array, index, index_type, _V8_U16)
        return builder.uitofp(builder.load(ptr, align=2), _V8)
    ptr = _block_ptr(context, builder, array_type, array, index, index_type, _V8)
    return builder.load(ptr, align=4)


def _check(arrays, values=None) -> None:
    for a in arrays:
        if not (isinstance(a, types.Array) and a.ndim == 1 and a.dtype == types.float32):
            raise TypeError(f"simd helpers take 1-d float32 arrays, not {a}")
    if values is None:
        return
    if isinstance(values, types.BaseTuple):
        ok = len(values) == 2 and all(
            isinstance(a, types.Array) and a.ndim == 1 and a.dtype == d
            for a, d in zip(values.types, (types.uint16, types.uint8), strict=True)
        )
    else:
        ok = (
            isinstance(values, types.Array)
            and values.ndim == 1
            and values.dtype in (types.float32, types.uint16)
        )
    if not ok:
        raise TypeError(
            f"simd matrix values must be 1-d float32, uint16 or (uint16, uint8), not {values}"
        )


def _check_offsets(*offsets) -> None:
    for o in offsets:
        if not isinstance(o, types.Integer):
            raise TypeError(f"simd offsets must be integers, not {o}")


@intrinsic
def mul8(typingctx, out, o, a, ia, b, ib):
    """out[o:o+8] = a[ia:ia+8] * b[ib:ib+8] (``a``: see the module doc)."""
    _check((out, b), a)
    _check_offsets(o, ia, ib)

    def codegen(context, builder, sig, args):
        t = sig.args
        po = _block_ptr(context, builder, t[0], args[0], args[1], t[1], _V8)
        va = _load_values(context, builder, t[2], args[2], args[3], t[3])
        pb = _block_ptr(context, builder, t[4], args[4], args[5], t[5], _V8)
        product = builder.fmul(va, builder.load(pb, align=4), flags=_FAST)
        builder.store(product, po, align=4)
        return context.get_dummy_value()

    return types.void(out, o, a, ia, b, ib), codegen


@intrinsic
def axpy8(typingctx, out, o, a, ia, w):
    """out[o:o+8] += a[ia:ia+8] * w (``a``: see the module doc; w a float32 scalar)."""
    _check((out,), a)
    _check_offsets(o, ia)
    if w != types.float32:
        raise TypeError(f"axpy8 takes a float32 weight, not {w}")

    def codegen(context, builder, sig, args):
        t = sig.args
        po = _block_ptr(context, builder, t[0], args[0], args[1], t[1], _V8)
        va = _load_values(context, builder, t[2], args[2], args[3], t[3])
        splat = ir.Constant(_V8, ir.Undefined)
        for k in range(LANES):
            splat = builder.insert_element(splat, args[4], ir.Constant(ir.IntType(32), k))
        scaled = builder.fmul(va, splat, flags=_FAST)
        builder.store(builder.fadd(builder.load(po, align=4), scaled, flags=_FAST), po, align=4)
        return context.get_dummy_value()

    return types.void(out, o, a, ia, w), codegen


@intrinsic
def at(typingctx, array, index):
    """array[index] without numba's negative-index wrap (a sign test and a select per load in
    the block loops: about half their scalar instructions) and without a bounds check."""
    if not (isinstance(array, types.Array) and array.ndim == 1):
        raise TypeError(f"at takes a 1-d array, not {array}")
    _check_offsets(index)

    def codegen(context, builder, sig, args):
        data = context.make_array(sig.args[0])(context, builder, args[0]).data
        offset = context.cast(builder, args[1], sig.args[1], types.intp)
        return builder.load(builder.gep(data, [offset], inbounds=True))

    return array.dtype(array, index), codegen
