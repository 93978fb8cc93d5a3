"""Why a mission stopped (the one stop-reason type of every planning strategy), and the rule
that says an estimate is precise enough.

A :class:`StopReason` is a ``str`` (``StopReason.CONVERGED == "converged"``), so it goes into
JSON, ``/mission/state`` and log lines as its plain value.
"""

from __future__ import annotations

import math
from enum import StrEnum

from gamma_loc.estimation.table import SourceEstimate, spread_of

# "sigma": the list-mode fit's position sigma (sqrt of the largest eigenvalue of its Fisher
# covariance) below stop_sigma; only a fitted row (finite activity sigma) can stop a mission.
# "spread": the paper's rule, the row's spread below stop_spread (0.15 m), whatever made it.
STOP_RULES = ("sigma", "spread")


def stop_figure(estimate: SourceEstimate | None, rule: str) -> float:
    """The figure the stop rule compares with its threshold (m; inf: cannot stop on it)."""
    if rule not in STOP_RULES:
        raise ValueError(f"stop rule must be one of {STOP_RULES}, got {rule!r}")
    if estimate is None:
        return math.inf
    if rule == "spread":
        return float(estimate.spread_m)
    if not math.isfinite(estimate.activity_sigma_uci):  # a map component, not a fit
        return math.inf
    return spread_of(estimate.covariance)


class StopReason(StrEnum):
    CONVERGED = "converged"  # the estimate(s) precise enough (and, multi: the space observed)
    TIME_LIMIT = "time_limit"  # mission time (dwells and travel) past the limit
    MAX_WAYPOINTS = "max_waypoints"  # that many dwells made
    NO_WAYPOINT = "no_feasible_waypoint"  # no heading fits at any step down to the minimum

    @classmethod
    def parse(cls, text: str) -> StopReason | None:
        """The reason of a saved history ("" or None: still running); ValueError if unknown."""
        if not text:
            return None
        try:
            return cls(text)
        except ValueError:
            raise ValueError(f"unknown stop reason {text!r}") from None
