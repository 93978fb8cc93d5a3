"""Benchmark ``mc_photons_per_s_per_core`` (DESIGN.md section 8: >= 1e6 photons/s/core).

The workload is the simulator's own: Cs-137 (661.7 keV) photons from a point source 1 m in front
of the crystal's 2 x 2 cm face, emitted into the cone subtending the crystal's bounding sphere,
transported through the crystal with the detector response (about half of them miss the box, as
they do in :class:`gamma_loc.sim.camera.CameraSimulator`). Ours is the single-threaded numba
kernel with the default physics (electron transport on); the reference is the plain-numpy
transport of :mod:`gamma_loc.sim.reference` on the same photon count, source and tables, which
is the point-deposit model (no electron tracks: less work than ours). The note also gives the
rate per photon that entered the crystal and the kernel's own point-deposit rate.

Times are the CPU time of the calling thread (``time.thread_time``), medians over repeats after
a warm-up call: "per core" is per CPU-second, which stays meaningful on a machine shared with
other jobs, where wall time mostly measures the queue.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np

from gamma_loc.eval.bench import Benchmark, BenchResult
from gamma_loc.sim import reference
from gamma_loc.sim import transport as tr
from gamma_loc.sim.camera import (
    BOUNDING_RADIUS_M,
    POINT_DEPOSIT,
    DetectorResponse,
    crystal_tables,
)

CS137_KEV = 661.657
TARGET = 1e6


def cpu_median_time(fn: Callable[[], object], repeats: int = 5, warmup: int = 1) -> float:
    """Median CPU time (s) of ``fn()`` on this thread after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.thread_time()
        fn()
        times.append(time.thread_time() - t0)
    return statistics.median(times)


def _workload(quick: bool):
    n = 200_000 if quick else 1_000_000
    src = np.array([0.0, 0.0, 1.0])
    cos_alpha = float(np.sqrt(1.0 - (BOUNDING_RADIUS_M / 1.0) ** 2))
    return n, src, cos_alpha, DetectorResponse().as_array(), crystal_tables().args()


def run_mc(quick: bool = False) -> BenchResult:
    n, src, cos_alpha, resp, tables = _workload(quick)
    out = tr.new_outputs(n, 2 * n + 4 * tr.MAX_PIXELS_PER_EVENT)
    line_e, line_cdf = np.array([CS137_KEV]), np.array([1.0])
    entered = []
    resp_point = DetectorResponse().as_array(POINT_DEPOSIT)

    def point() -> None:
        tr.run_point_source(n, 12345, src, cos_alpha, line_e, line_cdf, *tables, resp_point, out)

    def ours() -> None:
        counts = tr.run_point_source(
            n, 12345, src, cos_alpha, line_e, line_cdf, *tables, resp, out
        )
        entered.append(counts[3])

    rng = np.random.default_rng(1)

    def ref() -> None:
        reference.transport_point_source(n, src, cos_alpha, CS137_KEV, rng, tables, resp)

    repeats = 3 if quick else 5
    t_ours = cpu_median_time(ours, repeats=repeats, warmup=1)
    t_ref = cpu_median_time(ref, repeats=max(1, repeats // 2), warmup=0)
    t_point = cpu_median_time(point, repeats=repeats, warmup=1)
    frac_in = entered[-1] / n
    return BenchResult(
        name="mc_photons_per_s_per_core",
        value=n / t_ours,
        unit="1/s",
        reference_value=n / t_ref,
        target=TARGET,
        note=(
            f"{n} Cs-137 photons into the cone at 1 m, {frac_in:.1%} enter the crystal; "
            "CPU time of one thread; "
            f"per entering photon {frac_in * n / t_ours:.3g}/s "
            f"(numpy {frac_in * n / t_ref:.3g}/s); point-deposit kernel {n / t_point:.3g}/s; "
            "reference = numpy point-deposit model"
        ),
    )


BENCHMARKS = [Benchmark("mc_photons_per_s_per_core", run_mc)]
