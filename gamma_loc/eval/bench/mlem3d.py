"""Benchmarks of the joint 3D list-mode MLEM (:mod:`gamma_loc.mapping.mlem3d.mlem`).

``mlem3d_iteration_50k_events_64k_voxels``: one MLEM iteration (forward and back projection of
every event over every voxel, rows computed on the fly) on a 1 m^3 box of 2.5 cm voxels seen
from three poses 1-2 m away. ``mlem3d_update_{10k,30k,100k,300k}_events``: the MLEM stage of an
online mapper update (the mapper's subsample to ``max_mlem_events``, coarse-to-fine reconstruct,
peaks) in a 5 x 4 x 2.5 m room at 0.5 m, three refinements, with the mapper's defaults: both
cores, each level's rows kept as a dense float32 matrix written by its first iteration
(``Mlem3dConfig.stored_rows_mb``).
Each update is a cold reconstruction (no warm start from a previous update's image).

Data: one Monte Carlo pool (a 1 mCi Cs-137 source, fixed seeds), built once per process outside
the timings; a benchmark of N events draws N of the pool's events with replacement (a mission's
later events look like its earlier ones; the cost of a row does not depend on which event it
is) and scales the trajectory's live time by N / pool. Reference: the same reconstruction with
the scalar rows (``Mlem3dConfig(kernel="scalar")``, the implementation before the vectorised
rows), on the same data; where it would run for minutes it is timed on fewer events and scaled
linearly (its cost is exactly linear in events x voxels; the note says so).
"""

from __future__ import annotations

import functools
import os
import time

import numba
import numpy as np

from gamma_loc.eval.bench import Benchmark, BenchResult, median_time
from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.mapping.mlem3d.mlem import Mlem3d, Mlem3dConfig, VoxelSet, reconstruct
from gamma_loc.mapping.mlem3d.peaks import map_peaks
from gamma_loc.system_model.data import ListModeData

BOX = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
ROOM = np.array([[0.0, 0.0, 0.0], [5.0, 4.0, 2.5]])
ITERATION_TARGET_S = 0.5  # issue 18
UPDATE_TARGET_S = 2.0  # issue 18, at 100k events
MAX_MLEM_EVENTS = 20_000  # OnlineSettings.max_mlem_events


@functools.lru_cache(maxsize=2)
def pool(where: str, dwell_s: float) -> ListModeData:
    """Monte Carlo list-mode data around ``where`` ("box" or "room"), three 1-2 m poses."""
    from gamma_loc.mapping.mlem3d.offline import data_from_dwells
    from gamma_loc.physics.isotopes import UCI_TO_BQ
    from gamma_loc.sim.camera import CameraSimulator
    from gamma_loc.sim.world import PointSource, World

    if where == "box":
        source, spots = np.array([0.6, 0.45, 0.5]), [(-1.0, 0.5), (0.5, -1.0), (2.0, 1.5)]
    else:
        source, spots = np.array([3.1, 3.2, 1.1]), [(1.0, 1.5), (2.5, 1.0), (4.0, 1.5)]
    world = World(sources=[PointSource("Cs-137", 1000 * UCI_TO_BQ, source)], background_cps=5.0)
    cam = CameraSimulator(world, 5)
    poses, parts = [], []
    for k, (x, y) in enumerate(spots):
        pose = make_pose([x, y, 0.5], rpy_to_matrix(0.0, 0.0, 0.7 * k))
        parts.append(cam.simulate(pose, dwell_s, 1000.0 * k)[0])
        poses.append(pose)
    return data_from_dwells(parts, poses, [dwell_s] * len(spots), "Cs-137")


def _scaled(data: ListModeData, idx: np.ndarray) -> ListModeData:
    """Events ``idx`` of ``data``, the live time scaled by their share (as the mapper does)."""
    out = data.subset(idx)
    tr = data.trajectory
    out.trajectory = Trajectory(tr.positions, tr.rotations, tr.weights * (idx.size / data.n))
    return out


def draw(data: ListModeData, n: int, seed: int = 0) -> ListModeData:
    """``n`` events drawn with replacement, live time scaled by n / pool."""
    return _scaled(data, np.sort(np.random.default_rng(seed).integers(0, data.n, n)))


