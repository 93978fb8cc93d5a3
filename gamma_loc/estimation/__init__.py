"""Source estimation: list-mode ML point-source fits (position, activity, background).

Unbinned (extended) Poisson likelihood of all imaged events of a mission, with the near-field
system model of :mod:`gamma_loc.system_model.near_field`; sources are added one at a time (as
LBNL's Additive Point Source Localization, Vavrek et al., IEEE TNS 2020) and K is chosen by an
information criterion (BIC by default); the covariance of every fitted parameter comes from the
Fisher information. Pure numpy/numba/scipy (no ROS).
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
