"""gamma_loc.jit.serial_and_parallel: the parallel build stays parallel across processes.

numba names a cache entry after the function's qualified name and keys it by signature, not by
``parallel``: two plain builds of one function shared an entry, and a later process loaded the
serial code for the "parallel" build (one core busy) or crashed. The test compiles the serial
build first in one process, then runs the parallel one from the same cache in another.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import textwrap

import pytest

KERNEL = textwrap.dedent(
    """
    import json, sys
    import numba
    import numpy as np
    from numba import prange
    from gamma_loc.jit import serial_and_parallel

    def _thread_ids_py(out):
        for i in prange(out.size):
            out[i] = numba.get_thread_id()

    BUILDS = serial_and_parallel(_thread_ids_py)
    out = np.zeros(4096, np.int64)
    BUILDS[sys.argv[1] == "parallel"](out)
    print(json.dumps(sorted(set(out.tolist()))))
    """
)


def _thread_ids(script, cache_dir, which: str) -> list[int]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir), NUMBA_NUM_THREADS="2")
    done = subprocess.run(
        [sys.executable, str(script), which], env=env, capture_output=True, text=True,
        timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_parallel_build_runs_on_two_threads_after_the_serial_one_was_cached(tmp_path):
    script = tmp_path / "kernel_module.py"
    script.write_text(KERNEL)
    cache = tmp_path / "numba_cache"
    assert _thread_ids(script, cache, "serial") == [0]
    # A fresh process: the parallel build now comes from the cache. (Not the serial build
    # again: numba.get_thread_id in serial code loaded from a cache reads an uninitialised
    # threading layer and crashes, a limit of this probe, not of the kernels.)
    assert _thread_ids(script, cache, "parallel") == [0, 1]


@pytest.mark.parametrize(
    "module, names",
    [
        ("gamma_loc.imaging.mlem", ["_em_pass", "_em_pass_float", "_fill_exact", "_fill_exact_q16",
                                    "_fill_exact_q24", "_count_all", "_fill_all"]),
        ("gamma_loc.system_model.near_field", ["_epv", "_ts"]),
        ("gamma_loc.mapping.mlem3d.mlem", ["_em_pass", "_dense_pass", "_stored_pass",
                                          "_matrix_pass"]),
    ],
)  # fmt: skip
def test_every_serial_and_parallel_kernel_pair_has_two_cache_entries(module, names):
    mod = importlib.import_module(module)
    for name in names:
        builds = getattr(mod, name)
        assert builds[True].py_func.__qualname__ != builds[False].py_func.__qualname__, name
        assert builds[True].targetoptions.get("parallel") is True, name
