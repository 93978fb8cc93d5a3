"""``fim_planner``: the Fisher-information waypoint planner (paper section II-B) as a ROS node.

After each dwell it waits for the map that includes it, then asks the mission state machine
(``gamma_loc.planning.mission``) for the next waypoint and publishes it on ``/goal_pose``; it stops
(and says why on ``/mission/state``) when the estimate's spread falls below ``stop_spread`` or the
time limit passes.

Inputs
- dwells: ``/gamma_camera/dwell`` + ``/gamma_camera/image`` (``msg_adapters.dwell``), the camera
  pose, counts and sky image of each dwell; the image's strongest pixel is the peak direction
  used to bootstrap before the map has a 3D estimate;
- the map: ``/radiation_map/sources`` (PoseArray, most confident first) and
  ``/radiation_map/markers``, whose ``sources`` spheres carry each estimate's spread (diameter
  ``max(2 spread, voxel)``: the mapper's figure from ``gamma_loc.mapping.spread_of``) and whose
  labels name the isotope. The map of a dwell is the first one stamped at or after its end;
- ``/odom``: the robot pose (camera = odom pose x ``camera_mount``).

``/mission/state`` (diagnostic_msgs/DiagnosticArray, latched) holds one status
``gamma_loc/mission`` whose key/values are listed in :data:`STATE_KEYS`.

Restart: the mission's dwell history is saved atomically to ``state_file`` after every change and
restored on start; the latched map and ``/odom`` give the latest estimate and pose. A dwell that
arrived but was not decided on before a crash is decided on right after the restart.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from gamma_loc.geometry import pose_from_xyz_rpy
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.mapping.occupancy.grid import dwell_key
from gamma_loc.nodes import planner_multi
from gamma_loc.nodes.common import ParamSpec, TopicSpec, declare_parameters, latched_qos, run_node
from gamma_loc.planning.environment import Environment
from gamma_loc.planning.mission import (
    STOP_CONVERGED,
    DwellObservation,
    Mission,
    MissionConfig,
    SourceEstimate,
)
from gamma_loc.planning.search import SearchSettings
from gamma_loc.planning.steps import AdaptiveStep, FixedStep

NODE_NAME = "fim_planner"
DEFAULT_STATE_FILE = "~/.ros/gamma_loc/fim_planner_state.json"
STATE_STATUS_NAME = "gamma_loc/mission"
STATE_KEYS = (
    "phase",  # waiting | planning | moving | stopped
    "waypoints",  # dwells made
    "dwell_s",  # total dwell time
    "distance_m",  # straight lines between dwell positions
    "odom_distance_m",  # path length integrated from /odom
    "elapsed_s",  # mission time (dwells + travel)
    "spread_m",  # spread of the targeted estimate (inf: none yet)
    "geometry_sd_m",  # bearing CRLB of the dwells about the target (the stop guard)
    "stop_reason",  # '' while running, else one of planning.mission.STOP_REASONS
    "target_kind",  # map | triangulated | peak_ray | centre
    "target_x",
    "target_y",
    "target_z",
    "goal_x",
    "goal_y",
    "goal_z",
    "step_m",
    "d_range_m",
    "d_bearing_m",
    "q0",  # photons/s at 1 m in use
    "decisions",
)


def _check_bounds(value) -> str | None:
    if len(value) != 6:
        return "expected 6 values [xmin, ymin, zmin, xmax, ymax, zmax]"
    if not all(value[i + 3] > value[i] for i in range(3)):
        return "each max must exceed its min"
    return None


def _check_obstacles(value) -> str | None:
    if len(value) % 6:
        return "expected 6 values per box [xmin, ymin, zmin, xmax, ymax, zmax, ...]"
    for k in range(0, len(value), 6):
        if _check_bounds(value[k : k + 6]):
            return f"box {k // 6}: each max must exceed its min"
    return None


PARAMETERS = [
    ParamSpec(
        "bounds",
        [0.0, 0.0, 0.0, 15.0, 15.0, 15.0],
        "where waypoints may go [xmin, ymin, zmin, xmax, ymax, zmax], m (map frame)",
        range=(-1e4, 1e4),
        length=6,
        check=_check_bounds,
    ),
    ParamSpec(
        "obstacles",
        [0.0] * 0,
        "axis-aligned boxes to avoid, 6 values each [xmin, ymin, zmin, xmax, ymax, zmax, ...]",
        range=(-1e4, 1e4),
        check=_check_obstacles,
    ),
    ParamSpec("margin", 0.25, "clearance from bounds and obstacles, m", range=(0.0, 10.0)),
    ParamSpec("step_mode", "adaptive", "step policy", choices=("adaptive", "fixed")),
    ParamSpec("fixed_step", 2.0, "step of the fixed policy, m", range=(0.05, 50.0)),
    ParamSpec("eta_r", 0.50, "eq. 14 aggressiveness eta_R", range=(0.0, 10.0)),
    ParamSpec("eta_b", 0.15, "eq. 15 aggressiveness eta_B", range=(0.0, 10.0)),
    ParamSpec("xi", 50.0, "eq. 14-15 stability factor xi", range=(0.0, 1e6)),
    ParamSpec("alpha", 0.602, "eq. 14-15 decay exponent alpha", range=(0.0, 5.0)),
    ParamSpec("min_step", 0.1, "adaptive step clamp, lower end, m", range=(0.01, 50.0)),
    ParamSpec("max_step", 6.0, "adaptive step clamp, upper end, m", range=(0.01, 100.0)),
    ParamSpec("planar", False, "ground robot: stay at the first dwell's height"),
    ParamSpec(
        "standoff", 2.0, "no waypoint closer than this to the estimate, m", range=(0.0, 50.0)
    ),
    ParamSpec(
        "q0",
        0.0,
        "photons/s striking the crystal at 1 m from the source (0: estimate from the counts)",
        range=(0.0, 1e12),
    ),
    ParamSpec(
        "nominal_dwell",
        0.0,
        "dwell time assumed for the next waypoint, s (0: median of past dwells)",
        range=(0.0, 1e5),
    ),
    ParamSpec("bearing_sigma", 0.05, "bearing sigma of one dwell's image, rad", range=(1e-4, 1.5)),
    ParamSpec(
        "stop_spread", 0.15, "stop when the estimate's spread is below this, m", (1e-3, 100)
    ),
    ParamSpec(
        "stop_geometry",
        0.15,
        "guard: only stop when the dwells' bearing CRLB about the estimate is below this, m "
        "(0 disables)",
        range=(0.0, 1e3),
    ),
    ParamSpec("time_limit", 1800.0, "stop after this much mission time, s", range=(1.0, 1e7)),
    ParamSpec("max_waypoints", 200, "stop after this many dwells", range=(1, 100000)),
    ParamSpec("isotope", "", "isotope whose dwells and sources drive the mission ('' = any)"),
    ParamSpec(
        "camera_mount",
        [0.0] * 6,
        "base_link -> gamma_camera [x, y, z, roll, pitch, yaw] (m, rad)",
        range=(-1e3, 1e3),
        length=6,
    ),
    ParamSpec(
        "map_wait",
        5.0,
        "wall seconds to wait for the map that includes a dwell before deciding without it",
        range=(0.0, 600.0),
    ),
    ParamSpec("map_frame", "map", "frame of goals and estimates", read_only=True),
    ParamSpec(
        "state_file",
        DEFAULT_STATE_FILE,
        "mission history saved after each change and restored on start ('' disables)",
        read_only=True,
    ),
    ParamSpec("restore", True, "restore the mission from state_file on start", read_only=True),
    ParamSpec("state_period", 1.0, "seconds (wall) between /mission/state messages", (0.05, 60)),
    ParamSpec("azimuth_steps", 72, "heading search: global grid over psi", range=(8, 3600)),
    ParamSpec("elevation_steps", 37, "heading search: global grid over phi", range=(3, 1801)),
]

TOPICS = [
    TopicSpec(
        "/gamma_camera/dwell",
        "diagnostic_msgs/msg/DiagnosticArray",
        "sub",
        "dwell records (msg_adapters.dwell)",
        "reliable, transient local, depth 16",
    ),
    TopicSpec(
        "/gamma_camera/image",
        "sensor_msgs/msg/Image",
        "sub",
        "dwell sky images (peak direction for the bootstrap)",
        "reliable, transient local, depth 16",
    ),
    TopicSpec(
        "/radiation_map/sources",
        "geometry_msgs/msg/PoseArray",
        "sub",
        "source estimates",
        "reliable, transient local, depth 1",
    ),
    TopicSpec(
        "/radiation_map/markers",
        "visualization_msgs/msg/MarkerArray",
        "sub",
        "spread and isotope of each estimate",
        "reliable, transient local, depth 1",
    ),
    TopicSpec("/odom", "nav_msgs/msg/Odometry", "sub", "robot pose in map"),
    TopicSpec(
        "/goal_pose",
        "geometry_msgs/msg/PoseStamped",
        "pub",
        "next waypoint (base_link goal in map)",
        "reliable, transient local, depth 1",
    ),
    TopicSpec(
        "/mission/state",
        "diagnostic_msgs/msg/DiagnosticArray",
        "pub",
        "mission progress and stop reason (STATE_KEYS)",
        "reliable, transient local, depth 1",
    ),
    TopicSpec("~/reset", "std_srvs/srv/Trigger", "srv", "forget the mission; start a new one"),
]

# strategy: multi (several sources, exploration; beyond the paper): gamma_loc.nodes.planner_multi
PARAMETERS += [planner_multi.STRATEGY_PARAMETER, *planner_multi.PARAMETERS]
TOPICS += planner_multi.TOPICS


def mission_config(p: dict) -> MissionConfig:
    """MissionConfig from the node's parameter values (also used by ``gamma-loc demo``)."""
    b = np.asarray(p["bounds"], dtype=float).reshape(2, 3)
    obs = np.asarray(p["obstacles"], dtype=float).reshape(-1, 2, 3)
    env = Environment.from_bounds(b, obstacles=[(o[0], o[1]) for o in obs], margin=p["margin"])
    if p["step_mode"] == "fixed":
        step: FixedStep | AdaptiveStep = FixedStep(float(p["fixed_step"]))
    else:
        step = AdaptiveStep(
            eta_r=float(p["eta_r"]),
            eta_b=float(p["eta_b"]),
            xi=float(p["xi"]),
            alpha=float(p["alpha"]),
            min_step_m=float(p["min_step"]),
            max_step_m=max(float(p["max_step"]), float(p["min_step"])),
        )
    return MissionConfig(
        environment=env,
        step=step,
        planar=bool(p["planar"]),
        standoff_m=float(p["standoff"]),
        q0=float(p["q0"]),
        nominal_dwell_s=float(p["nominal_dwell"]),
        sigma_b=float(p["bearing_sigma"]),
        stop_spread_m=float(p["stop_spread"]),
        stop_geometry_m=float(p["stop_geometry"]),
        time_limit_s=float(p["time_limit"]),
        max_waypoints=int(p["max_waypoints"]),
        search=SearchSettings(
            n_azimuth=int(p["azimuth_steps"]), n_elevation=int(p["elevation_steps"])
        ),
    )


