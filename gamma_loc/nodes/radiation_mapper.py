"""``radiation_mapper``: the mapping stage as a node; ``mode`` picks the core (gamma_loc.mapping).

``occupancy`` (the paper) takes the imager's dwells (image + record, paired by ``DwellAssembler``),
``mlem3d`` the events and the odometry (joint 3D MLEM + point-source fits, docs/beyond.md). The
core runs in a ``gamma_loc.mapping.runner.MapperRunner`` (worker thread, snapshot after each
update (mlem3d: suffix ``.mlem3d.npz``), reload on start, final save on shutdown). Published,
latched: the source table ``/radiation_map/estimates``, the voxels, the table's RViz views
(``/radiation_map/sources``, ``/radiation_map/markers``), stamped with the newest data's time;
the voxels only when changed, at most once per ``voxels_min_period`` (docs/ros.md, "Two hosts").
``~/reset``, ``~/save``. Events and poses only enter the runner's queue (``mapping.intake``)."""

from __future__ import annotations

import threading

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import Image, PointCloud2
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from gamma_loc.geometry import pose_from_xyz_rpy
from gamma_loc.geometry.boxes import bounds_error, boxes_error
from gamma_loc.mapping.estimate import ESTIMATORS
from gamma_loc.mapping.factory import MODES, make_mapper
from gamma_loc.mapping.occupancy.algorithm1 import ALPHA_MODES
from gamma_loc.mapping.protocol import SourceSelection
from gamma_loc.mapping.runner import MapperRunner
from gamma_loc.nodes.common import (
    ParamSpec,
    TopicSpec,
    declare_parameters,
    energy_windows_error,
    latched_qos,
    reliable_qos,
    run_node,
)
from msg_adapters.dwell import DwellAssembler
from msg_adapters.estimates import estimates_message, markers_message, poses_message
from msg_adapters.events import pointcloud2_to_hits
from msg_adapters.map_policy import ThrottledVoxelPublisher, VoxelThrottle
from msg_adapters.sequence import SequenceGaps
from msg_adapters.stamps import from_sec
from msg_adapters.tf import TF_PARAMETERS, CameraPoseInput

NODE_NAME = "radiation_mapper"
DEFAULT_SNAPSHOT = "~/.ros/gamma_loc/radiation_map.npz"
EVENTS_DEPTH = 1000  # event batches held for the executor: 10 s of the driver's at 10x sim time


def _ro(name: str, default, description: str, allowed=None, **kw) -> ParamSpec:
    """A read-only parameter (``allowed``: the numeric range)."""
    return ParamSpec(name, default, description, allowed, read_only=True, **kw)


