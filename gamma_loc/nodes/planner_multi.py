"""``fim_planner`` with ``strategy: multi``: several sources, and exploration of unobserved space.

Beyond the paper (docs/beyond.md s.5). Works with ``radiation_mapper`` in ``mode: mlem3d``, whose
fitted sources carry covariances and activities: ``/radiation_map/sources`` (PoseArray),
``/radiation_map/sources/covariance`` and ``/radiation_map/sources/activity`` (Float64MultiArray,
published right after the PoseArray) and ``/radiation_map/markers`` (labels name the isotope).
After each dwell record (``/gamma_camera/dwell``; with an imager in ``motion: free`` every slice
is one, so the robot is re-planned while it drives) the node waits for the mapper's next update,
then asks :class:`gamma_loc.planning.multi.mission.MultiMission` to serve the least certain
source (the paper's FIM search about it), explore the least observed space, or stop, and
publishes the goal on ``/goal_pose``. ``/mission/state`` carries the single-source keys where
they apply (``spread_m`` is the largest position sigma) plus ``sources`` and
``observed_fraction``; ``target_kind`` is ``serve`` or ``explore``.

The dwells are saved to ``state_file`` after each change and restored on start (the planner's
choice of which source it serves starts afresh).
"""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path

import numpy as np

from gamma_loc.nodes.common import ParamSpec, TopicSpec

STRATEGY_CHOICES = ("single", "multi")

STRATEGY_PARAMETER = ParamSpec(
    "strategy",
    "single",
    "single: the paper's planner (one source); multi: serve every fitted source, least certain "
    "first, and explore unobserved space (needs radiation_mapper mode mlem3d)",
    choices=STRATEGY_CHOICES,
    read_only=True,
)

PARAMETERS = [
    ParamSpec(
        "multi_stop_sigma",
        0.06,
        "multi: a source is done when its position sigma is below this, m",
        range=(1e-3, 10.0),
        read_only=True,
    ),
    ParamSpec(
        "multi_switch_ratio",
        2.0,
        "multi: keep serving the current source unless another's sigma is this many times larger",
        range=(1.0, 100.0),
        read_only=True,
    ),
    ParamSpec(
        "multi_explore_step",
        4.0,
        "multi: longest exploration leg, m",
        range=(0.1, 100.0),
        read_only=True,
    ),
    ParamSpec(
        "multi_coverage_cell",
        1.5,
        "multi: cell of the coverage map, m",
        range=(0.1, 20.0),
        read_only=True,
    ),
    ParamSpec(
        "multi_explore_activity",
        100.0,
        "multi: a cell is observed when a source this strong (uCi) there would have given "
        "multi_explore_cones imaged events",
        range=(1e-3, 1e9),
        read_only=True,
    ),
    ParamSpec(
        "multi_explore_cones",
        30.0,
        "multi: imaged events that make a cell observed",
        range=(1.0, 1e6),
        read_only=True,
    ),
]

TOPICS = [
    TopicSpec(
        "/radiation_map/sources/covariance",
        "std_msgs/msg/Float64MultiArray",
        "sub",
        "strategy multi: 4x4 covariance per source (radiation_mapper mode mlem3d)",
        "reliable, transient local, depth 1",
    ),
    TopicSpec(
        "/radiation_map/sources/activity",
        "std_msgs/msg/Float64MultiArray",
        "sub",
        "strategy multi: activity and sigma per source, uCi",
        "reliable, transient local, depth 1",
    ),
]


def multi_config(p: dict):
    from gamma_loc.planning.multi.planner import MultiSourceConfig
    from gamma_loc.planning.search import SearchSettings
    from gamma_loc.planning.steps import AdaptiveStep

    return MultiSourceConfig(
        stop_sigma_m=float(p["multi_stop_sigma"]),
        switch_ratio=float(p["multi_switch_ratio"]),
        explore_step_m=float(p["multi_explore_step"]),
        standoff_m=float(p["standoff"]),
        sigma_b=float(p["bearing_sigma"]),
        step=AdaptiveStep(
            eta_r=float(p["eta_r"]),
            eta_b=float(p["eta_b"]),
            xi=float(p["xi"]),
            alpha=float(p["alpha"]),
            min_step_m=float(p["min_step"]),
            max_step_m=max(float(p["max_step"]), float(p["min_step"])),
        ),
        search=SearchSettings(
            n_azimuth=int(p["azimuth_steps"]), n_elevation=int(p["elevation_steps"])
        ),
        time_limit_s=float(p["time_limit"]),
        max_waypoints=int(p["max_waypoints"]),
        planar=bool(p["planar"]),
    )


