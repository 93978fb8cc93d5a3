"""Benchmark ``map_update_3p4M_voxels``: one Algorithm 1 dwell update of a 15 m cube at 10 cm.

Ours: :meth:`VoxelGrid.update` (eq. 2 + projection + Algorithm 1, numba, float32). Reference:
:func:`gamma_loc.mapping.occupancy.kernels.reference_update`, the same update in plain numpy
(meshgrid of centres, rotation, ``SkyGrid.sample``, ``np.where``), on the same map, image and pose.

``map_update_3p4M_voxels_one_busy_core``: the same two timings while one other CPU-bound
process (a Python busy loop, started before and stopped after the timed region) runs: the
DESIGN target holds "with the machine loaded".
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from collections.abc import Iterator

import numba
import numpy as np

from gamma_loc.eval.bench import Benchmark, BenchResult, median_time
from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.mapping.occupancy import kernels
from gamma_loc.mapping.occupancy.algorithm1 import occupancy_image
from gamma_loc.mapping.occupancy.grid import VoxelGrid

NAME = "map_update_3p4M_voxels"
NAME_BUSY = "map_update_3p4M_voxels_one_busy_core"
TARGET_S = 0.05  # DESIGN.md section 8


def _blob_image(grid: SkyGrid, rng: np.random.Generator) -> np.ndarray:
    """An MLEM-like 2-deg sky image: one 10-deg peak over a noisy floor."""
    peak = grid.direction(0.7, 0.3)
    cosang = grid.directions @ peak
    img = 50.0 * np.exp(-(1.0 - cosang) / (1.0 - np.cos(np.radians(10.0)))) + rng.random(grid.size)
    return img.reshape(grid.shape).astype(np.float32)


def _setup() -> tuple[VoxelGrid, list[DwellImage]]:
    rng = np.random.default_rng(6)
    sky = SkyGrid.from_resolution(2.0)
    grid = VoxelGrid(np.array([[0.0, 0.0, 0.0], [15.0, 15.0, 15.0]]), 0.10)
    dwells = []
    for n in range(4):
        pose = make_pose([2.0 + 3.0 * n, 3.0 + n, 1.0], rpy_to_matrix(0.1 * n, -0.05 * n, 0.4 * n))
        dwells.append(
            DwellImage(
                n,
                "Cs-137",
                70.0 * n,
                70.0 * n + 60.0,
                pose,
                2000 - 100 * n,
                1500,
                _blob_image(sky, rng),
            )
        )
    grid.update(dwells[0])  # the map holds a first dwell; timed updates are t >= 2 updates
    return grid, dwells


@contextlib.contextmanager
def one_busy_core() -> Iterator[int]:
    """A child process that spins on one core until the block ends; yields its pid."""
    child = subprocess.Popen(
        [sys.executable, "-c", "print('busy', flush=True)\nwhile True: pass"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        if child.stdout is None or child.stdout.readline().strip() != "busy":
            raise RuntimeError("the busy-loop child did not start")
        yield child.pid
    finally:
        child.kill()
        child.wait()


def _busy_cpu_s(pid: int) -> float:
    """CPU seconds the child has used (utime + stime from /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run(quick: bool) -> BenchResult:
    return _measure(quick, NAME, contextlib.nullcontext(None))


def run_one_busy_core(quick: bool) -> BenchResult:
    return _measure(quick, NAME_BUSY, one_busy_core())


def _measure(quick: bool, name: str, load: contextlib.AbstractContextManager) -> BenchResult:
    grid, dwells = _setup()
    probe = dwells[1]
    base = grid.prob.copy()
    state = (grid.dwells, grid.total_counts, grid.total_time)

    def ours():
        # Undo the bookkeeping so that each call is the same t = 2 update of the same map.
        grid.prob[...] = base
        grid.dwells, grid.total_counts, grid.total_time = state
        grid.dwell_keys = grid.dwell_keys[:1]
        grid.camera_positions = grid.camera_positions[:1]
        return grid.update(probe)

    report = ours()  # the reference applies the very weights Algorithm 1 gave ours
    p_image = occupancy_image(probe.image, probe.counts)
    ref_prob = base.copy()

    def reference() -> None:
        ref_prob[...] = base
        kernels.reference_update(
            ref_prob,
            grid.axes,
            probe.camera_pose,
            p_image,
            grid.occupancy_threshold,
            report.alpha_c,
            report.alpha_t,
        )

    repeats = 3 if quick else 15
    with load as busy_pid:
        wall0, busy0 = time.perf_counter(), _busy_cpu_s(busy_pid) if busy_pid else 0.0
        # The copy-back of `base` (13.5 MB) is inside both timings; measure it to report it.
        copy_s = median_time(lambda: np.copyto(ref_prob, base), repeats=repeats)
        t_ours = median_time(ours, repeats=repeats, warmup=2)
        cpu0 = time.process_time()
        for _ in range(repeats):
            ours()
        cpu_ours = (time.process_time() - cpu0) / repeats  # all threads: robust to load
        t_ref = median_time(reference, repeats=1 if quick else 3, warmup=0)
        if busy_pid:
            share = (_busy_cpu_s(busy_pid) - busy0) / (time.perf_counter() - wall0)
    busy = f"; the busy child used {share:.2f} of a core meanwhile" if busy_pid else ""
    agree = float(np.mean(np.abs(ref_prob - grid.prob) <= 1e-3))
    return BenchResult(
        name=name,
        value=t_ours,
        unit="s",
        reference_value=t_ref,
        target=TARGET_S,
        note=(
            f"{grid.size} voxels, 2-deg image, {numba.get_num_threads()} numba threads, "
            f"{cpu_ours * 1e3:.1f} ms CPU per update (all threads); both timings include a "
            f"{copy_s * 1e3:.1f} ms map reset; voxels agreeing with the reference: "
            f"{agree:.5f}{busy}"
        ),
    )


BENCHMARKS = [Benchmark(NAME, run), Benchmark(NAME_BUSY, run_one_busy_core)]
