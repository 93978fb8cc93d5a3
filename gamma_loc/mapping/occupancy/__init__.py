"""Radiation map: voxel grid, Algorithm 1 occupancy update, source extraction, persistence, and
the occupancy mapper core (``core.OccupancyMapper``) behind the mapper-core protocol.

Pure numpy/numba/scipy (no ROS). The paper's section II-A.3; decisions it leaves open are in
``occupancy`` (Algorithm 1 weights) and ``sources`` (the spread figure), documented in
docs/mapping.md.
"""

from gamma_loc.mapping.occupancy.algorithm1 import algorithm1_weights, occupancy_image
from gamma_loc.mapping.occupancy.core import OccupancyMapper, OccupancySettings
from gamma_loc.mapping.occupancy.grid import UpdateReport, VoxelGrid
from gamma_loc.mapping.occupancy.persistence import SnapshotError, load_snapshot, save_snapshot
from gamma_loc.mapping.occupancy.radiation_map import RadiationMap
from gamma_loc.mapping.occupancy.sources import SourceEstimate, extract_sources, spread_of

__all__ = [
    "OccupancyMapper",
    "OccupancySettings",
    "RadiationMap",
    "SnapshotError",
    "SourceEstimate",
    "UpdateReport",
    "VoxelGrid",
    "algorithm1_weights",
    "extract_sources",
    "load_snapshot",
    "occupancy_image",
    "save_snapshot",
    "spread_of",
]
