"""``mission.png``: a mission's trajectory, waypoints, estimate and truth, top and side views
(like the paper's Fig. 5). matplotlib (Agg) is imported inside the function."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def mission_figure(
    path: str | Path,
    bounds: np.ndarray,
    trajectory: np.ndarray,
    waypoints: np.ndarray,
    estimates: np.ndarray | None = None,
    truths: np.ndarray | None = None,
    title: str = "",
    obstacles: list[tuple[np.ndarray, np.ndarray]] | None = None,
) -> Path:
    """Write the figure; ``trajectory`` (n, 3) the camera's path, ``waypoints`` (k, 3) the
    dwells, ``estimates`` / ``truths`` (m, 3) source positions, ``obstacles`` (min, max) boxes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    b = np.asarray(bounds, dtype=float).reshape(2, 3)
    traj = np.asarray(trajectory, dtype=float).reshape(-1, 3)
    wps = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    est = np.zeros((0, 3)) if estimates is None else np.asarray(estimates, float).reshape(-1, 3)
    tru = np.zeros((0, 3)) if truths is None else np.asarray(truths, float).reshape(-1, 3)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.6))
    for ax, (i, j), name in zip(axes, ((0, 1), (0, 2)), ("top view", "side view"), strict=True):
        labels = "xyz"
        for lo, hi in obstacles or []:
            lo, hi = np.asarray(lo, float), np.asarray(hi, float)
            ax.add_patch(
                Rectangle(
                    (lo[i], lo[j]), hi[i] - lo[i], hi[j] - lo[j], color="0.6", alpha=0.6, lw=0
                )
            )
        if len(traj):
            ax.plot(traj[:, i], traj[:, j], "-", color="tab:red", lw=1.2, label="trajectory")
        if len(wps):
            ax.plot(wps[:, i], wps[:, j], "o", mfc="none", mec="tab:red", ms=6, label="waypoints")
            ax.plot(wps[0, i], wps[0, j], "s", color="black", ms=7, label="start")
        if len(tru):
            ax.plot(tru[:, i], tru[:, j], "*", color="gold", mec="black", ms=16, label="truth")
        if len(est):
            ax.plot(est[:, i], est[:, j], "x", color="tab:blue", ms=11, mew=2.5, label="estimate")
        ax.set_xlim(b[0, i], b[1, i])
        ax.set_ylim(b[0, j], b[1, j])
        ax.set_aspect("equal")
        ax.set_xlabel(f"{labels[i]} (m)")
        ax.set_ylabel(f"{labels[j]} (m)")
        ax.set_title(name)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