def _multiarray(msg, shape_tail: tuple[int, ...]) -> np.ndarray:
    """A Float64MultiArray as (k, *shape_tail); ValueError if it does not fit."""
    data = np.asarray(msg.data, dtype=float)
    per = int(np.prod(shape_tail))
    if data.size % per:
        raise ValueError(f"{data.size} values do not make whole {shape_tail} blocks")
    return data.reshape(-1, *shape_tail)


class MultiStrategy:
    """Everything ``fim_planner`` does with ``strategy: multi`` (the node owns no other state)."""

    def __init__(self, node, p: dict, mission_config) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray, PoseStamped
        from nav_msgs.msg import Odometry
        from rclpy.clock import Clock, ClockType
        from sensor_msgs.msg import Image
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger
        from visualization_msgs.msg import MarkerArray

        from gamma_loc.geometry import pose_from_xyz_rpy
        from gamma_loc.nodes.common import latched_qos
        from gamma_loc.planning.multi.mission import CoverageSettings
        from msg_adapters.dwell import DwellAssembler

        self.node = node
        self.p = p
        self.env = mission_config.environment
        self.config = multi_config(p)
        self.coverage = CoverageSettings(
            float(p["multi_coverage_cell"]),
            float(p["multi_explore_activity"]),
            float(p["multi_explore_cones"]),
        )
        self.bounds = np.asarray(p["bounds"], dtype=float).reshape(2, 3)
        self.mount = pose_from_xyz_rpy(p["camera_mount"])
        path = str(p["state_file"])
        self.state_path = Path(path).expanduser() if path else None
        self.isotope = str(p["isotope"]) or "Cs-137"
        self.response = None
        self.response_ready = threading.Event()
        # The response model (calibrated once per isotope, then cached on disk) takes seconds
        # the first time: compute it off the executor.
        threading.Thread(target=self._load_response, name="response", daemon=True).start()
        self.mission = None
        self._restored: dict | None = None
        if self.state_path is not None and p["restore"]:
            self._read_history()
        self.seen: set[tuple[int, float, float]] = set()
        self.last_goal: np.ndarray | None = None
        self.last_goal_time = -math.inf  # node-clock seconds when it went out
        # (dwell end, wall time its record arrived, wall deadline to wait for its map)
        self.pending: tuple[float, float, float] | None = None
        self.base_pose: np.ndarray | None = None
        self.odom_distance = 0.0
        self.sources_msg = None
        self.sources_arrival = -math.inf
        self.cov_msg = None
        self.cov_arrival = -math.inf
        self.act_msg = None
        self.act_arrival = -math.inf
        self.markers_msg = None
        self.assembler = DwellAssembler()
        self.waiting: list = []  # dwells that came before the response model

        latched = latched_qos(1)
        self.pub_goal = node.create_publisher(PoseStamped, "/goal_pose", latched)
        self.pub_state = node.create_publisher(DiagnosticArray, "/mission/state", latched)
        inbound = latched_qos(16)
        node.create_subscription(DiagnosticArray, "/gamma_camera/dwell", self._on_rec, inbound)
        node.create_subscription(Image, "/gamma_camera/image", self._on_image, inbound)
        node.create_subscription(PoseArray, "/radiation_map/sources", self._on_sources, latched)
        node.create_subscription(
            Float64MultiArray, "/radiation_map/sources/covariance", self._on_cov, latched
        )
        node.create_subscription(
            Float64MultiArray, "/radiation_map/sources/activity", self._on_act, latched
        )
        node.create_subscription(MarkerArray, "/radiation_map/markers", self._on_markers, latched)
        node.create_subscription(Odometry, "/odom", self._on_odom, 50)
        node.create_service(Trigger, "~/reset", self._on_reset)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        node.create_timer(0.05, self._tick, clock=wall)
        node.create_timer(float(p["state_period"]), self._publish_state, clock=wall)
        self._publish_state()
        node.get_logger().info(
            f"ready: strategy multi ({self.isotope}), stop when every source is below "
            f"{self.config.stop_sigma_m} m and the space is observed, or at "
            f"{self.config.time_limit_s:.0f} s; "
            f"{0 if self._restored is None else len(self._restored['poses'])} dwell(s) "
            f"restored from {self.state_path or 'nowhere'}"
        )

    # ---- the mission core (needs the response model) -------------------------------------------
    def _load_response(self) -> None:
        from gamma_loc.system_model.response import load_response

        try:
            self.response = load_response(self.isotope)
        except Exception as err:  # reported on /mission/state; the node keeps running
            self.node.get_logger().error(f"response model of {self.isotope}: {err}")
        finally:
            self.response_ready.set()

    def _core(self):
        """The MultiMission, made once the response model is in (None before)."""
        from gamma_loc.planning.multi.mission import MultiMission

        if self.mission is None and self.response is not None:
            self.mission = MultiMission(
                self.config, self.env, self.bounds, self.response, self.coverage
            )
            if self._restored is not None:
                self.mission.restore(self._restored)
                self.seen = {tuple(k) for k in self._restored.get("dwell_ids", [])}
                goal = self._restored.get("last_goal")
                self.last_goal = None if goal is None else np.asarray(goal, dtype=float)
                t_goal = self._restored.get("last_goal_time")
                self.last_goal_time = -math.inf if t_goal is None else float(t_goal)
                st = self.mission.state
                if not st.stopped and st.waypoints and st.decisions < st.waypoints:
                    # the last dwell was never decided on: decide once the map is in
                    now = time.monotonic()
                    self.pending = (self.mission.ends[-1], now, now + float(self.p["map_wait"]))
                self._restored = None
        return self.mission

    def _read_history(self) -> None:
        try:
            data = json.loads(self.state_path.read_text())
            if data.get("strategy") != "multi":
                raise ValueError("written by the single-source strategy")
            self._restored = data
        except FileNotFoundError:
            return
        except (OSError, ValueError, KeyError, TypeError) as err:
            self.node.get_logger().error(f"ignoring mission state {self.state_path}: {err}")

    def _save(self) -> None:
        from gamma_loc.nodes.fim_planner import save_history

        if self.state_path is None or self.mission is None:
            return
        payload = self.mission.to_json()
        payload["dwell_ids"] = [list(k) for k in sorted(self.seen)]
        payload["last_goal"] = None if self.last_goal is None else self.last_goal.tolist()
        payload["last_goal_time"] = None if self.last_goal is None else self.last_goal_time
        try:
            save_history(self.state_path, payload)
        except OSError as err:
            self.node.get_logger().error(f"mission state {self.state_path} not written: {err}")

    # ---- inputs --------------------------------------------------------------------------------
    def _on_image(self, msg) -> None:
        self._on_dwells(self.assembler.add_image(msg))

    def _on_rec(self, msg) -> None:
        self._on_dwells(self.assembler.add_record(msg))

    def _on_dwells(self, dwells) -> None:
        from gamma_loc.mapping.occupancy.grid import dwell_key

        self.waiting.extend(dwells)
        mission = self._core()
        if mission is None or not self.waiting:
            return  # kept until the response model is in
        dwells, self.waiting = self.waiting, []
        for d in dwells:
            key = dwell_key(d)
            if key in self.seen or d.isotope != self.isotope:
                continue
            self.seen.add(key)
            if mission.state.stopped:
                continue
            mission.add_dwell(d.camera_pose, float(d.start), float(d.end))
            # A dwell begun before the last goal went out (the robot waited for it) is data
            # about the old waypoint, not a new one: deciding on it would turn the robot back.
            new_waypoint = d.start >= self.last_goal_time - 1e-6
            # While a decision waits for its map, more dwells at the same spot are data too
            # (waiting for a map that includes each would put the decision off for ever).
            if new_waypoint and self.pending is None:
                now = time.monotonic()
                self.pending = (float(d.end), now, now + float(self.p["map_wait"]))
            self.node.get_logger().info(
                f"dwell {d.dwell_id} ({d.isotope}): {d.duration:.1f} s, {d.imaged_events} cones "
                f"at {np.round(d.camera_pose[:3, 3], 2).tolist()}"
                + ("" if new_waypoint else " (began before the last goal: data only)")
            )
            self._save()
        self._publish_state()
        self._tick()

    def _on_sources(self, msg) -> None:
        self.sources_msg, self.sources_arrival = msg, time.monotonic()
        self._tick()

    def _on_cov(self, msg) -> None:
        self.cov_msg, self.cov_arrival = msg, time.monotonic()
        self._tick()

    def _on_act(self, msg) -> None:
        self.act_msg, self.act_arrival = msg, time.monotonic()
        self._tick()

    def _on_markers(self, msg) -> None:
        self.markers_msg = msg

    def _on_odom(self, msg) -> None:
        from msg_adapters.transforms import odometry_to_matrix

        try:
            pose = odometry_to_matrix(msg)
        except ValueError:
            return
        if self.base_pose is not None:
            self.odom_distance += float(np.linalg.norm(pose[:3, 3] - self.base_pose[:3, 3]))
        self.base_pose = pose

    # ---- deciding ------------------------------------------------------------------------------
    def _sources(self):
        """The mapper's latest fitted sources, or None while its arrays do not match up."""
        from gamma_loc.nodes.fim_planner import estimates_from_messages
        from gamma_loc.planning.multi.mission import fitted_sources

        s = self.sources_msg
        if s is None:
            return None
        k = len(s.poses)
        if k == 0:
            return []
        if self.cov_msg is None or self.act_msg is None:
            return None
        if self.cov_arrival < self.sources_arrival or self.act_arrival < self.sources_arrival:
            return None  # the arrays of this publication are still on their way
        try:
            cov = _multiarray(self.cov_msg, (4, 4))
            act = _multiarray(self.act_msg, (2,))
        except ValueError:
            return None
        if len(cov) != k or len(act) != k:
            return None
        est = estimates_from_messages(s, self.markers_msg)
        isotopes = [e.isotope or self.isotope for e in est]
        pos = np.array([e.position for e in est])
        return [x for x in fitted_sources(pos, cov, act, isotopes) if x.isotope == self.isotope]

    def _map_is_current(self, dwell_end: float, dwell_arrival: float) -> bool:
        from msg_adapters.stamps import to_sec

        s = self.sources_msg
        if s is None:
            return False
        newer = to_sec(s.header.stamp) + 1e-6 >= dwell_end or self.sources_arrival > dwell_arrival
        return newer and self._sources() is not None

    def _tick(self) -> None:
        if self.mission is None and self._core() is not None and self.waiting:
            self._on_dwells([])
        mission = self.mission
        if self.pending is None or mission is None or mission.state.stopped:
            return
        dwell_end, arrival, deadline = self.pending
        current = self._map_is_current(dwell_end, arrival)
        if not current and time.monotonic() < deadline:
            return
        if not current:
            self.node.get_logger().warning(
                f"no map after the dwell ending at {dwell_end:.2f} s within "
                f"{self.p['map_wait']} s; deciding with the last one"
            )
        self.pending = None
        self._decide(self._sources() or [])

    def _camera_position(self) -> np.ndarray:
        if self.base_pose is not None:
            return (self.base_pose @ self.mount)[:3, 3]
        return self.mission.poses[-1][:3, 3]

    def _decide(self, sources) -> None:
        mission = self.mission
        # mission time on the dwells' own clock (their stamps), up to the latest dwell's end
        now = max(mission.ends)
        t0 = time.perf_counter()
        try:
            d = mission.decide(now, self._camera_position(), sources)
        except (ValueError, np.linalg.LinAlgError) as err:
            self.node.get_logger().error(f"planning failed: {err}")
            return
        ms = (time.perf_counter() - t0) * 1e3
        st = mission.state
        if d.stop:
            self.node.get_logger().info(
                f"mission stopped: {d.reason} after {st.waypoints} waypoints, {st.sources} "
                f"source(s) (+ {st.on_bounds} on the bounds, left out), largest sigma "
                f"{st.max_sigma_m:.3f} m, observed {st.observed_fraction:.2f}"
            )
        else:
            self._publish_goal(d.goal)
            what = (
                f"serving source {d.target_index} at {np.round(d.target, 2).tolist()}"
                if d.reason == "serve"
                else f"exploring toward {np.round(d.target, 2).tolist()}"
            )
            self.node.get_logger().info(
                f"waypoint {st.waypoints + 1}: {np.round(d.goal, 3).tolist()} ({what}, step "
                f"{d.step_m:.2f} m, {st.sources} source(s)"
                + (f" + {st.on_bounds} on the bounds, left out" if st.on_bounds else "")
                + f", observed {st.observed_fraction:.2f}, {ms:.0f} ms)"
            )
        self._save()
        self._publish_state()

    def _publish_goal(self, camera_goal: np.ndarray) -> None:
        from gamma_loc.nodes.fim_planner import goal_message

        now = self.node.get_clock().now()
        msg = goal_message(
            camera_goal,
            self._camera_position(),
            self.base_pose,
            self.mount,
            self.p["map_frame"],
            now.to_msg(),
        )
        self.pub_goal.publish(msg)
        self.last_goal = np.asarray(camera_goal, dtype=float)
        self.last_goal_time = now.nanoseconds * 1e-9

    # ---- state ---------------------------------------------------------------------------------
    def state_values(self) -> dict[str, str]:
        m = self.mission
        nan = repr(math.nan)
        if m is None:
            phase = "waiting"
            st = None
        else:
            st = m.state
            if st.stopped:
                phase = "stopped"
            elif self.pending is not None:
                phase = "planning"
            elif st.decisions and st.decisions >= st.waypoints:
                phase = "moving"
            else:
                phase = "waiting"
        last = None if st is None else st.last
        target = [math.nan] * 3 if last is None or last.target is None else list(last.target)
        goal = [math.nan] * 3 if last is None or last.goal is None else list(last.goal)
        return {
            "phase": phase,
            "waypoints": str(0 if st is None else st.waypoints),
            "dwell_s": repr(0.0 if st is None else float(st.dwell_s)),
            "distance_m": repr(0.0 if st is None else float(st.distance_m)),
            "odom_distance_m": repr(float(self.odom_distance)),
            "elapsed_s": repr(0.0 if st is None else float(st.elapsed_s)),
            "spread_m": repr(math.inf if st is None else float(st.max_sigma_m)),
            "stop_reason": "" if st is None else st.stop_reason,
            "target_kind": "" if last is None or last.stop else last.reason,
            "target_x": repr(float(target[0])),
            "target_y": repr(float(target[1])),
            "target_z": repr(float(target[2])),
            "goal_x": repr(float(goal[0])),
            "goal_y": repr(float(goal[1])),
            "goal_z": repr(float(goal[2])),
            "step_m": nan if last is None else repr(float(last.step_m)),
            "decisions": str(0 if st is None else st.decisions),
            "sources": str(0 if st is None else st.sources),
            "sources_on_bounds": str(0 if st is None else st.on_bounds),
            "observed_fraction": repr(0.0 if st is None else float(st.observed_fraction)),
            "strategy": "multi",
        }

    def _publish_state(self) -> None:
        from gamma_loc.nodes.fim_planner import state_message

        error = ""
        if self.response_ready.is_set() and self.response is None:
            error = f"no response model for {self.isotope}"
        stamp = self.node.get_clock().now().to_msg()
        self.pub_state.publish(
            state_message(self.state_values(), self.p["map_frame"], stamp, error)
        )

    def _on_reset(self, request, response):
        self.mission = None
        self._restored = None
        self.seen = set()
        self.pending = None
        self.last_goal = None
        self.last_goal_time = -math.inf
        self._core()
        self._save()
        self._publish_state()
        response.success = True
        response.message = "mission reset; waiting for the first dwell"
        return response