def peak_direction(dwell) -> np.ndarray | None:
    """Map-frame unit vector of a dwell's strongest image peak; None for an empty image.

    The imager's refined peak (``extra.peak_azimuth_deg`` / ``peak_elevation_deg``, camera frame)
    when the record carries it, else the image's largest pixel.
    """
    pose = dwell.camera_pose
    extra = dwell.extra or {}
    if "peak_azimuth_deg" in extra and "peak_elevation_deg" in extra:
        az = math.radians(extra["peak_azimuth_deg"])
        el = math.radians(extra["peak_elevation_deg"])
        d = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        return pose[:3, :3] @ d
    img = np.asarray(dwell.image, dtype=np.float64)
    if img.size == 0 or not np.isfinite(img).all() or img.max() <= 0:
        return None
    grid = SkyGrid.for_image(img)
    return pose[:3, :3] @ grid.directions[int(np.argmax(img))]


def estimates_from_messages(sources_msg, markers_msg) -> list[SourceEstimate]:
    """Estimates from the mapper's PoseArray and the spheres / labels of its MarkerArray."""
    spread: dict[int, float] = {}
    isotope: dict[int, str] = {}
    if markers_msg is not None:
        for m in markers_msg.markers:
            if m.ns == "sources":
                spread[m.id] = 0.5 * float(m.scale.x)
            elif m.ns == "labels" and m.text:
                isotope[m.id] = m.text.split()[0]
    out = []
    for n, pose in enumerate(sources_msg.poses):
        pos = np.array([pose.position.x, pose.position.y, pose.position.z])
        out.append(SourceEstimate(pos, spread.get(n, math.inf), isotope.get(n, "")))
    return out


