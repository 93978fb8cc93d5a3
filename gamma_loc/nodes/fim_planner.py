"""``fim_planner``: the waypoint planner as a ROS node (glue around a planning mission core).

``strategy`` picks the core (``gamma_loc.planning.factory.make_mission``): ``single``, the
paper's Fisher-information planner (section II-B), or ``multi`` (docs/beyond.md s.5: serve every
fitted source, least certain first, explore unobserved space; needs the fitted activities of
``radiation_mapper`` mode ``mlem3d``). The bookkeeping between messages and core (new dwells,
waiting for the map of a dwell, the last goal, the history) is ``planning.session``'s.

Inputs: dwells (``/gamma_camera/dwell`` + ``/gamma_camera/image``), the source table
``/radiation_map/estimates`` (the map of a dwell: the first table stamped at or after its end,
or received after its record) and ``/odom`` (camera = odom pose x ``camera_mount``). Outputs:
``/goal_pose`` and ``/mission/state`` (keys: ``planning.protocol.STATE_KEYS``). Restart: the
mission history is saved atomically to ``state_file`` after every change and restored on start;
a dwell not decided on before a crash is decided on once its map is in.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Image, PointCloud2
from std_srvs.srv import Trigger

from gamma_loc.geometry import pose_from_xyz_rpy
from gamma_loc.geometry.boxes import bounds_error, boxes_error
from gamma_loc.nodes.common import (
    ParamSpec,
    TopicSpec,
    declare_parameters,
    latched_qos,
    parameter_rejected,
    run_node,
)
from gamma_loc.planning.factory import STOP_RULES, STRATEGIES, settings_from_parameters
from gamma_loc.planning.session import LATE, PlannerSession
from gamma_loc.system_model.response import load_response
from msg_adapters.dwell import DwellAssembler
from msg_adapters.estimates import estimates_from_message
from msg_adapters.mission import STATE_STATUS_NAME, goal_message, state_message
from msg_adapters.pointcloud import PointCloudError
from msg_adapters.stamps import to_sec
from msg_adapters.tf import TF_PARAMETERS, CameraPoseInput

__all__ = ["PARAMETERS", "STATE_STATUS_NAME", "TOPICS", "FimPlanner", "main"]

NODE_NAME = "fim_planner"
DEFAULT_STATE_FILE = "~/.ros/gamma_loc/fim_planner_state.json"


def _ro(name: str, default, description: str, range=None, **kw) -> ParamSpec:
    return ParamSpec(name, default, description, range, read_only=True, **kw)


# fmt: off
PARAMETERS = [
    ParamSpec("bounds", [0.0, 0.0, 0.0, 15.0, 15.0, 15.0], "where waypoints may go "
        "[xmin, ymin, zmin, xmax, ymax, zmax], m (map frame)", range=(-1e4, 1e4), length=6,
        check=bounds_error),
    ParamSpec("obstacles", [0.0] * 0, "axis-aligned boxes to avoid, 6 values each "
        "[xmin, ymin, zmin, xmax, ymax, zmax, ...]", range=(-1e4, 1e4), check=boxes_error),
    ParamSpec("margin", 0.25, "clearance from bounds and obstacles, m", range=(0.0, 10.0)),
    ParamSpec("step_mode", "adaptive", "step policy", choices=("adaptive", "fixed")),
    ParamSpec("fixed_step", 2.0, "step of the fixed policy, m", range=(0.05, 50.0)),
    ParamSpec("eta_r", 0.50, "eq. 14 aggressiveness eta_R", range=(0.0, 10.0)),
    ParamSpec("eta_b", 0.15, "eq. 15 aggressiveness eta_B", range=(0.0, 10.0)),
    ParamSpec("xi", 50.0, "eq. 14-15 stability factor xi", range=(0.0, 1e6)),
    ParamSpec("alpha", 0.602, "eq. 14-15 decay exponent alpha", range=(0.0, 5.0)),
    ParamSpec("min_step", 0.1, "adaptive step clamp, lower end, m", range=(0.01, 50.0)),
    ParamSpec("max_step", 6.0, "adaptive step clamp, upper end, m", range=(0.01, 100.0)),
    ParamSpec("approach_ratio", 0.25, "adaptive: straight at the estimate once its spread < "
        "this x (distance - standoff); 0: the paper's step only", range=(0.0, 10.0)),
    ParamSpec("approach_margin", 2.0, "adaptive: the straight leg ends this many spreads "
        "outside the standoff", range=(0.0, 100.0)),
    ParamSpec("planar", False, "ground robot: stay at the first dwell's height"),
    ParamSpec("standoff", 2.0, "no waypoint closer than this to the estimate, m", (0.0, 50.0)),
    ParamSpec("q0", 0.0, "photons/s striking the crystal at 1 m from the source (0: estimate "
        "from the counts)", range=(0.0, 1e12)),
    ParamSpec("nominal_dwell", 0.0, "next dwell's assumed time, s (0: past median)", (0, 1e5)),
    ParamSpec("bearing_sigma", 0.05, "bearing sigma of one dwell's image, rad", (1e-4, 1.5)),
    ParamSpec("stop_rule", "sigma", "'sigma': stop when the fit's position sigma is below "
        "stop_sigma; 'spread' (the paper's): the table's spread below stop_spread",
        choices=STOP_RULES),
    ParamSpec("stop_sigma", 0.02, "threshold of stop_rule sigma, m", (1e-4, 100)),
    ParamSpec("stop_spread", 0.15, "threshold of stop_rule spread, m", (1e-3, 100)),
    ParamSpec("stop_geometry", 0.15, "guard: only stop when the dwells' bearing CRLB about the "
        "estimate is below this, m (0 disables)", range=(0.0, 1e3)),
    ParamSpec("time_limit", 1800.0, "stop after this much mission time, s", range=(1.0, 1e7)),
    ParamSpec("max_waypoints", 200, "stop after this many dwells", range=(1, 100000)),
    ParamSpec("isotope", "", "isotope whose dwells and sources drive the mission ('' = any)"),
    ParamSpec("camera_mount", [0.0] * 6, "base_link -> gamma_camera [x, y, z, roll, pitch, yaw] "
        "(m, rad)", range=(-1e3, 1e3), length=6),
    ParamSpec("map_wait", 5.0, "wall s to wait for a dwell's map", range=(0.0, 600.0)),
    _ro("map_frame", "map", "frame of goals and estimates"),
    *[ParamSpec(*row, read_only=True) for row in TF_PARAMETERS],
    _ro("state_file", DEFAULT_STATE_FILE, "mission history saved after each change and "
        "restored on start ('' disables)"),
    _ro("restore", True, "restore the mission from state_file on start"),
    ParamSpec("state_period", 1.0, "seconds (wall) between /mission/state messages", (0.05, 60)),
    ParamSpec("azimuth_steps", 72, "heading search: global grid over psi", range=(8, 3600)),
    ParamSpec("elevation_steps", 37, "heading search: global grid over phi", range=(3, 1801)),
    _ro("strategy", "single", "single: the paper's planner (one source); multi: serve every "
        "fitted source, least certain first, and explore unobserved space (needs "
        "radiation_mapper mode mlem3d)", choices=STRATEGIES),
    _ro("multi_stop_sigma", 0.06, "multi: a source is done when its position sigma is below "
        "this, m", (1e-3, 10.0)),
    _ro("multi_switch_ratio", 2.0, "multi: keep serving the current source unless another's "
        "sigma is this many times larger", (1.0, 100.0)),
    _ro("multi_explore_step", 4.0, "multi: longest exploration leg, m", (0.1, 100.0)),
    _ro("multi_coverage_cell", 1.5, "multi: cell of the coverage map, m", (0.1, 20.0)),
    _ro("multi_explore_activity", 100.0, "multi: a cell is observed when a source this strong "
        "(uCi) there would have given multi_explore_cones imaged events", (1e-3, 1e9)),
    _ro("multi_explore_cones", 30.0, "multi: imaged events making a cell observed", (1, 1e6)),
]

_DEPTH_16, _DEPTH_1 = (f"reliable, transient local, depth {n}" for n in (16, 1))
TOPICS = [
    TopicSpec("/gamma_camera/dwell", "diagnostic_msgs/msg/DiagnosticArray", "sub",
        "dwell records (msg_adapters.dwell)", _DEPTH_16),
    TopicSpec("/gamma_camera/image", "sensor_msgs/msg/Image", "sub",
        "dwell sky images (peak direction for the bootstrap)", _DEPTH_16),
    TopicSpec("/radiation_map/estimates", "sensor_msgs/msg/PointCloud2", "sub",
        "the source table (msg_adapters.estimates): all the planner reads of the map", _DEPTH_1),
    TopicSpec("/odom", "nav_msgs/msg/Odometry", "sub", "robot pose in map",
              "best effort, depth 50"),
    TopicSpec("/goal_pose", "geometry_msgs/msg/PoseStamped", "pub",
        "next waypoint (base_link goal in map)", _DEPTH_1),
    TopicSpec("/mission/state", "diagnostic_msgs/msg/DiagnosticArray", "pub",
        "mission progress and stop reason (planning.protocol.STATE_KEYS)", _DEPTH_1),
    TopicSpec("~/reset", "std_srvs/srv/Trigger", "srv", "forget the mission; start a new one"),
]
# fmt: on


class FimPlanner(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        p = self.p = declare_parameters(self, PARAMETERS)
        try:
            settings = settings_from_parameters(p)
        except ValueError as err:
            raise parameter_rejected(self, f"{NODE_NAME}: invalid parameters: {err}") from err
        # the multi strategy works in one isotope's window (its response model's)
        multi = p["strategy"] == "multi"
        isotope = settings.multi.isotope if multi else str(p["isotope"])
        self.session = PlannerSession(p["strategy"], settings, isotope, float(p["map_wait"]))
        self.mount = pose_from_xyz_rpy(p["camera_mount"])
        self.state_path = Path(p["state_file"]).expanduser() if p["state_file"] else None
        self.response = None
        self.response_error = ""
        if not self.session.core.ready:
            # The response model can take seconds the first time: load it off the executor.
            threading.Thread(target=self._load_response, name="response", daemon=True).start()
        if p["restore"] and (error := self.session.load(self.state_path, time.monotonic())):
            self.get_logger().error(error)
        self.base_pose: np.ndarray | None = None
        self.odom_distance = 0.0
        self.assembler = DwellAssembler()

        latched = latched_qos(1)
        self.pub_goal = self.create_publisher(PoseStamped, "/goal_pose", latched)
        self.pub_state = self.create_publisher(DiagnosticArray, "/mission/state", latched)
        inbound = latched_qos(16)
        dwells = self.assembler
        on_rec = lambda m: self._on_dwells(dwells.add_record(m))  # noqa: E731
        self.create_subscription(DiagnosticArray, "/gamma_camera/dwell", on_rec, inbound)
        on_image = lambda m: self._on_dwells(dwells.add_image(m))  # noqa: E731
        self.create_subscription(Image, "/gamma_camera/image", on_image, inbound)
        self.create_subscription(PointCloud2, "/radiation_map/estimates", self._on_table, latched)
        self.poses = CameraPoseInput(
            self, "/odom", self._on_pose, self.mount, p["map_frame"], true_base=True, params=p
        )
        self.create_service(Trigger, "~/reset", self._on_reset)
        # Waiting for the map and publishing the state run on wall time: the latency they cover
        # is processing, which does not speed up with simulated time.
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.05, self._tick, clock=wall)
        self.create_timer(float(p["state_period"]), self._publish_state, clock=wall)
        self._publish_state()
        core = self.session.core
        self.get_logger().info(
            f"ready: {core.summary()}; {core.state.waypoints} dwell(s) restored from "
            f"{self.state_path or 'nowhere'}"
        )

    def _load_response(self) -> None:
        iso = self.session.settings.multi.isotope
        try:
            self.response = load_response(iso)  # picked up by _tick, on the executor
        except Exception as err:  # reported on /mission/state; the node keeps running
            self.response_error = f"no response model for {iso}"
            self.get_logger().error(f"response model of {iso}: {err}")

    def _save(self) -> None:
        if error := self.session.save(self.state_path):
            self.get_logger().error(error)

    # ---- inputs -------------------------------------------------------------------------------
    def _on_dwells(self, dwells) -> None:
        for d in dwells:
            said = self.session.add_dwell(d, time.monotonic())
            if said is not None:
                self.get_logger().info(said)
                self._save()
        if dwells:
            self._publish_state()  # says at once whether the dwell is being planned on
        self._tick()

    def _on_table(self, msg) -> None:
        try:
            table = estimates_from_message(msg)
        except PointCloudError as err:
            self.get_logger().warning(f"ignoring a malformed source table: {err}")
            return
        self.session.set_table(table, to_sec(msg.header.stamp), time.monotonic())
        self._tick()

    def _on_pose(self, _t: float, pose) -> None:
        """T_map_base from /odom (+ TF: msg_adapters.tf), with TF's mount where it has one."""
        self.mount = self.poses.current_mount
        if self.base_pose is not None:
            self.odom_distance += float(np.linalg.norm(pose[:3, 3] - self.base_pose[:3, 3]))
        self.base_pose = pose

    # ---- deciding -----------------------------------------------------------------------------
    def _tick(self) -> None:
        session = self.session
        if self.response is not None and not session.core.ready:
            session.set_response(self.response, time.monotonic())
        due = session.due(time.monotonic())
        if due is None:
            return
        if due == LATE:
            self.get_logger().warning(
                f"no map after the dwell ending at {session.pending.dwell_end:.2f} s within "
                f"{self.p['map_wait']} s; deciding with the last one"
            )
        self._decide()

    def _camera_position(self) -> np.ndarray:
        if self.base_pose is not None:
            return (self.base_pose @ self.mount)[:3, 3]
        return self.session.camera_position()

    def _decide(self) -> None:
        core = self.session.core
        t0 = time.perf_counter()
        try:
            clock = self.get_clock().now().nanoseconds * 1e-9
            decision = self.session.decide(clock, self._camera_position())
        except (ValueError, np.linalg.LinAlgError) as err:
            self.get_logger().error(f"planning failed: {err}")
            return
        ms = (time.perf_counter() - t0) * 1e3
        if decision.stop:
            self.get_logger().info(f"mission stopped: {core.describe(decision)}")
        else:
            self._publish_goal(decision.goal)
            self.get_logger().info(
                f"waypoint {core.state.waypoints + 1}: {np.round(decision.goal, 3).tolist()} "
                f"({core.describe(decision)}, {ms:.1f} ms)"
            )
        self._save()
        self._publish_state()

    def _publish_goal(self, camera_goal: np.ndarray) -> None:
        now, frame, position = self.get_clock().now(), self.p["map_frame"], self._camera_position()
        msg = goal_message(camera_goal, position, self.base_pose, self.mount, frame, now.to_msg())
        self.pub_goal.publish(msg)
        self.session.goal_sent(camera_goal, now.nanoseconds * 1e-9)

    # ---- state --------------------------------------------------------------------------------
    def _publish_state(self) -> None:
        stamp = self.get_clock().now().to_msg()
        values, frame = self.session.state_values(self.odom_distance), self.p["map_frame"]
        msg = state_message(values, frame, stamp, self.response_error, NODE_NAME)
        self.pub_state.publish(msg)

    def _on_reset(self, request, response):
        self.session.reset()
        self._save()
        self._publish_state()
        response.success = True
        response.message = "mission reset; waiting for the first dwell"
        self.get_logger().info("mission reset")
        return response


def main(args: list[str] | None = None) -> int:
    return run_node(FimPlanner, args)


if __name__ == "__main__":
    raise SystemExit(main())