_BOX = "map box in the map frame [xmin, ymin, zmin, xmax, ymax, zmax], m"
PARAMETERS = [
    _ro("bounds", [0.0, 0.0, 0.0, 15.0, 15.0, 15.0], _BOX, (-1e4, 1e4), length=6,
        check=bounds_error),
    _ro("voxel_size", 0.10, "voxel edge, m", (0.01, 2.0)),
    _ro("occupancy_threshold", 0.5,
        "Algorithm 1: p >= this is a positive (counts-weighted) measurement", (0.001, 1.0)),
    _ro("alpha_mode", "counts",  # with the fit, as measured (docs/results.md, the demo)
        "Algorithm 1 weights: 'moving_average', 'listing' (printed bounds) or 'counts'",
        choices=ALPHA_MODES),
    ParamSpec("source_threshold", 0.5,
              "sources: components of m_p >= this (where most dwells agree)", (0.001, 1.0)),
    ParamSpec("source_relative_threshold", 0.7,
              "sources: the core of a component is m_p >= this x the component's peak",
              (0.0, 1.0)),
    ParamSpec("min_source_voxels", 1, "smallest component reported as a source", (1, 1e6)),
    ParamSpec("max_sources", 10, "most source estimates published per isotope", (1, 1000)),
    ParamSpec("publish_threshold", 0.5, "publish voxels with m_p >= this", (0.0, 1.0)),
    ParamSpec("max_published_voxels", 500_000,
              "cap on the voxel cloud; the most probable voxels are kept", (1, 1e8)),
    _ro("voxels_min_period", 0.0, "voxels: at most one cloud per this many s, the newest "
        "sent when it ends (0: every update; msg_adapters.map_policy)", (0.0, 3600.0)),
    _ro("voxels_change_only", False, "voxels: a cloud equal to the last one sent is not resent"),
    _ro("map_frame", "map", "frame of the published map"),
    *[ParamSpec(*row, read_only=True) for row in TF_PARAMETERS],
    _ro("snapshot_path", DEFAULT_SNAPSHOT,
        "map snapshot written after each dwell and reloaded on start ('' disables)"),
    _ro("restore", True, "reload the snapshot on start"),
    _ro("image_topic", "/gamma_camera/image", "dwell sky images"),
    _ro("dwell_topic", "/gamma_camera/dwell", "dwell records"),
    _ro("mode", "occupancy",
        "'occupancy' (the paper: Algorithm 1 on the imager's dwell images) or 'mlem3d' (joint 3D "
        "list-mode MLEM of all events + point-source fits with covariances; docs/beyond.md)",
        choices=MODES),
    _ro("estimator", "fit", "the table: 'fit' (list-mode ML fit of all events seeded by the map; "
        "occupancy then also takes events and odometry) or 'map' (components)",
        choices=ESTIMATORS),
    ParamSpec("fit_obstacles", [0.0] * 0, "occupancy fit: known concrete boxes in the model "
              "(read at start), 6 values each [xmin, ymin, zmin, xmax, ymax, zmax, ...]",
              (-1e4, 1e4), check=boxes_error),
    _ro("mlem3d_isotopes", ["Cs-137"], "mlem3d, occupancy fit: isotopes (energy windows)",
        check=lambda v: energy_windows_error(v, "needs at least one isotope name")),
    _ro("mlem3d_camera_mount", [0.0] * 6,
        "mlem3d: base_link -> gamma_camera [x, y, z (m), roll, pitch, yaw (rad)]",
        (-100.0, 100.0), length=6),
    _ro("mlem3d_events_topic", "/gamma_camera/events", "mlem3d: list-mode events in"),
    _ro("mlem3d_odom_topic", "/odom", "mlem3d: robot odometry in"),
    _ro("mlem3d_coarse_voxel", 0.5, "mlem3d: coarse voxel edge, m", (0.05, 5.0)),
    _ro("mlem3d_levels", 3, "mlem3d: refinements (each halves the voxel)", (0, 6)),
    _ro("mlem3d_iterations", 20, "mlem3d: MLEM iterations on the coarse grid", (1, 1000)),
    _ro("mlem3d_fine_iterations", 15, "mlem3d: MLEM iterations per refinement", (1, 1000)),
    _ro("mlem3d_max_events", 20000, "mlem3d: most events in the 3D MLEM (fit: all)", (100, 1e7)),
    _ro("mlem3d_update_period", 10.0, "mlem3d: seconds between reconstructions", (0.5, 3600.0)),
    _ro("fit_max_sources", 6, "mlem3d: most point sources fitted per isotope", (1, 50)),
    _ro("fit_criterion", "bic", "mlem3d: sources counted by bic or aic", choices=("bic", "aic")),
    _ro("fit_min_camera_time_s", 0.0, "fit: no source within 0.5 m of where the camera spent this "
        "long, s (0: of any pose; 5 with an imager in motion free: drive-bys count)", (0.0, 1e4)),
]  # fmt: skip

