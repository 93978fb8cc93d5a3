"""Benchmark ``mlem_10k_cones_2deg_30it``: list-mode MLEM of 10,000 cones on the 2-deg 4pi grid.

Cones: 10,000 imaged Cs-137 events of the Monte Carlo camera (fixed seed), built once outside the
timings. Ours: system matrix (:func:`build_system_matrix`, its default 24-bit values) + 30
iterations (:func:`mlem`), numba. Reference: the same model in plain numpy - t_ij from
``arccos`` of the dot products in blocks of cones, kept where within the same cutoff, then 30
iterations of ``np.add.reduceat`` forward and ``np.bincount`` back projections - on the same
cones and sensitivity. Both timings include the system matrix. The note gives the CPU seconds
and the wall time of the build and of the iterations in one run, the float32, uint16 and old
uint8 values' figures, and the largest per-pixel relative difference of each image from the
reference (the contract: < 1e-4). ``quick`` runs 3 reference iterations and scales them to 30,
and compares images after 3 iterations (said in the note).
"""

from __future__ import annotations

import os
import time

import numba
import numpy as np

from gamma_loc.eval.bench import Benchmark, BenchResult, median_time
from gamma_loc.imaging.cones import ConeSet, build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.kinematics import klein_nishina
from gamma_loc.imaging.mlem import VALUE_DTYPE, build_system_matrix, mlem
from gamma_loc.imaging.selection import window_for_isotope
from gamma_loc.imaging.sensitivity import analytic_sensitivity
from gamma_loc.imaging.sky_grid import SkyGrid

NAME = "mlem_10k_cones_2deg_30it"
TARGET_S = 0.25  # DESIGN.md section 8 (issue 18)
N_CONES = 10_000
ITERATIONS = 30


def monte_carlo_cones(n: int = N_CONES, seed: int = 11) -> ConeSet:
    """``n`` cones of a 1 mCi Cs-137 source 1 m from the MC camera (a fixed direction)."""
    from gamma_loc.physics.isotopes import UCI_TO_BQ
    from gamma_loc.sim.camera import CameraSimulator
    from gamma_loc.sim.world import PointSource, World

    direction = np.array([0.55, -0.35, 0.76])
    direction /= np.linalg.norm(direction)
    world = World(sources=[PointSource("Cs-137", 1000.0 * UCI_TO_BQ, direction)])
    sim = CameraSimulator(world, seed)
    config = ImagingConfig()
    window = window_for_isotope("Cs-137", config)
    parts = []
    have = 0
    while have < n:
        hits, _ = sim.simulate(np.eye(4), 60.0)
        cones, _ = build_cones(hits, window, config)
        parts.append(cones)
        have += len(cones)
    cones = ConeSet.concatenate(parts)
    return cones.subset(np.arange(n))


