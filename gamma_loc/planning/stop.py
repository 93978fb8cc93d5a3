"""Why a mission stopped: the one stop-reason type of every planning strategy.

A :class:`StopReason` is a ``str`` (``StopReason.CONVERGED == "converged"``), so it goes into
JSON, ``/mission/state`` and log lines as its plain value.
"""

from __future__ import annotations

from enum import StrEnum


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