# --- mission history on disk -----------------------------------------------------------------


def _dwell_to_json(d: DwellObservation) -> dict:
    return {
        "position": [float(v) for v in d.position],
        "start": d.start,
        "end": d.end,
        "counts": int(d.counts),
        "peak": None if d.peak_direction is None else [float(v) for v in d.peak_direction],
        "imaged_events": int(d.imaged_events),
    }


def _dwell_from_json(v: dict) -> DwellObservation:
    peak = v.get("peak")
    return DwellObservation(
        np.asarray(v["position"], dtype=float),
        float(v["start"]),
        float(v["end"]),
        int(v["counts"]),
        None if peak is None else np.asarray(peak, dtype=float),
        int(v.get("imaged_events", 0)),
    )


def save_history(path: Path, payload: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def goal_message(camera_goal, camera_position, base_pose, mount, frame: str, stamp):
    """PoseStamped of the base_link goal that brings the camera to ``camera_goal``: the planner
    plans camera positions, the robot carries the camera at its mount; yaw along the move."""
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import Header

    from gamma_loc.geometry import make_pose, rpy_to_matrix
    from msg_adapters.transforms import matrix_to_pose

    rot = np.eye(3) if base_pose is None else base_pose[:3, :3]
    base_goal = np.asarray(camera_goal, dtype=float) - rot @ mount[:3, 3]
    d = np.asarray(camera_goal, dtype=float) - camera_position
    yaw = math.atan2(d[1], d[0]) if math.hypot(d[0], d[1]) > 1e-9 else 0.0
    msg = PoseStamped(header=Header(frame_id=frame, stamp=stamp))
    msg.pose = matrix_to_pose(make_pose(base_goal, rpy_to_matrix(0.0, 0.0, yaw)))
    return msg


def state_message(values: dict[str, str], frame: str, stamp, error: str = ""):
    """The ``/mission/state`` DiagnosticArray: level OK, or WARN when stopped other than
    converged, or ERROR with ``error``; message the phase or ``stopped: <reason>``."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from std_msgs.msg import Header

    reason = values.get("stop_reason", "")
    if error:
        level, text = DiagnosticStatus.ERROR, error
    elif reason:
        level = DiagnosticStatus.OK if reason == STOP_CONVERGED else DiagnosticStatus.WARN
        text = f"stopped: {reason}"
    else:
        level, text = DiagnosticStatus.OK, values["phase"]
    msg = DiagnosticArray(header=Header(frame_id=frame, stamp=stamp))
    msg.status.append(
        DiagnosticStatus(
            level=level,
            name=STATE_STATUS_NAME,
            message=text,
            hardware_id=NODE_NAME,
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
    )
    return msg


def make_node():
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray, PoseStamped
    from nav_msgs.msg import Odometry
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from sensor_msgs.msg import Image
    from std_srvs.srv import Trigger
    from visualization_msgs.msg import MarkerArray

    from msg_adapters.dwell import DwellAssembler
    from msg_adapters.stamps import to_sec
    from msg_adapters.transforms import odometry_to_matrix

    class FimPlanner(Node):
        def __init__(self) -> None:
            super().__init__(NODE_NAME)
            self.p = declare_parameters(self, PARAMETERS)
            try:
                self.config = mission_config(self.p)
            except ValueError as err:
                from gamma_loc.nodes.common import ParameterRejected

                raise ParameterRejected(f"{NODE_NAME}: invalid parameters: {err}") from err
            self.multi = None
            if self.p["strategy"] == "multi":  # gamma_loc.nodes.planner_multi owns the rest
                self.multi = planner_multi.MultiStrategy(self, self.p, self.config)
                return
            self.mount = pose_from_xyz_rpy(self.p["camera_mount"])
            path = str(self.p["state_file"])
            self.state_path = Path(path).expanduser() if path else None
            self.mission = Mission(self.config)
            # (id, start, end): a restarted imager numbers its dwells from 0 again
            self.seen_dwells: set[tuple[int, float, float]] = set()
            self.last_goal: np.ndarray | None = None
            self.last_goal_time = -math.inf  # node-clock seconds when it was published
            # (dwell end, wall time its record arrived, wall deadline to wait for its map)
            self.pending: tuple[float, float, float] | None = None
            if self.state_path is not None and self.p["restore"]:
                self._restore()
            self.base_pose: np.ndarray | None = None
            self.odom_distance = 0.0
            self.sources_msg = None
            self.markers_msg = None
            self.sources_arrival = -math.inf
            self.markers_arrival = -math.inf
            self.assembler = DwellAssembler()

            latched = latched_qos(1)
            self.pub_goal = self.create_publisher(PoseStamped, "/goal_pose", latched)
            self.pub_state = self.create_publisher(DiagnosticArray, "/mission/state", latched)
            inbound = latched_qos(16)
            self.create_subscription(DiagnosticArray, "/gamma_camera/dwell", self._on_rec, inbound)
            self.create_subscription(Image, "/gamma_camera/image", self._on_image, inbound)
            self.create_subscription(
                PoseArray, "/radiation_map/sources", self._on_sources, latched
            )
            self.create_subscription(
                MarkerArray, "/radiation_map/markers", self._on_markers, latched
            )
            self.create_subscription(Odometry, "/odom", self._on_odom, 50)
            self.create_service(Trigger, "~/reset", self._on_reset)
            # Waiting for the map and publishing the state run on wall time: the latency they
            # cover is processing, which does not speed up with simulated time.
            wall = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(0.05, self._tick, clock=wall)
            self.create_timer(float(self.p["state_period"]), self._publish_state, clock=wall)
            self._publish_state()
            self.get_logger().info(
                f"ready: {self.p['step_mode']} steps, stop at spread < {self.p['stop_spread']} m "
                f"or {self.p['time_limit']:.0f} s; {self.mission.state.waypoints} dwell(s) "
                f"restored from {self.state_path or 'nowhere'}"
            )

        # ---- persistence ----------------------------------------------------------------------
        def _restore(self) -> None:
            try:
                data = json.loads(self.state_path.read_text())
                dwells = [_dwell_from_json(v) for v in data["dwells"]]
            except FileNotFoundError:
                return
            except (OSError, ValueError, KeyError, TypeError) as err:
                self.get_logger().error(f"ignoring mission state {self.state_path}: {err}")
                return
            m = Mission.restore(
                self.config,
                dwells,
                int(data.get("decisions", 0)),
                data.get("start_time"),
                str(data.get("stop_reason", "")),
            )
            self.mission = m
            self.seen_dwells = {
                tuple(k) for k in data.get("dwell_ids", []) if isinstance(k, list) and len(k) == 3
            }
            goal = data.get("last_goal")
            self.last_goal = None if goal is None else np.asarray(goal, dtype=float)
            t_goal = data.get("last_goal_time")
            self.last_goal_time = -math.inf if t_goal is None else float(t_goal)
            if not m.state.stopped and dwells and m.state.decisions < len(dwells):
                # The last dwell was never decided on: decide as soon as the map is in.
                now = time.monotonic()
                self.pending = (dwells[-1].end, now, now + float(self.p["map_wait"]))

        def _save(self) -> None:
            if self.state_path is None:
                return
            m = self.mission
            payload = {
                "start_time": m.start_time,
                "dwells": [_dwell_to_json(d) for d in m.dwells],
                "dwell_ids": [list(k) for k in sorted(self.seen_dwells)],
                "decisions": m.state.decisions,
                "stop_reason": m.state.stop_reason,
                "last_goal": None if self.last_goal is None else self.last_goal.tolist(),
                "last_goal_time": self.last_goal_time if self.last_goal is not None else None,
            }
            try:
                save_history(self.state_path, payload)
            except OSError as err:
                self.get_logger().error(f"mission state {self.state_path} not written: {err}")

        # ---- inputs ---------------------------------------------------------------------------
        def _on_image(self, msg) -> None:
            self._on_dwells(self.assembler.add_image(msg))

        def _on_rec(self, msg) -> None:
            self._on_dwells(self.assembler.add_record(msg))

        def _on_dwells(self, dwells) -> None:
            want = str(self.p["isotope"])
            for d in dwells:
                key = dwell_key(d)
                if key in self.seen_dwells or (want and d.isotope != want):
                    continue
                self.seen_dwells.add(key)
                if self.mission.state.stopped:
                    continue
                if d.start < self.last_goal_time - 1e-6:
                    # Begun before the last goal went out: more data at the previous waypoint
                    # (the imager restarts a dwell while the robot waits), not a new waypoint.
                    self.get_logger().info(
                        f"dwell {d.dwell_id} began before the last goal; not a new waypoint"
                    )
                    continue
                obs = DwellObservation(
                    position=d.camera_position.copy(),
                    start=float(d.start),
                    end=float(d.end),
                    counts=int(d.counts),
                    peak_direction=peak_direction(d),
                    imaged_events=int(d.imaged_events),
                )
                self.mission.add_dwell(obs)
                now = time.monotonic()
                self.pending = (obs.end, now, now + float(self.p["map_wait"]))
                self.get_logger().info(
                    f"dwell {d.dwell_id} ({d.isotope}): {d.duration:.1f} s, {d.counts} counts, "
                    f"{d.imaged_events} cones at {np.round(obs.position, 2).tolist()}"
                )
                self._save()
            if dwells:
                self._publish_state()  # says at once whether the dwell is being planned on
            self._tick()

        def _on_sources(self, msg) -> None:
            self.sources_msg = msg
            self.sources_arrival = time.monotonic()
            self._tick()

        def _on_markers(self, msg) -> None:
            self.markers_msg = msg
            self.markers_arrival = time.monotonic()
            self._tick()

        def _on_odom(self, msg) -> None:
            try:
                pose = odometry_to_matrix(msg)
            except ValueError:
                return
            if self.base_pose is not None:
                self.odom_distance += float(np.linalg.norm(pose[:3, 3] - self.base_pose[:3, 3]))
            self.base_pose = pose

        # ---- deciding -------------------------------------------------------------------------
        def _map_is_current(self, dwell_end: float, dwell_arrival: float) -> bool:
            """The latest map includes the dwell: stamped at or after its end, or received after
            its record (clocks of the imager and the mapper need not agree to the millisecond)."""
            s = self.sources_msg
            if s is None:
                return False
            newer = (
                to_sec(s.header.stamp) + 1e-6 >= dwell_end or self.sources_arrival > dwell_arrival
            )
            if not newer:
                return False
            if not s.poses:
                return True  # nothing to pair with markers
            # The markers (spread, isotope) of the same publication must be in too.
            m = self.markers_msg
            return (
                m is not None
                and self.markers_arrival >= self.sources_arrival - 1.0
                and any(x.ns == "sources" and x.header.stamp == s.header.stamp for x in m.markers)
            )

        def _estimate(self) -> SourceEstimate | None:
            if self.sources_msg is None:
                return None
            est = estimates_from_messages(self.sources_msg, self.markers_msg)
            want = str(self.p["isotope"])
            if want:
                est = [e for e in est if e.isotope in ("", want)]
            return est[0] if est else None

        def _tick(self) -> None:
            if self.pending is None or self.mission.state.stopped:
                return
            dwell_end, arrival, deadline = self.pending
            current = self._map_is_current(dwell_end, arrival)
            if not current and time.monotonic() < deadline:
                return
            if not current:
                self.get_logger().warning(
                    f"no map after the dwell ending at {dwell_end:.2f} s within "
                    f"{self.p['map_wait']} s; deciding with the last one"
                )
            self.pending = None
            self._decide()

        def _camera_position(self) -> np.ndarray:
            if self.base_pose is not None:
                return (self.base_pose @ self.mount)[:3, 3]
            return self.mission.dwells[-1].position

        def _decide(self) -> None:
            self.mission.set_estimate(self._estimate())
            now = self.get_clock().now().nanoseconds * 1e-9
            t0 = time.perf_counter()
            try:
                decision = self.mission.decide(now, self._camera_position())
            except (ValueError, np.linalg.LinAlgError) as err:
                self.get_logger().error(f"planning failed: {err}")
                return
            ms = (time.perf_counter() - t0) * 1e3
            if decision.stop:
                st = self.mission.state
                self.get_logger().info(
                    f"mission stopped: {decision.reason} after {st.waypoints} waypoints, "
                    f"{st.dwell_s:.0f} s dwelling, {st.distance_m:.2f} m, "
                    f"spread {st.spread_m:.3f} m"
                )
            else:
                self._publish_goal(decision.goal)
                self.get_logger().info(
                    f"waypoint {self.mission.state.waypoints + 1}: "
                    f"{np.round(decision.goal, 3).tolist()} (step {decision.step.step_m:.2f} m, "
                    f"target {decision.reason}, spread {self.mission.state.spread_m:.3f} m, "
                    f"{ms:.1f} ms)"
                )
            self._save()
            self._publish_state()

        def _publish_goal(self, camera_goal: np.ndarray) -> None:
            now = self.get_clock().now()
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

        # ---- state ----------------------------------------------------------------------------
        def _phase(self) -> str:
            st = self.mission.state
            if st.stopped:
                return "stopped"
            if self.pending is not None:
                return "planning"
            if st.decisions and st.decisions >= st.waypoints:
                return "moving"
            return "waiting"

        def state_values(self) -> dict[str, str]:
            st = self.mission.state
            last = self.mission.last_goal_decision
            nan3 = [math.nan] * 3
            target = nan3 if last is None or last.target is None else list(last.target)
            goal = nan3 if last is None or last.goal is None else list(last.goal)
            step = last.step if last is not None else None
            return {
                "phase": self._phase(),
                "waypoints": str(st.waypoints),
                "dwell_s": repr(float(st.dwell_s)),
                "distance_m": repr(float(st.distance_m)),
                "odom_distance_m": repr(float(self.odom_distance)),
                "elapsed_s": repr(float(st.elapsed_s)),
                "spread_m": repr(float(st.spread_m)),
                "geometry_sd_m": repr(float(st.geometry_sd_m)),
                "stop_reason": st.stop_reason,
                "target_kind": st.target_kind,
                "target_x": repr(float(target[0])),
                "target_y": repr(float(target[1])),
                "target_z": repr(float(target[2])),
                "goal_x": repr(float(goal[0])),
                "goal_y": repr(float(goal[1])),
                "goal_z": repr(float(goal[2])),
                "step_m": repr(float(step.step_m) if step else math.nan),
                "d_range_m": repr(float(step.d_range_m) if step else math.nan),
                "d_bearing_m": repr(float(step.d_bearing_m) if step else math.nan),
                "q0": repr(float(last.q0) if last is not None else math.nan),
                "decisions": str(st.decisions),
            }

        def _publish_state(self) -> None:
            stamp = self.get_clock().now().to_msg()
            self.pub_state.publish(state_message(self.state_values(), self.p["map_frame"], stamp))

        def _on_reset(self, request, response):
            self.mission = Mission(self.config)
            self.pending = None
            self.last_goal = None
            self.last_goal_time = -math.inf
            self._save()
            self._publish_state()
            response.success = True
            response.message = "mission reset; waiting for the first dwell"
            self.get_logger().info("mission reset")
            return response

    return FimPlanner()


def main(args: list[str] | None = None) -> int:
    return run_node(make_node, args)


if __name__ == "__main__":
    raise SystemExit(main())
