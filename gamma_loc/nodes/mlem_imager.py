"""``mlem_imager``: dwell detection and 4pi list-mode MLEM, one sky image per dwell and isotope.

Subscribes ``/gamma_camera/events`` (PointCloud2, DESIGN.md s.4), ``/odom``, ``/tf`` and
``/tf_static``. Camera pose = TF's ``map_frame -> ... -> camera_frame`` at each odometry stamp,
or, where TF does not connect them, the odometry pose composed with ``camera_mount``
([x, y, z, roll, pitch, yaw], base_link -> gamma_camera; ``msg_adapters.tf``). With
``publish_mount`` the node owns the mount and latches it on ``/tf_static`` (TF times:
``tf_hold_s``, ``tf_wait_s``). A dwell starts once the robot has been still for ``settle_time``
and ends at ``min_cones`` imageable events, after ``max_dwell`` s or when the robot moves
(:mod:`gamma_loc.imaging.dwells`). With ``motion: free`` it images while the robot moves instead:
the stream is cut into slices of ``slice_s`` seconds, every event is posed with the odometry at
its own time, and each slice is a dwell at the slice's middle pose
(:mod:`gamma_loc.imaging.slicer`). For each configured isotope (or ``LO:HI`` keV window) it
publishes the MLEM image on ``/gamma_camera/image`` (32FC1, expected counts, reliable + transient
local, the last 16 dwells latched) and one ``/gamma_camera/dwell`` record (``msg_adapters.dwell``).
Imaging runs on a worker thread so that events keep flowing while MLEM works. Malformed clouds and
garbage events never stop it: they are counted and reported on ``/diagnostics``.
"""

from __future__ import annotations

import queue
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import Image, PointCloud2

from gamma_loc.geometry import pose_from_xyz_rpy
from gamma_loc.imaging.config import RANGES, SENSITIVITY_CHOICES, SEQUENCING_CHOICES
from gamma_loc.imaging.dwells import DWELL_RANGES, Dwell
from gamma_loc.imaging.imager import dwell_report, imager_from_parameters
from gamma_loc.imaging.slicer import SLICE_RANGES
from gamma_loc.imaging.trackers import MOTION_CHOICES
from gamma_loc.nodes.common import (
    ParamSpec,
    TopicSpec,
    declare_parameters,
    energy_windows_error,
    latched_qos,
    reliable_qos,
    run_node,
)
from msg_adapters.dwell import dwell_to_messages
from msg_adapters.events import pointcloud2_to_hits
from msg_adapters.tf import TF_PARAMETERS, CameraPoseInput, publish_mount

NODE_NAME = "mlem_imager"
# Dwells kept latched: a mapper or planner restarted after a crash still gets every dwell made
# while it was down (DESIGN.md s.4 asks for depth 1; depth-1 subscribers get the last one).
LATCHED_DWELLS = 16


def _check_windows(value) -> str | None:
    return energy_windows_error(value, "needs at least one isotope name or LO:HI window")


def _spec(name: str, default, description: str, *, read_only: bool = True) -> ParamSpec:
    rng = RANGES.get(name) or DWELL_RANGES.get(name) or SLICE_RANGES.get(name)
    return ParamSpec(name, default, description, range=rng, read_only=read_only)


