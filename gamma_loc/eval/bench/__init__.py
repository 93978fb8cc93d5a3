"""Benchmark framework for ``gamma-loc bench`` (DESIGN.md section 8).

Each benchmark times our implementation and a plain-numpy reference on the same data in the same
process and reports both; ``ratio`` is how many times better ours is. Benchmarks are not tests.

A benchmark module (listed in :data:`BENCHMARK_MODULES`) exposes ``BENCHMARKS``: a list of
:class:`Benchmark`. Its ``run(quick)`` returns a :class:`BenchResult`; use :func:`median_time` for
timings so that warm-up (numba JIT) stays outside the timed region.
"""

from __future__ import annotations

import importlib
import importlib.util
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

# Modules that contribute benchmarks; a module that does not exist yet is reported as not built.
BENCHMARK_MODULES: dict[str, str] = {
    "mlem_10k_cones_2deg_30it": "gamma_loc.eval.bench.sky_mlem",
    "map_update_3p4M_voxels": "gamma_loc.eval.bench.map_update",
    "map_update_3p4M_voxels_one_busy_core": "gamma_loc.eval.bench.map_update",
    "planner_decision": "gamma_loc.eval.bench.planner",
    "mc_photons_per_s_per_core": "gamma_loc.eval.bench.monte_carlo",
    "decoder_hits_per_s": "gamma_loc.eval.bench.decoder",
    "fit_update_10k_events": "gamma_loc.eval.bench.fit_update",
    "fit_update_100k_events": "gamma_loc.eval.bench.fit_update",
    "mlem3d_iteration_50k_events_64k_voxels": "gamma_loc.eval.bench.mlem3d",
    "mlem3d_update_10k_events": "gamma_loc.eval.bench.mlem3d",
    "mlem3d_update_30k_events": "gamma_loc.eval.bench.mlem3d",
    "mlem3d_update_100k_events": "gamma_loc.eval.bench.mlem3d",
    "mlem3d_update_300k_events": "gamma_loc.eval.bench.mlem3d",
}

LOWER_IS_BETTER = {"s", "ms"}


@dataclass
class BenchResult:
    name: str
    value: float
    unit: str
    reference_value: float
    target: float | None = None  # DESIGN.md target in the same unit, if any
    note: str = ""

    @property
    def ratio(self) -> float:
        """How many times better than the reference (> 1: ours is faster)."""
        if self.value <= 0 or self.reference_value <= 0:
            return float("nan")
        if self.unit in LOWER_IS_BETTER:
            return self.reference_value / self.value
        return self.value / self.reference_value

    @property
    def meets_target(self) -> bool | None:
        if self.target is None:
            return None
        if self.unit in LOWER_IS_BETTER:
            return self.value <= self.target
        return self.value >= self.target

    def as_dict(self) -> dict:
        d = asdict(self)
        d["ratio"] = self.ratio
        d["meets_target"] = self.meets_target
        return d


@dataclass
class Benchmark:
    name: str
    run: Callable[[bool], BenchResult]


def median_time(fn: Callable[[], object], repeats: int = 5, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` in seconds after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def available() -> dict[str, Benchmark | None]:
    """Every known benchmark by name; None where its module is not built yet."""
    found: dict[str, Benchmark | None] = {}
    for name, module_name in BENCHMARK_MODULES.items():
        found[name] = None
        if importlib.util.find_spec(module_name) is None:
            continue
        module = importlib.import_module(module_name)
        for bench in getattr(module, "BENCHMARKS", []):
            found[bench.name] = bench
    return found
