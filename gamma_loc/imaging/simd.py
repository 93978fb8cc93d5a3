"""Eight-lane float32 loads and stores for numba kernels, as LLVM intrinsics.

numba compiles with LLVM's SLP vectoriser off, and its loop vectoriser turns a short loop of
variable length into a vector loop plus two epilogues whose exits mispredict on every run: in the
sky MLEM passes that per-run overhead, not the matrix stream, was the cost. These helpers emit one
unaligned 8-wide load / multiply / store each, so a loop over fixed blocks of 8 values is a
straight vector loop. No bounds checks: the callers keep every block inside its arrays.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

LANES = 8
_V8 = ir.VectorType(ir.FloatType(), LANES)
_FAST = ("fast",)


def _block_ptr(context, builder, array_type, array, index):
    data = context.make_array(array_type)(context, builder, array).data
    return builder.bitcast(builder.gep(data, [index], inbounds=True), _V8.as_pointer())


def _check(*arrays) -> None:
    for a in arrays:
        if not (isinstance(a, types.Array) and a.ndim == 1 and a.dtype == types.float32):
            raise TypeError(f"simd helpers take 1-d float32 arrays, not {a}")


@intrinsic
def mul8(typingctx, out, o, a, ia, b, ib):
    """out[o:o+8] = a[ia:ia+8] * b[ib:ib+8]."""
    _check(out, a, b)

    def codegen(context, builder, sig, args):
        po = _block_ptr(context, builder, sig.args[0], args[0], args[1])
        pa = _block_ptr(context, builder, sig.args[2], args[2], args[3])
        pb = _block_ptr(context, builder, sig.args[4], args[4], args[5])
        product = builder.fmul(builder.load(pa, align=4), builder.load(pb, align=4), flags=_FAST)
        builder.store(product, po, align=4)
        return context.get_dummy_value()

    return types.void(out, o, a, ia, b, ib), codegen


@intrinsic
def axpy8(typingctx, out, o, a, ia, w):
    """out[o:o+8] += a[ia:ia+8] * w (w a float32 scalar)."""
    _check(out, a)
    if w != types.float32:
        raise TypeError(f"axpy8 takes a float32 weight, not {w}")

    def codegen(context, builder, sig, args):
        po = _block_ptr(context, builder, sig.args[0], args[0], args[1])
        pa = _block_ptr(context, builder, sig.args[2], args[2], args[3])
        splat = ir.Constant(_V8, ir.Undefined)
        for k in range(LANES):
            splat = builder.insert_element(splat, args[4], ir.Constant(ir.IntType(32), k))
        scaled = builder.fmul(builder.load(pa, align=4), splat, flags=_FAST)
        builder.store(builder.fadd(builder.load(po, align=4), scaled, flags=_FAST), po, align=4)
        return context.get_dummy_value()

    return types.void(out, o, a, ia, w), codegen
