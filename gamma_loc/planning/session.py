"""A planner session: the bookkeeping around a mission core that a driver fed by messages needs.

``fim_planner`` is ROS glue around one :class:`PlannerSession`: it hands over every dwell and
every source table as they arrive (with the wall time they came in) and asks :meth:`due` on a
timer; this class decides which dwells are new (``seen`` dwell keys, the isotope, the "began
before the last goal" rule), waits for the map that includes a dwell (``map_wait_s``), keeps
the last goal, and reads and writes the whole mission history (:mod:`gamma_loc.planning.history`).
Pure logic: no ROS, no clock of its own.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.mapping.occupancy.grid import dwell_key
from gamma_loc.planning.dwells import observation_of
from gamma_loc.planning.factory import PlannerSettings, make_mission
from gamma_loc.planning.history import DwellKey, MissionHistory, load_history, save_history
from gamma_loc.planning.protocol import Decision, MissionCore, mission_phase, select_isotope
from gamma_loc.system_model.response import ResponseModel

CURRENT = "current"  # due: the map that includes the dwell is in
LATE = "late"  # due: the wait for that map is over; decide with the last one


@dataclass(frozen=True)
class Pending:
    """A dwell waiting for its map before the decision on it."""

    dwell_end: float  # s, the dwells' clock
    arrival: float  # wall s its record came in
    deadline: float  # wall s: decide without its map after this


class PlannerSession:
    def __init__(
        self,
        strategy: str,
        settings: PlannerSettings,
        isotope: str = "",
        map_wait_s: float = 5.0,
        response: ResponseModel | None = None,
    ) -> None:
        self.strategy = strategy
        self.settings = settings
        self.isotope = isotope  # '' = every dwell and source
        self.map_wait_s = float(map_wait_s)
        self.response = response
        self.seen: set[DwellKey] = set()  # kept across resets: old dwells stay old
        self.table: list[SourceEstimate] = []  # the latest source table, rows of our isotope
        self.table_stamp = -math.inf  # its stamp, s
        self.table_arrival = -math.inf  # wall s it came in
        self.reset()

    def reset(self) -> None:
        """Forget the mission (not the dwells seen): a new one starts with the next dwell."""
        self.core: MissionCore = make_mission(self.strategy, self.settings, self.response)
        self.last_goal: np.ndarray | None = None
        self.last_goal_time = -math.inf  # clock s when it went out
        self.pending: Pending | None = None

    def set_response(self, response: ResponseModel, wall: float) -> None:
        self.response = response
        if not self.core.ready:
            self.core.set_response(response)
            if self.pending is not None:  # the wait for the map starts now
                self._arm(self.pending.dwell_end, wall)

    # --- history ---

    def history(self) -> MissionHistory:
        h = self.core.history()
        h.dwell_ids = set(self.seen)
        h.last_goal, h.last_goal_time = self.last_goal, self.last_goal_time
        return h

    def restore(self, history: MissionHistory, wall: float) -> None:
        """Continue a saved mission (ValueError: not this strategy's; the session is then
        fresh). A dwell that was never decided on is decided on once its map is in."""
        try:
            self.core.restore(history)
        except (ValueError, KeyError, TypeError):
            self.reset()
            raise
        self.seen = set(history.dwell_ids)
        self.last_goal = history.last_goal
        t_goal = history.last_goal_time
        self.last_goal_time = -math.inf if t_goal is None else float(t_goal)
        st = self.core.state
        if not st.stopped and st.waypoints and st.decisions < st.waypoints:
            self._arm(self.core.dwells[-1].end, wall)

    def save(self, path: str | os.PathLike | None) -> str:
        """Write the history to ``path`` (None: nowhere); '' or why it could not be written."""
        if path is None:
            return ""
        try:
            save_history(path, self.history())
        except OSError as err:
            return f"mission state {path} not written: {err}"
        return ""

    def load(self, path: str | os.PathLike | None, wall: float) -> str:
        """Restore the history saved at ``path`` if there is one; '' or why it was ignored."""
        try:
            history = None if path is None else load_history(path)
            if history is not None:
                self.restore(history, wall)
        except (OSError, ValueError, KeyError, TypeError) as err:
            return f"ignoring mission state {path}: {err}"
        return ""

    # --- inputs ---

    def _arm(self, dwell_end: float, wall: float) -> None:
        self.pending = Pending(float(dwell_end), wall, wall + self.map_wait_s)

    def add_dwell(self, d: DwellImage, wall: float) -> str | None:
        """Take an imaged dwell; what happened to it in words, or None when it was not ours
        (another isotope, seen already, or the mission has stopped)."""
        key = dwell_key(d)
        if key in self.seen or (self.isotope and d.isotope != self.isotope):
            return None
        self.seen.add(key)
        core = self.core
        if core.state.stopped:
            return None
        # Begun before the last goal went out: more data at the previous waypoint (the imager
        # restarts a dwell while the robot waits), not a new waypoint.
        late = d.start < self.last_goal_time - 1e-6
        if late and not core.every_dwell_is_data:
            return f"dwell {d.dwell_id} began before the last goal; not a new waypoint"
        obs = observation_of(d)
        core.add_dwell(obs)
        # While a decision waits for its map, more dwells of a core that takes every dwell as
        # data do not put it off (waiting for a map that includes each would, for ever).
        if not late and (self.pending is None or not core.every_dwell_is_data):
            self._arm(obs.end, wall)
        return (
            f"dwell {d.dwell_id} ({d.isotope}): {d.duration:.1f} s, {d.counts} counts, "
            f"{d.imaged_events} cones at {np.round(obs.position, 2).tolist()}"
            + (" (began before the last goal: data only)" if late else "")
        )

    def set_table(self, table: Sequence[SourceEstimate], stamp: float, wall: float) -> None:
        self.table = select_isotope(table, self.isotope)
        self.table_stamp = float(stamp)
        self.table_arrival = float(wall)

    # --- deciding ---

    def map_is_current(self) -> bool:
        """The latest table includes the pending dwell: stamped at or after its end, or received
        after its record (the imager's and the mapper's clocks need not agree to the ms)."""
        p = self.pending
        return p is not None and (
            self.table_stamp + 1e-6 >= p.dwell_end or self.table_arrival > p.arrival
        )

    def due(self, wall: float) -> str | None:
        """CURRENT or LATE when a decision is due now, else None."""
        p = self.pending
        if p is None or self.core.state.stopped or not self.core.ready:
            return None
        if self.map_is_current():
            return CURRENT
        return LATE if wall >= p.deadline else None

    def decide(self, clock_now: float, camera_position: np.ndarray) -> Decision:
        """The decision on the pending dwell(s), with the latest table (raises what the core
        raises: ValueError, LinAlgError)."""
        self.pending = None
        core = self.core
        core.set_estimates(self.table)
        return core.decide(core.mission_time(clock_now), camera_position)

    def goal_sent(self, goal: np.ndarray, clock_time: float) -> None:
        self.last_goal = np.asarray(goal, dtype=float)
        self.last_goal_time = float(clock_time)

    def camera_position(self) -> np.ndarray:
        """Where the camera was at the last dwell (when no odometry says better)."""
        return self.core.dwells[-1].position

    def state_values(self, odom_distance_m: float = 0.0) -> dict[str, str]:
        values = {"phase": mission_phase(self.core.state, self.pending is not None)}
        values.update(self.core.state_values())
        values["odom_distance_m"] = repr(float(odom_distance_m))
        return values