_LATCHED_1 = "reliable, transient local, depth 1"
_LATCHED_16 = "reliable, transient local, depth 16"
TOPICS = [
    TopicSpec("/gamma_camera/image", "sensor_msgs/msg/Image", "sub",
              "dwell sky images (32FC1)", _LATCHED_16),
    TopicSpec("/gamma_camera/dwell", "diagnostic_msgs/msg/DiagnosticArray", "sub",
              "dwell records paired with the images", _LATCHED_16),
    TopicSpec("/radiation_map/voxels", "sensor_msgs/msg/PointCloud2", "pub",
              "voxels with m_p >= publish_threshold: x y z intensity FLOAT32, frame map",
              _LATCHED_1),
    TopicSpec("/radiation_map/estimates", "sensor_msgs/msg/PointCloud2", "pub",
              "the source table: one point per source (msg_adapters.estimates), most confident "
              "first", _LATCHED_1),
    TopicSpec("/radiation_map/sources", "geometry_msgs/msg/PoseArray", "pub",
              "source positions for RViz, derived from the table (its order)", _LATCHED_1),
    TopicSpec("/radiation_map/markers", "visualization_msgs/msg/MarkerArray", "pub",
              "source spheres (2 x spread) and labels, derived from the table", _LATCHED_1),
    TopicSpec("~/reset", "std_srvs/srv/Trigger", "srv", "forget every dwell"),
    TopicSpec("~/save", "std_srvs/srv/Trigger", "srv", "write the snapshot now"),
    TopicSpec("/gamma_camera/events", "sensor_msgs/msg/PointCloud2", "sub",
              "mlem3d, or estimator fit: list-mode events", f"reliable, depth {EVENTS_DEPTH}"),
    TopicSpec("/odom", "nav_msgs/msg/Odometry", "sub", "mlem3d, estimator fit: robot pose in map",
              "best effort, depth 50"),
]  # fmt: skip


