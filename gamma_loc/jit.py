"""numba builds shared by the kernels of every stage (bottom layer: imports numba only)."""

from __future__ import annotations

import types

from numba import njit


def serial_and_parallel(kernel, **options) -> dict:
    """``{True: parallel, False: serial}`` cached numba builds of a kernel that loops with
    prange (waking the second thread costs milliseconds on a busy machine: small problems run
    serially).

    The parallel build is of a copy of the function under another ``__qualname__``: numba's
    cache file is named after the qualified name and its index key holds the signature but
    not ``parallel``, so two builds of one function shared one cache entry and, from the
    second process on, the "parallel" build ran the serial code (one core busy)."""
    twin = types.FunctionType(
        kernel.__code__, kernel.__globals__, kernel.__name__, kernel.__defaults__,
        kernel.__closure__,
    )  # fmt: skip
    twin.__qualname__ = kernel.__qualname__ + "_parallel"
    twin.__doc__ = kernel.__doc__
    return {
        True: njit(cache=True, parallel=True, **options)(twin),
        False: njit(cache=True, parallel=False, **options)(kernel),
    }