PARAMETERS = [
    ParamSpec(
        "isotopes",
        ["Cs-137"],
        "one image per entry: an isotope name (its lines' energy windows) or LO:HI keV",
        read_only=True,
        check=_check_windows,
    ),
    ParamSpec(
        "camera_mount",
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        "base_link -> gamma_camera [x, y, z (m), roll, pitch, yaw (rad)]",
        range=(-100.0, 100.0),
        length=6,
        read_only=True,
    ),
    _spec("settle_time", 1.0, "s the robot must be still before a dwell starts"),
    _spec("max_dwell", 120.0, "longest dwell, s"),
    _spec("min_cones", 400, "imageable events (>= 2 hits, in a window) that complete a dwell"),
    _spec("position_tolerance", 0.02, "movement below this (m) counts as still"),
    _spec("angle_tolerance_deg", 2.0, "rotation below this (deg) counts as still"),
    _spec("min_duration", 1.0, "dwells shorter than this (s) are dropped"),
    _spec("dwell_floor", 0.0, "a dwell that reached min_cones sooner goes on to this, s (near "
          "a hot source: fewer, fuller dwells than the imager could keep up with; 0: off)"),
    ParamSpec(
        "motion",
        "dwell",
        "dwell: image where the robot stands still (the paper); free: image while it moves, "
        "in slices of slice_s with every event posed at its own time",
        choices=MOTION_CHOICES,
        read_only=True,
    ),
    _spec("slice_s", 10.0, "motion free: length of one slice (one dwell record), s"),
    _spec("max_gap_s", 0.5, "motion free: events this far (s) from any odometry are not imaged"),
    ParamSpec(
        "assume_static",
        False,
        "no odometry: the camera stands still at the map origin (bench and lab use)",
        read_only=True,
    ),
    _spec("resolution_deg", 2.0, "sky grid step (equirectangular), deg"),
    _spec("iterations", 30, "MLEM iterations"),
    _spec("tolerance", 0.0, "stop MLEM early when sum |change| / events < this (0: never)"),
    _spec("window_fwhm", 1.5, "energy window half-width, in FWHM of the line"),
    _spec("max_sigma_deg", 30.0, "cones wider than this are not imaged, deg"),
    _spec("kernel_cutoff_sigma", 2.0, "ring kernel truncated at this many sigma"),
    ParamSpec(
        "sequencing",
        "likelihood",
        "interaction order: path likelihood or largest deposit first (2-hit events)",
        choices=SEQUENCING_CHOICES,
        read_only=True,
    ),
    ParamSpec(
        "sensitivity",
        "analytic",
        "s_j model: analytic interaction area or uniform",
        choices=SENSITIVITY_CHOICES,
        read_only=True,
    ),
    _spec("peak_min_separation_deg", 20.0, "peaks closer than this are merged, deg"),
    _spec("peak_min_relative", 0.2, "peaks below this fraction of the maximum are ignored"),
    ParamSpec("events_topic", "/gamma_camera/events", "list-mode events in", read_only=True),
    ParamSpec("odom_topic", "/odom", "robot odometry in", read_only=True),
    ParamSpec("image_topic", "/gamma_camera/image", "sky images out", read_only=True),
    ParamSpec("dwell_topic", "/gamma_camera/dwell", "dwell records out", read_only=True),
    ParamSpec("camera_frame", "gamma_camera", "frame of the sky image", read_only=True),
    ParamSpec("base_frame", "base_link", "robot frame the mount hangs from", read_only=True),
    ParamSpec(
        "publish_mount",
        False,
        "own the mount: latch camera_mount as base_frame -> camera_frame on /tf_static",
        read_only=True,
    ),
    ParamSpec("map_frame", "map", "frame of the dwell record's camera pose", read_only=True),
    ParamSpec("diagnostics_period", 1.0, "seconds between /diagnostics", (0.05, 60.0)),
    *[ParamSpec(*row, read_only=True) for row in TF_PARAMETERS],
]

TOPICS = [
    TopicSpec(
        "/gamma_camera/events",
        "sensor_msgs/msg/PointCloud2",
        "sub",
        "list-mode events (DESIGN.md s.4)",
        "reliable, depth 100",
    ),
    TopicSpec("/odom", "nav_msgs/msg/Odometry", "sub", "robot pose, any frame TF links to map",
              "best effort, depth 50"),
    TopicSpec("/tf", "tf2_msgs/msg/TFMessage", "sub", "map -> odom -> base_link (optional)"),
    TopicSpec(
        "/tf_static",
        "tf2_msgs/msg/TFMessage",
        "pub",
        "sub: base_link -> gamma_camera; pub with publish_mount",
        "reliable, transient local, depth 100",
    ),
    TopicSpec(
        "/gamma_camera/image",
        "sensor_msgs/msg/Image",
        "pub",
        "32FC1 MLEM sky image per dwell and isotope (expected counts, DESIGN.md s.3)",
        "reliable, transient local, depth 16 x isotopes (the last 16 dwells)",
    ),
    TopicSpec(
        "/gamma_camera/dwell",
        "diagnostic_msgs/msg/DiagnosticArray",
        "pub",
        "dwell record (msg_adapters.dwell): pose, times, counts, peaks",
        "reliable, transient local, depth 16 (the last 16 dwells)",
    ),
    TopicSpec(
        "/diagnostics",
        "diagnostic_msgs/msg/DiagnosticArray",
        "pub",
        "received / garbage / malformed counts, dwell state, last dwell",
    ),
]


