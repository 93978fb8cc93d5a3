"""From hits and poses to the 3D map and the fitted sources of one isotope window.

data = data_from_dwells(hit_parts, poses, durations, "Cs-137")     # stop and dwell
data = data_from_stream(hits, pose_buffer, "Cs-137")               # free-moving
out = analyze(data, bounds)          # 3D MLEM (coarse to fine) -> peaks -> APSL fit
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from gamma_loc.estimation.apsl import FitConfig, FitResult, fit_sources
from gamma_loc.geometry.poses import PoseBuffer
from gamma_loc.geometry.trajectory import Trajectory, live_intervals
from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.pipeline import resolve_window
from gamma_loc.imaging.selection import EnergyWindow
from gamma_loc.imaging.world_cones import WorldCones, cones_from_buffer, cones_with_pose
from gamma_loc.mapping.mlem3d.mlem import Mlem3dConfig, Mlem3dResult, reconstruct
from gamma_loc.mapping.mlem3d.peaks import MapPeak, map_peaks
from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.response import load_response
from gamma_loc.system_model.settings import ModelSettings


def _window(isotope: str | EnergyWindow, config: ImagingConfig) -> EnergyWindow:
    return isotope if isinstance(isotope, EnergyWindow) else resolve_window(isotope, config)


def data_from_dwells(
    hit_parts,
    poses,
    durations,
    isotope: str,
    config: ImagingConfig | None = None,
    settings: ModelSettings | None = None,
) -> ListModeData:
    """Stationary dwells: hits of each dwell with its 4x4 camera pose and duration (s)."""
    config = (config or ImagingConfig()).validate()
    window = _window(isotope, config)
    cones = WorldCones.concatenate(
        [
            cones_with_pose(build_cones(h, window, config)[0], p)
            for h, p in zip(hit_parts, poses, strict=True)
        ]
    )
    traj = Trajectory.from_poses(poses, durations)
    return ListModeData(cones, traj, load_response(window.label, config, settings), settings)


def data_from_stream(
    hits: np.ndarray,
    buffer: PoseBuffer,
    isotope: str,
    config: ImagingConfig | None = None,
    settings: ModelSettings | None = None,
    intervals=None,
    step_s: float = 0.25,
    max_gap_s: float = 5.0,
) -> tuple[ListModeData, int]:
    """A moving camera: every event posed at its own time from ``buffer`` (camera poses).
    ``intervals`` are the recording intervals (default: inferred from the event times).
    Returns (data, events dropped because no pose was known at their time)."""
    config = (config or ImagingConfig()).validate()
    window = _window(isotope, config)
    cones, _ = build_cones(hits, window, config)
    wc, dropped = cones_from_buffer(cones, buffer)
    if intervals is None:
        intervals = live_intervals(hits["t"], max_gap_s) if hits.size else []
    traj = Trajectory.from_buffer(buffer, intervals, step_s)
    resp = load_response(window.label, config, settings)
    return ListModeData(wc, traj, resp, settings), dropped


@dataclass
class Analysis:
    isotope: str
    mlem: Mlem3dResult | None
    peaks: list[MapPeak]
    fit: FitResult | None
    seconds: dict[str, float] = field(default_factory=dict)


def analyze(
    data: ListModeData,
    bounds: np.ndarray,
    isotope: str = "",
    mlem: Mlem3dConfig | None = None,
    fit: FitConfig | None = None,
    do_mlem: bool = True,
    do_fit: bool = True,
    seeds: np.ndarray | None = None,
) -> Analysis:
    """3D MLEM, its peaks, and the APSL fit seeded with those peaks (plus ``seeds``)."""
    seconds: dict[str, float] = {}
    result = None
    peaks: list[MapPeak] = []
    if do_mlem:
        t0 = time.process_time()
        result = reconstruct(data, bounds, mlem, isotope)
        peaks = map_peaks(result)
        seconds["mlem3d"] = time.process_time() - t0
    fitted = None
    if do_fit:
        t0 = time.process_time()
        pts = [p.position for p in peaks]
        if seeds is not None:
            pts += list(np.asarray(seeds, dtype=np.float64).reshape(-1, 3))
        fitted = fit_sources(data, bounds, fit, np.array(pts).reshape(-1, 3), isotope)
        seconds["fit"] = time.process_time() - t0
    return Analysis(isotope, result, peaks, fitted, seconds)
