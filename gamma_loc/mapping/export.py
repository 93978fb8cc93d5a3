"""Map outputs for people: ``map.ply`` (open3d point cloud) and ``map.png`` (top and side views).

Both show the merged map (max over isotopes). Heavy imports (open3d, matplotlib) happen inside
the functions so that the mapping core imports fast.
"""

from __future__ import annotations

import colorsys
from pathlib import Path

import numpy as np

from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.mapping.occupancy.radiation_map import RadiationMap

# Colours per isotope (RGB, the paper's Fig. 7 where it names them); others from their name.
ISOTOPE_COLOURS = {
    "Cs-137": (0.9, 0.1, 0.1),
    "Na-22": (0.1, 0.8, 0.2),
    "Co-60": (1.0, 0.6, 0.0),
    "Ba-133": (0.6, 0.2, 0.8),
    "Am-241": (0.2, 0.6, 1.0),
    "Ir-192": (0.9, 0.9, 0.1),
}


def isotope_colour(isotope: str) -> tuple[float, float, float]:
    if isotope in ISOTOPE_COLOURS:
        return ISOTOPE_COLOURS[isotope]
    hue = (sum(ord(c) * 31**i for i, c in enumerate(isotope)) % 360) / 360.0
    return colorsys.hsv_to_rgb(hue, 0.7, 0.9)


_EMPTY_PLY_HEADER = (
    "ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\nproperty float y\n"
    "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
    "property float probability\nend_header\n"
)


def write_ply(rmap: RadiationMap, path: str | Path, threshold: float = 0.5) -> int:
    """Voxels with m_p >= threshold as a binary PLY point cloud; returns the count.

    Each vertex has x, y, z (float), red, green, blue (uchar, viridis of m_p) and the occupancy
    probability itself as the scalar property ``probability`` (float): Open3D's tensor reader
    and CloudCompare ("scalar field") read it, so the map can be thresholded and coloured there.
    """
    import open3d as o3d
    from matplotlib import colormaps

    pts, values = rmap.voxels(threshold)
    values = np.asarray(values, dtype=np.float32).reshape(-1, 1)
    colours = colormaps["viridis"](np.clip(values[:, 0], 0.0, 1.0))[:, :3]
    if len(pts) == 0:  # open3d refuses an empty cloud; an empty map is still a valid PLY
        Path(path).write_text(_EMPTY_PLY_HEADER)
        return 0
    cloud = o3d.t.geometry.PointCloud()
    cloud.point.positions = o3d.core.Tensor(np.asarray(pts, dtype=np.float32).reshape(-1, 3))
    rgb = np.round(np.asarray(colours).reshape(-1, 3) * 255).astype(np.uint8)
    cloud.point.colors = o3d.core.Tensor(rgb)  # uchar red, green, blue: what viewers expect
    cloud.point.probability = o3d.core.Tensor(values)
    if not o3d.t.io.write_point_cloud(str(path), cloud, write_ascii=False):
        raise OSError(f"{path}: open3d could not write the PLY file")
    return len(pts)


def write_png(
    rmap: RadiationMap,
    path: str | Path,
    sources: list[SourceEstimate],
    trajectory: np.ndarray | None = None,
    dwell_positions: np.ndarray | None = None,
    truth: list[tuple[str, np.ndarray]] | None = None,
    title: str = "",
    limits: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Top (x-y) and side (x-z) maximum projections of m_p with sources and the trajectory.

    ``trajectory``: robot path (n, 3) drawn as a line; ``dwell_positions``: camera positions of
    the dwells (m, 3) drawn as dots; ``truth``: (isotope, position) pairs drawn as red circles.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    merged = rmap.merged_probability()
    lo, hi = rmap.bounds[0], rmap.bounds[0] + np.asarray(rmap.shape) * rmap.voxel
    grid_lo, grid_hi = lo, hi
    if limits is not None:  # the mapped box (the grid may overhang it by part of a voxel)
        lo = np.maximum(lo, np.asarray(limits[0], dtype=float))
        hi = np.minimum(hi, np.asarray(limits[1], dtype=float))
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.2), constrained_layout=True)
    views = [("top view", 0, 1, 2, "x (m)", "y (m)"), ("side view", 0, 2, 1, "x (m)", "z (m)")]
    image = None
    for ax, (name, a, b, depth, xl, yl) in zip(axes, views, strict=True):
        if merged is not None:
            proj = merged.max(axis=depth)
            image = ax.imshow(
                proj.T, origin="lower", extent=(grid_lo[a], grid_hi[a], grid_lo[b], grid_hi[b]),
                vmin=0.0, vmax=1.0,
                cmap="viridis", interpolation="nearest", aspect="equal",
            )  # fmt: skip
        if trajectory is not None and len(trajectory):
            ax.plot(trajectory[:, a], trajectory[:, b], "-", color="w", lw=1, label="trajectory")
        if dwell_positions is not None and len(dwell_positions):
            ax.plot(dwell_positions[:, a], dwell_positions[:, b], "o", color="w", ms=6,
                    mec="k", label="dwells (camera)")  # fmt: skip
        for s in sources:
            ax.plot(
                s.position[a], s.position[b], "s", ms=9, mfc="none", mew=2,
                color=isotope_colour(s.isotope), label=f"{s.isotope} estimate",
            )  # fmt: skip
        for iso, pos in truth or []:
            ax.plot(pos[a], pos[b], "x", ms=11, mew=2.5, color="red",
                    label=f"{iso} truth")  # fmt: skip
        ax.set_xlim(lo[a], hi[a])
        ax.set_ylim(lo[b], hi[b])
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_title(name)
    handles, labels = axes[0].get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    if unique:
        axes[0].legend(unique.values(), unique.keys(), loc="upper right", fontsize=8)
    if image is not None:
        fig.colorbar(image, ax=axes, shrink=0.8, label="occupancy probability m_p (max)")
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
