"""The mapper-core protocol: what every mapping variant offers the node, campaigns and tools.

A core takes one kind of input (:attr:`MapperCore.inputs`): the imager's per-dwell sky images
(``"dwells"``, the occupancy map) or the list-mode events and the camera's poses (``"events"``,
the joint 3D MLEM). Inputs are cheap and queue at most a bounded amount; :meth:`MapperCore.update`
does the work (milliseconds for occupancy, seconds for mlem3d) and may run on another thread
while inputs keep arriving: every method of a core is thread-safe, and one update runs at a time.
Outputs are the one source table (:class:`gamma_loc.estimation.table.SourceEstimate` rows, most
confident first) and a voxel cloud (``x y z intensity`` float32, :data:`VOXEL_DTYPE`).

Snapshots: :meth:`MapperCore.save` writes everything needed to go on after a crash through
:mod:`gamma_loc.atomic_write`; :meth:`MapperCore.load` restores it, or raises
:class:`SnapshotMismatchError` (readable, made with other settings) / :class:`SnapshotError`
(unreadable).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.imaging.dwell import DwellImage

Inputs = Literal["dwells", "events"]

VOXEL_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4")])


class SnapshotError(Exception):
    """A snapshot file that cannot be read back; the message names the file."""


class SnapshotMismatchError(SnapshotError):
    """A readable snapshot made with other settings (grid, windows, bounds): not restored."""


class UnsupportedInputError(TypeError):
    """An input the core does not take (see :attr:`MapperCore.inputs`)."""


@dataclass(frozen=True)
class SourceSelection:
    """How sources are read off a map (occupancy; mlem3d uses only ``max_sources``)."""

    threshold: float = 0.5  # components of m_p >= this
    relative: float = 0.7  # a component's core: m_p >= this x its peak
    min_voxels: int = 1  # smallest core reported
    max_sources: int | None = None  # occupancy: per isotope; mlem3d: in all (None: no cap)


@dataclass
class UpdateReport:
    """What one :meth:`MapperCore.update` did, for the caller to log."""

    changed: bool = False  # the map changed: save and publish it
    notes: list[str] = field(default_factory=list)  # one line per step (info)
    errors: list[str] = field(default_factory=list)  # inputs that could not be used
    warnings: list[str] = field(default_factory=list)  # inputs used in part (e.g. late events)
    summary: str = ""  # the map after the update, e.g. "3 dwells"


@runtime_checkable
class MapperCore(Protocol):
    inputs: Inputs
    update_period_s: float | None  # None: update as soon as an input arrives

    @property
    def dirty(self) -> bool:
        """Inputs arrived that :meth:`update` has not used yet."""

    @property
    def unsaved(self) -> bool:
        """The state differs from the last snapshot saved or loaded."""

    def add_dwell(self, dwell: DwellImage) -> None: ...

    def add_events(self, hits: np.ndarray) -> None: ...

    def add_pose(self, t: float, t_map_base: np.ndarray) -> None:
        """Robot pose (map <- base_link, 4x4) at time ``t``, s."""

    def update(self) -> UpdateReport: ...

    @property
    def data_time(self) -> float | None:
        """s: the newest input the outputs include (occupancy: the end of the latest dwell
        applied; mlem3d: the latest event of the last reconstruction), None while they include
        none. The node stamps its messages with it, so that a stamp says which dwells a map
        holds: a map stamped at or after a dwell's end includes that dwell."""

    def estimates(self, selection: SourceSelection | None = None) -> list[SourceEstimate]: ...

    def voxel_points(self, threshold: float, cap: int) -> np.ndarray:
        """:data:`VOXEL_DTYPE` voxels with intensity >= threshold, at most ``cap`` (largest)."""

    def snapshot_file(self, base: str | os.PathLike) -> Path:
        """Where this core's snapshot lives, given the configured snapshot path."""

    def save(self, path: str | os.PathLike, extra: dict | None = None) -> Path: ...

    def load(self, path: str | os.PathLike) -> bool:
        """True when restored, False when there is no snapshot (raises SnapshotError)."""

    def reset(self) -> None: ...

    def summary(self) -> str:
        """What the map holds, in a few words ("3 dwells", "Cs-137: 812 cones")."""

    def describe(self) -> str:
        """One line for the start-up log (settings and what was restored)."""

    def close(self) -> None: ...


def voxel_array(centres: np.ndarray, values: np.ndarray) -> np.ndarray:
    out = np.zeros(len(values), VOXEL_DTYPE)
    if len(values):
        out["x"], out["y"], out["z"] = np.asarray(centres).reshape(-1, 3).T
        out["intensity"] = values
    return out


def strongest(values: np.ndarray, threshold: float, cap: int) -> np.ndarray:
    """Flat indices of ``values >= threshold``, only the ``cap`` largest if there are more."""
    flat = np.ravel(values)
    idx = np.flatnonzero(flat >= np.asarray(threshold, dtype=flat.dtype))
    if idx.size > cap:
        idx = idx[np.argpartition(flat[idx], idx.size - cap)[-cap:]]
    return idx
