"""Source estimation: list-mode ML point-source fits (position, activity, background).

Holds the statistics, not the physics: the unbinned (extended) Poisson likelihood of all imaged
events of a mission and its Fisher information (:mod:`likelihood`), the additive step's scan of
candidate points (:mod:`scan`), APSL (:mod:`apsl`: sources added one at a time, as LBNL's
Additive Point Source Localization, Vavrek et al., IEEE TNS 2020, with K chosen by an
information criterion, BIC by default, and the covariance of every parameter from the Fisher
information), and the one source table every mapper mode publishes (:mod:`table`). The events'
expected rates come from the system model (:mod:`gamma_loc.system_model`); its constants from
:mod:`gamma_loc.calibration`, which sits above this package. Pure numpy/numba/scipy (no ROS).
"""

from gamma_loc.estimation.apsl import FitConfig, FitResult, FittedSource, fit_sources
from gamma_loc.estimation.likelihood import fit_activities, log_likelihood

__all__ = [
    "FitConfig",
    "FitResult",
    "FittedSource",
    "fit_activities",
    "fit_sources",
    "log_likelihood",
]
