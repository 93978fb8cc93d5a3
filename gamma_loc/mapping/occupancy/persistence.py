"""Atomic map snapshots: one ``.npz`` with every isotope's probabilities and Algorithm 1 state.

The file is written through :func:`gamma_loc.atomic_write.atomic_file` (temporary, fsync, rename,
fsync of the directory), so a crash at any moment leaves either the previous or the new snapshot,
never a torn one. The same format is ``gamma-loc map``'s ``map.npz``, so an offline map can seed
the live mapper.

Layout: ``meta`` (a JSON string: format version, grid, per-isotope state, ``extra``) and
``prob_<n>`` (float32 nx x ny x nz) for the n-th isotope listed in ``meta``.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from gamma_loc.atomic_write import atomic_file
from gamma_loc.mapping.occupancy.grid import VoxelGrid
from gamma_loc.mapping.occupancy.radiation_map import RadiationMap
from gamma_loc.mapping.protocol import SnapshotError

__all__ = ["FORMAT", "VERSION", "SnapshotError", "load_snapshot", "read_meta", "save_snapshot"]

FORMAT = "gamma_loc.radiation_map"
VERSION = 1


def save_snapshot(rmap: RadiationMap, path: str | os.PathLike, extra: dict | None = None) -> Path:
    """Write ``rmap`` atomically to ``path`` (parent directories are created)."""
    target = Path(path).expanduser()
    grids = list(rmap)
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "bounds": rmap.bounds.tolist(),
        "voxel": rmap.voxel,
        "occupancy_threshold": rmap.occupancy_threshold,
        "alpha_mode": rmap.alpha_mode,
        "isotopes": [g.state() for g in grids],
        "extra": extra or {},
    }
    arrays = {f"prob_{n}": g.prob for n, g in enumerate(grids)}
    with atomic_file(target) as fh:
        # Uncompressed: a 3.4 M-voxel isotope is 13.5 MB and writes in a few ms.
        np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
    return target


def read_meta(path: str | os.PathLike) -> dict:
    """The snapshot's metadata without loading the probability arrays."""
    p = Path(path).expanduser()
    try:
        with np.load(p, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
    except FileNotFoundError:
        raise
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as err:
        raise SnapshotError(f"{p}: not a readable radiation map snapshot ({err})") from err
    if meta.get("format") != FORMAT or meta.get("version") != VERSION:
        raise SnapshotError(
            f"{p}: unknown snapshot format {meta.get('format')!r} v{meta.get('version')!r}"
        )
    return meta


def load_snapshot(path: str | os.PathLike) -> tuple[RadiationMap, dict]:
    """Read a snapshot back: the map and the ``extra`` dict saved with it.

    Raises FileNotFoundError when there is no file, SnapshotError when it is unreadable.
    """
    p = Path(path).expanduser()
    meta = read_meta(p)
    try:
        rmap = RadiationMap(
            np.asarray(meta["bounds"], dtype=np.float64),
            float(meta["voxel"]),
            occupancy_threshold=float(meta["occupancy_threshold"]),
            alpha_mode=str(meta["alpha_mode"]),
        )
        with np.load(p, allow_pickle=False) as data:
            for n, state in enumerate(meta["isotopes"]):
                prob = np.asarray(data[f"prob_{n}"], dtype=np.float32)
                if not np.all(np.isfinite(prob)):
                    raise ValueError(f"map {state['isotope']!r} holds non-finite values")
                rmap.add(VoxelGrid.from_state(state, prob))
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as err:
        raise SnapshotError(f"{p}: corrupt radiation map snapshot ({err})") from err
    return rmap, dict(meta.get("extra", {}))