def online_mlem(data: ListModeData, config: Mlem3dConfig) -> int:
    """The MLEM stage of ``OnlineMapper.compute``: subsample, reconstruct, peaks."""
    if data.n > MAX_MLEM_EVENTS:
        idx = np.sort(np.random.default_rng(0).choice(data.n, MAX_MLEM_EVENTS, False))
        data = _scaled(data, idx)
    return len(map_peaks(reconstruct(data, ROOM, config, "Cs-137")))


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.1f} / {five:.1f} (1 / 5 min), {os.cpu_count()} cores"


def run_iteration(quick: bool) -> BenchResult:
    name = "mlem3d_iteration_50k_events_64k_voxels"
    n = 10_000 if quick else 50_000
    data = draw(pool("box", 40.0), n)
    vox = VoxelSet.grid(BOX, 0.025)
    sens = data.sensitivity(vox.centres)
    lam0 = np.where(sens > 0, 0.5 * data.n / max(float(sens.sum()), 1e-300), 0.0)

    def one_iteration(kernel: str, d: ListModeData):
        return Mlem3d(d, BOX, Mlem3dConfig(kernel=kernel))._iterate(vox, lam0, 1.0, 1, [])

    one_iteration("vector", draw(data, 200, 1))  # JIT outside the timings
    c0 = time.process_time()
    t_ours = median_time(lambda: one_iteration("vector", data), repeats=1 if quick else 3)
    cpu = (time.process_time() - c0) / (2 if quick else 4)
    n_ref = 500 if quick else 2000
    ref_data = draw(data, n_ref, 2)
    one_iteration("scalar", draw(data, 50, 3))
    t_ref = median_time(lambda: one_iteration("scalar", ref_data), repeats=1, warmup=0)
    t_ref *= n / n_ref
    pairs = n * len(vox)
    return BenchResult(
        name=name,
        value=t_ours,
        unit="s",
        reference_value=t_ref,
        target=ITERATION_TARGET_S,
        note=(
            f"{n} events x {len(vox)} voxels ({t_ours / pairs * 1e9:.2f} ns per event-voxel "
            f"pair wall, {cpu / pairs * 1e9:.2f} ns CPU), {numba.get_num_threads()} numba "
            f"threads, {cpu:.2f} CPU-s per iteration; reference: scalar rows timed on "
            f"{n_ref} events, scaled x{n / n_ref:.0f}; {_load()}"
        ),
    )


def _update_bench(n: int):
    name = f"mlem3d_update_{n // 1000}k_events"

    def run(quick: bool) -> BenchResult:
        data = draw(pool("room", 60.0), n)
        ours_cfg = Mlem3dConfig()
        online_mlem(draw(data, 300, 1), ours_cfg)  # JIT outside the timings
        c0 = time.process_time()
        t_ours = median_time(lambda: online_mlem(data, ours_cfg), repeats=1 if quick else 3)
        cpu = (time.process_time() - c0) / (2 if quick else 4)
        used = min(n, MAX_MLEM_EVENTS)
        n_ref = min(used, 2000 if quick else 5000)
        ref_data = draw(data, n_ref, 2)
        t_ref = median_time(
            lambda: online_mlem(ref_data, Mlem3dConfig(kernel="scalar")), repeats=1, warmup=0
        )
        t_ref *= used / n_ref
        return BenchResult(
            name=name,
            value=t_ours,
            unit="s",
            reference_value=t_ref,
            target=UPDATE_TARGET_S if n == 100_000 else None,
            note=(
                f"{n} events, MLEM on {used} (max_mlem_events), room 5x4x2.5 m from 0.5 m, 3 "
                f"refinements, cold start, rows stored up to {ours_cfg.stored_rows_mb:g} MB "
                f"({ours_cfg.stored_format}), "
                f"{numba.get_num_threads()} numba threads, {cpu:.2f} CPU-s per update; "
                f"reference: scalar rows on "
                f"{n_ref} events, scaled x{used / n_ref:.1f}; {_load()}"
            ),
        )

    return Benchmark(name, run)


BENCHMARKS = [Benchmark("mlem3d_iteration_50k_events_64k_voxels", run_iteration)] + [
    _update_bench(n) for n in (10_000, 30_000, 100_000, 300_000)
]
