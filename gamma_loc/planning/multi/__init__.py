"""Active search for several sources: serve every estimated source, explore what is unseen.

The paper's planner (:mod:`gamma_loc.planning.mission`) aims at one estimate. Here the estimates
are the rows of the source table (the point sources fitted to all events so far,
:mod:`gamma_loc.estimation`, each with its covariance and activity), and every decision either

- *serves* the source whose position is least certain (largest sigma first), with the paper's
  FIM heading search and adaptive step about that source, or
- *explores*: when every known source is precise enough, goes toward the part of the space
  where a source of ``explore_activity_uci`` would still have given fewer than
  ``explore_min_cones`` imaged events over the mission (the trajectory-integrated sensitivity),

and the mission stops when all sources are precise and nothing is left unexplored. Pure numpy.
:class:`MultiMission` is this strategy behind the mission-core protocol.
"""

from gamma_loc.planning.multi.coverage import CoverageMap
from gamma_loc.planning.multi.mission import CoverageSettings, MultiMission, MultiMissionConfig
from gamma_loc.planning.multi.planner import MultiSourceConfig, MultiSourcePlanner

__all__ = [
    "CoverageMap",
    "CoverageSettings",
    "MultiMission",
    "MultiMissionConfig",
    "MultiSourceConfig",
    "MultiSourcePlanner",
]