def reference_system_matrix(
    cones: ConeSet, grid: SkyGrid, cutoff: float, block: int = 256
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR (row_ptr, cols int32, vals float32) of t_ij in plain numpy."""
    dirs = grid.directions
    theta = np.arccos(np.clip(cones.cos_theta, -1.0, 1.0))
    sigma = np.maximum(cones.sigma, 1e-4)
    cols_parts, vals_parts, counts = [], [], []
    for a in range(0, len(cones), block):
        b = min(a + block, len(cones))
        dot = np.clip(cones.axis[a:b] @ dirs.T, -1.0, 1.0)
        dth = np.arccos(dot) - theta[a:b, None]
        keep = np.abs(dth) <= cutoff * sigma[a:b, None]
        t = np.exp(-0.5 * (dth / sigma[a:b, None]) ** 2)
        t *= klein_nishina(cones.energy[a:b, None], dot)
        rows, cols = np.nonzero(keep)
        cols_parts.append(cols.astype(np.int32))
        vals_parts.append(t[rows, cols].astype(np.float32))
        counts.append(np.bincount(rows, minlength=b - a))
    row_ptr = np.concatenate([[0], np.cumsum(np.concatenate(counts))])
    return row_ptr, np.concatenate(cols_parts), np.concatenate(vals_parts)


def reference_mlem(
    row_ptr: np.ndarray,
    cols: np.ndarray,
    vals: np.ndarray,
    s: np.ndarray,
    omega: np.ndarray,
    iterations: int,
) -> np.ndarray:
    """Plain-numpy list-mode MLEM on a CSR t_ij; returns the image s * lambda."""
    n = row_ptr.size - 1
    row_of = np.repeat(np.arange(n), np.diff(row_ptr))
    lam = omega * n / float((s * omega).sum())
    starts = row_ptr[:-1]
    nonempty = np.diff(row_ptr) > 0
    for _ in range(iterations):
        prod = vals * lam[cols]
        f = np.zeros(n)
        f[nonempty] = np.add.reduceat(prod, starts[nonempty])
        inv = np.where(f > 0, 1.0 / np.where(f > 0, f, 1.0), 0.0)
        back = np.bincount(cols, weights=vals * inv[row_of], minlength=s.size)
        lam = np.where(s > 0, lam * back / np.where(s > 0, s, 1.0), 0.0)
    return lam * s


def run(quick: bool) -> BenchResult:
    config = ImagingConfig()
    grid = SkyGrid.from_resolution(2.0)
    cones = monte_carlo_cones()
    s = analytic_sensitivity(grid, (661.657,))
    cutoff = config.kernel_cutoff_sigma
    result = {}

    def ours(value_dtype: type = VALUE_DTYPE, iterations: int = ITERATIONS) -> None:
        c0, w0 = time.process_time(), time.perf_counter()
        system = build_system_matrix(cones, grid, cutoff, True, value_dtype)
        c1, w1 = time.process_time(), time.perf_counter()
        result["image"] = mlem(system, s, iterations).image.reshape(-1).astype(np.float64)
        result["cpu"] = (c1 - c0, time.process_time() - c1)
        result["wall"] = (w1 - w0, time.perf_counter() - w1)
        result["nnz"] = system.nnz
        # what the float32 passes read: values and block pixels (the runs only in the build)
        index = system.blk_pix if system.blk_pix is not None else system.seg_pix
        low = system.vals_lo.nbytes if system.vals_lo is not None else 0
        result["bytes"] = system.vals.nbytes + low + index.nbytes

    t_ours = median_time(ours, repeats=3 if quick else 7, warmup=1)
    # CPU seconds of one run (all threads): on a loaded shared machine the wall time says more
    # about the neighbours than about us
    ours()
    cpu_build, cpu_iter = result["cpu"]
    wall_build, wall_iter = result["wall"]
    matrix_mb = result["bytes"] / 1e6
    t_old = median_time(lambda: ours(np.uint8), repeats=1 if quick else 3, warmup=1)
    cpu_old = sum(result["cpu"])
    # float32 values (the previous default) and uint16 (half the stream; an option, not the
    # default: see the note's error)
    t_float = median_time(lambda: ours(np.float32), repeats=1 if quick else 3, warmup=1)
    cpu_float = result["cpu"]
    t_half = median_time(lambda: ours(np.uint16), repeats=1 if quick else 3, warmup=1)
    cpu_half = result["cpu"]

    t0 = time.perf_counter()
    row_ptr, cols, vals = reference_system_matrix(cones, grid, cutoff)
    t_build = time.perf_counter() - t0
    ref_iters = 3 if quick else ITERATIONS
    t0 = time.perf_counter()
    ref_image = reference_mlem(
        row_ptr, cols, vals, s.astype(np.float64), grid.solid_angles, ref_iters
    )
    t_iter = (time.perf_counter() - t0) / ref_iters
    t_ref = t_build + ITERATIONS * t_iter

    rel = {}
    kinds = {"default": VALUE_DTYPE, "float32": np.float32, "uint16": np.uint16,
             "uint8": np.uint8}  # fmt: skip
    for kind, value_dtype in kinds.items():
        ours(value_dtype, ref_iters)
        rel[kind] = float(np.max(np.abs(result["image"] - ref_image) / ref_image))
    note = (
        f"{len(cones)} MC cones, {grid.rows}x{grid.cols} grid, {result['nnz'] / 1e6:.1f} M "
        f"non-zeros ({VALUE_DTYPE.__name__} values in blocks of 8, runs padded to 8, "
        f"{matrix_mb:.0f} MB with the block pixels), numba threads {numba.get_num_threads()}, "
        f"one run: CPU-s (all threads) {cpu_build:.2f} build + {cpu_iter:.2f} iterations, wall "
        f"{wall_build:.2f} + {wall_iter:.2f} s, load average {os.getloadavg()[0]:.1f}; old uint8 "
        f"kernel {t_old:.2f} s ({cpu_old:.2f} CPU-s); float32 values {t_float:.2f} s "
        f"({cpu_float[0]:.2f} + {cpu_float[1]:.2f} CPU-s); uint16 values {t_half:.2f} s "
        f"({cpu_half[0]:.2f} + {cpu_half[1]:.2f} CPU-s); both timings include the system matrix "
        f"(reference: {t_build:.2f} s build + {t_iter:.3f} s/iteration"
        + (f", {ref_iters} iterations scaled to {ITERATIONS}" if ref_iters != ITERATIONS else "")
        + f"); largest per-pixel relative difference from the reference after {ref_iters} "
        f"iterations: {rel['default']:.1e} (float32 {rel['float32']:.1e}, uint16 "
        f"{rel['uint16']:.1e}, uint8 kernel {rel['uint8']:.1e})"
    )
    return BenchResult(
        name=NAME, value=t_ours, unit="s", reference_value=t_ref, target=TARGET_S, note=note
    )


BENCHMARKS = [Benchmark(NAME, run)]