class RadiationMapper(Node):
    def __init__(self, **node_options) -> None:
        super().__init__(NODE_NAME, **node_options)
        self.p = declare_parameters(self, PARAMETERS)
        self.core = make_mapper(self.p["mode"], self.p)
        self.runner = MapperRunner(
            self.core, str(self.p["snapshot_path"]), self.get_logger(), self.publish,
            extra={"node": self.get_fully_qualified_name()},
        )  # fmt: skip
        if self.p["restore"]:
            self.runner.restore()
        self.bad_messages = 0
        self.event_gaps = SequenceGaps()
        self._publish_lock = threading.Lock()
        latched = latched_qos(1)
        throttle = VoxelThrottle(self.p["voxels_min_period"], self.p["voxels_change_only"])
        self.voxels = ThrottledVoxelPublisher(
            self.create_publisher(PointCloud2, "/radiation_map/voxels", latched), throttle,
            lambda: self.get_clock().now().nanoseconds * 1e-9, self.p["map_frame"],
        )  # fmt: skip
        if throttle.min_period_s > 0:
            self.create_timer(min(1.0, throttle.min_period_s / 4), self.voxels.flush)
        estimates = "/radiation_map/estimates"
        self.pub_estimates = self.create_publisher(PointCloud2, estimates, latched)
        self.pub_sources = self.create_publisher(PoseArray, "/radiation_map/sources", latched)
        self.pub_markers = self.create_publisher(MarkerArray, "/radiation_map/markers", latched)
        self._subscribe_inputs()
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(Trigger, "~/save", self._on_save)
        self.add_on_set_parameters_callback(self._republish_later)
        self._republish_timer = None
        self.publish()
        self.runner.start()
        snapshot = self.runner.snapshot or "off"
        self.get_logger().info(f"ready: {self.core.describe()}, snapshot {snapshot}")

    def _subscribe_inputs(self) -> None:
        if self.core.inputs == "dwells":
            self.assembler = DwellAssembler()
            inbound = latched_qos(16)
            self.create_subscription(Image, self.p["image_topic"], self._on_image, inbound)
            self.create_subscription(
                DiagnosticArray, self.p["dwell_topic"], self._on_record, inbound
            )
        if self.core.inputs == "events" or getattr(self.core, "takes_events", False):
            events, odom = self.p["mlem3d_events_topic"], self.p["mlem3d_odom_topic"]
            self.create_subscription(
                PointCloud2, events, self._on_events, reliable_qos(EVENTS_DEPTH)
            )
            mount = pose_from_xyz_rpy(list(self.p["mlem3d_camera_mount"]))
            put_pose, frame = self.runner.intake.put_pose, self.p["map_frame"]
            self.poses = CameraPoseInput(self, odom, put_pose, mount, frame, params=self.p)
        if self.core.update_period_s:
            self.create_timer(self.core.update_period_s, self.runner.tick)

    # ---- inputs ------------------------------------------------------------------------------
    def _on_image(self, msg) -> None:
        self._add_dwells(self.assembler.add_image(msg))

    def _on_record(self, msg) -> None:
        self._add_dwells(self.assembler.add_record(msg))

    def _add_dwells(self, dwells) -> None:  # an append each: an update never holds it up
        for dwell in dwells:
            self.core.add_dwell(dwell)
        if dwells:
            self.runner.wake()

    def _on_events(self, msg, info=None) -> None:
        if self.event_gaps.add(info):
            lost = f"{self.event_gaps.lost} events message(s) lost on the way in so far"
            self.get_logger().warning(lost, throttle_duration_sec=5.0)
        try:
            hits = pointcloud2_to_hits(msg)
        except (ValueError, TypeError) as err:
            self._bad_message("events", err)
            return
        self.runner.intake.put_events(hits)  # a full queue counts it (logged at close)

    def _bad_message(self, what: str, err: Exception) -> None:
        self.bad_messages += 1
        line = f"malformed {what} message ignored ({self.bad_messages} so far): {err}"
        self.get_logger().warning(line, throttle_duration_sec=10.0)

    # ---- output ------------------------------------------------------------------------------
    def selection(self) -> SourceSelection:
        value = lambda name: self.get_parameter(name).value  # noqa: E731 (read at each call)
        return SourceSelection(
            float(value("source_threshold")), float(value("source_relative_threshold")),
            int(value("min_source_voxels")), int(value("max_sources")),
        )  # fmt: skip

    def publish(self) -> None:
        """The table, the voxels, and the table's RViz views, all stamped with the newest data
        they hold (``MapperCore.data_time``; now while none): a record can come seconds after
        its dwell ended, so only this stamp tells the planner whether a map holds a dwell."""
        frame = self.p["map_frame"]
        t_data = self.core.data_time  # before the outputs: an update meanwhile only adds to them
        table = self.core.estimates(self.selection())
        points = self.core.voxel_points(
            float(self.get_parameter("publish_threshold").value),
            int(self.get_parameter("max_published_voxels").value),
        )
        with self._publish_lock:
            stamp = self.get_clock().now().to_msg() if t_data is None else from_sec(t_data)
            self.voxels.publish(points, stamp)
            self.pub_estimates.publish(estimates_message(table, frame, stamp))
            self.pub_sources.publish(poses_message(table, frame, stamp))
            self.pub_markers.publish(markers_message(table, frame, stamp))

    def _republish_later(self, params):
        # Thresholds changed at run time: republish once the new values are in place.
        if self._republish_timer is None:
            self._republish_timer = self.create_timer(0.05, self._republish_once)
        return SetParametersResult(successful=True)

    def _republish_once(self) -> None:
        timer, self._republish_timer = self._republish_timer, None
        if timer is not None:
            timer.cancel()
            self.destroy_timer(timer)
        self.publish()

    # ---- services ----------------------------------------------------------------------------
    def _on_reset(self, request, response):
        error = self.runner.reset()
        response.success = error is None
        response.message = "map cleared" if error is None else f"map cleared, but {error}"
        self.get_logger().info("map reset")
        return response

    def _on_save(self, request, response):
        path = self.runner.snapshot
        if path is None:
            response.success, response.message = False, "snapshot_path is empty: saving is off"
            return response
        try:
            dt = self.runner.save()
        except OSError as err:
            response.success, response.message = False, f"{path}: {err}"
            return response
        summary = f"{self.core.summary()}, {dt * 1e3:.0f} ms"
        response.success, response.message = True, f"saved {path} ({summary})"
        return response

    def close(self) -> None:
        """Shutdown (run_node calls it on Ctrl-C, SIGINT, SIGTERM): the worker ends after its
        update in progress, and what no snapshot holds yet is written."""
        lost = f"events messages lost on the way in: {self.event_gaps.lost}"
        self.get_logger().info(f"closed: {self.runner.close()}, {lost}")


def main(args: list[str] | None = None) -> int:
    return run_node(RadiationMapper, args)


if __name__ == "__main__":
    raise SystemExit(main())