class MlemImager(Node):
    """ROS glue around :class:`gamma_loc.imaging.imager.ImagerCore`: callbacks feed it under a
    lock, a worker thread images the dwells it completes and publishes them."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.p = declare_parameters(self, PARAMETERS)
        self.core = imager_from_parameters(self.p)
        self.lock = threading.Lock()  # guards the tracker and counters between callbacks
        n_iso = len(self.core.windows)
        self.pub_image = self.create_publisher(
            Image, self.p["image_topic"], latched_qos(LATCHED_DWELLS * max(1, n_iso))
        )
        self.pub_dwell = self.create_publisher(
            DiagnosticArray, self.p["dwell_topic"], latched_qos(LATCHED_DWELLS)
        )
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(
            PointCloud2, self.p["events_topic"], self._on_events, reliable_qos(100)
        )
        self._pose_input()
        self.jobs: queue.Queue[Dwell | None] = queue.Queue()
        self.busy = False
        self.last_dwell: dict[str, str] = {}
        self.last_error = ""
        self.worker = threading.Thread(target=self._work, name="mlem", daemon=True)
        self.worker.start()
        self.create_timer(self.p["diagnostics_period"], self._diagnostics)
        self.get_logger().info(self.core.describe())

    # -- inputs ----------------------------------------------------------------------------
    def _on_events(self, msg: PointCloud2) -> None:
        try:
            hits = pointcloud2_to_hits(msg)
        except (ValueError, TypeError) as err:
            with self.lock:
                self.core.counters.malformed_messages += 1
            self.last_error = f"malformed events cloud: {err}"
            return
        with self.lock:
            self._queue(self.core.add_events(hits))

    def _pose_input(self) -> None:
        p = self.p
        mount = pose_from_xyz_rpy(list(p["camera_mount"]))
        frames = p["base_frame"], p["camera_frame"]
        self.mount_pub = publish_mount(self, mount, *frames) if p["publish_mount"] else None
        self.poses = None
        if not p["assume_static"]:
            self.poses = CameraPoseInput(
                self, p["odom_topic"], self._on_pose, mount, p["map_frame"], frames[1], params=p
            )

    def _on_pose(self, t: float, pose) -> None:
        with self.lock:
            self._queue(self.core.add_odometry(t, pose))

    def _queue(self, dwells: list[Dwell]) -> None:
        for d in dwells:
            self.jobs.put(d)

    # -- imaging (worker thread) -----------------------------------------------------------
    def _work(self) -> None:
        while (dwell := self.jobs.get()) is not None:
            self.busy = True
            try:
                self._image(dwell)
            except Exception as err:  # a bad dwell must not kill the node
                self.last_error = f"dwell {dwell.dwell_id}: {type(err).__name__}: {err}"
                self.get_logger().error(self.last_error)
            finally:
                self.busy = False

    def _image(self, dwell: Dwell) -> None:
        t0 = time.perf_counter()
        # the core's tracker is not touched here, so no lock: events keep flowing
        results = self.core.image(dwell)
        images, record = dwell_to_messages(
            [d for d, _ in results], self.p["camera_frame"], self.p["map_frame"]
        )
        for img in images:
            self.pub_image.publish(img)
        self.pub_dwell.publish(record)
        self.last_dwell, line = dwell_report(dwell, results, time.perf_counter() - t0)
        self.get_logger().info(line)

    # -- diagnostics -----------------------------------------------------------------------
    def _diagnostics(self) -> None:
        with self.lock:
            healthy, message, values = self.core.status()
        busy, error = str(self.busy), self.last_error
        values.update(queued_dwells=str(self.jobs.qsize()), imaging=busy, last_error=error)
        if self.poses is not None:
            values.update(self.poses.status())
        values.update({f"last_dwell.{k}": v for k, v in self.last_dwell.items()})
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK if healthy else DiagnosticStatus.WARN,
            name=f"gamma_camera: {NODE_NAME}",
            message=message,
            hardware_id=NODE_NAME,
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
        out = DiagnosticArray(status=[status])
        out.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(out)

    def close(self) -> None:
        self.jobs.put(None)
        self.worker.join(timeout=5.0)


def main(args: list[str] | None = None) -> int:
    return run_node(MlemImager, args)


if __name__ == "__main__":
    raise SystemExit(main())
