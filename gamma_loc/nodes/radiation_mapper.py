"""``radiation_mapper``: per-dwell Algorithm 1 map updates, source estimates, crash-safe snapshots.

Subscribes the imager's dwell output (``/gamma_camera/image`` + ``/gamma_camera/dwell``, paired
by ``msg_adapters.dwell.DwellAssembler``), updates one occupancy map per isotope, and publishes
(all latched: reliable, transient local, depth 1) the voxels above ``publish_threshold``, the
source estimates and RViz markers. After every applied dwell the whole map is written atomically
to ``snapshot_path``; on start the node reloads it and republishes, so a crash loses nothing
already measured. ``~/reset`` and ``~/save`` (std_srvs/Trigger) clear or save the map.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

import numpy as np

from gamma_loc.mapping.export import isotope_colour
from gamma_loc.mapping.occupancy.algorithm1 import ALPHA_MODES
from gamma_loc.mapping.occupancy.persistence import (
    SnapshotError,
    load_snapshot,
    save_snapshot,
)
from gamma_loc.mapping.occupancy.radiation_map import RadiationMap
from gamma_loc.mapping.occupancy.sources import SourceEstimate
from gamma_loc.nodes import mapper_mlem3d
from gamma_loc.nodes.common import ParamSpec, TopicSpec, declare_parameters, latched_qos, run_node

NODE_NAME = "radiation_mapper"
DEFAULT_SNAPSHOT = "~/.ros/gamma_loc/radiation_map.npz"


def _check_bounds(value) -> str | None:
    if len(value) != 6:
        return "expected 6 values [xmin, ymin, zmin, xmax, ymax, zmax]"
    if not all(value[i + 3] > value[i] for i in range(3)):
        return "each max must exceed its min"
    return None


PARAMETERS = [
    ParamSpec(
        "bounds",
        [0.0, 0.0, 0.0, 15.0, 15.0, 15.0],
        "map box in the map frame [xmin, ymin, zmin, xmax, ymax, zmax], m",
        range=(-1e4, 1e4),
        read_only=True,
        length=6,
        check=_check_bounds,
    ),
    ParamSpec("voxel_size", 0.10, "voxel edge, m", range=(0.01, 2.0), read_only=True),
    ParamSpec(
        "occupancy_threshold",
        0.5,
        "Algorithm 1: p >= this is a positive (counts-weighted) measurement",
        range=(0.001, 1.0),
        read_only=True,
    ),
    ParamSpec(
        "alpha_mode",
        "moving_average",
        "Algorithm 1 weights: 'moving_average' (running mean) or 'listing' (printed bounds)",
        choices=ALPHA_MODES,
        read_only=True,
    ),
    ParamSpec(
        "source_threshold",
        0.5,
        "sources: components of m_p >= this (where most dwells agree)",
        range=(0.001, 1.0),
    ),
    ParamSpec(
        "source_relative_threshold",
        0.7,
        "sources: the core of a component is m_p >= this x the component's peak",
        range=(0.0, 1.0),
    ),
    ParamSpec("min_source_voxels", 1, "smallest component reported as a source", range=(1, 1e6)),
    ParamSpec("max_sources", 10, "most source estimates published per isotope", range=(1, 1000)),
    ParamSpec("publish_threshold", 0.5, "publish voxels with m_p >= this", range=(0.0, 1.0)),
    ParamSpec(
        "max_published_voxels",
        500_000,
        "cap on the voxel cloud; the most probable voxels are kept",
        range=(1, 1e8),
    ),
    ParamSpec("map_frame", "map", "frame of the published map", read_only=True),
    ParamSpec(
        "snapshot_path",
        DEFAULT_SNAPSHOT,
        "map snapshot written after each dwell and reloaded on start ('' disables)",
        read_only=True,
    ),
    ParamSpec("restore", True, "reload the snapshot on start", read_only=True),
    ParamSpec("image_topic", "/gamma_camera/image", "dwell sky images", read_only=True),
    ParamSpec("dwell_topic", "/gamma_camera/dwell", "dwell records", read_only=True),
]

TOPICS = [
    TopicSpec(
        "/gamma_camera/image",
        "sensor_msgs/msg/Image",
        "sub",
        "dwell sky images (32FC1)",
        "reliable, transient local, depth 16",
    ),
    TopicSpec(
        "/gamma_camera/dwell",
        "diagnostic_msgs/msg/DiagnosticArray",
        "sub",
        "dwell records paired with the images",
        "reliable, transient local, depth 16",
    ),
    TopicSpec(
        "/radiation_map/voxels",
        "sensor_msgs/msg/PointCloud2",
        "pub",
        "voxels with m_p >= publish_threshold: x y z intensity FLOAT32, frame map",
        "reliable, transient local, depth 1",
    ),
    TopicSpec(
        "/radiation_map/estimates",
        "sensor_msgs/msg/PointCloud2",
        "pub",
        "the source table: one point per source (msg_adapters.estimates), most confident first",
        "reliable, transient local, depth 1",
    ),
    TopicSpec(
        "/radiation_map/sources",
        "geometry_msgs/msg/PoseArray",
        "pub",
        "source estimates, most confident first",
        "reliable, transient local, depth 1",
    ),
    TopicSpec(
        "/radiation_map/markers",
        "visualization_msgs/msg/MarkerArray",
        "pub",
        "source spheres (2 x spread) and labels",
        "reliable, transient local, depth 1",
    ),
    TopicSpec("~/reset", "std_srvs/srv/Trigger", "srv", "forget every dwell"),
    TopicSpec("~/save", "std_srvs/srv/Trigger", "srv", "write the snapshot now"),
]

# mode: mlem3d (joint 3D list-mode MLEM + point-source fits), see gamma_loc.nodes.mapper_mlem3d
PARAMETERS += [mapper_mlem3d.MODE_PARAMETER, *mapper_mlem3d.PARAMETERS]
TOPICS += mapper_mlem3d.TOPICS

VOXEL_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4")])


def map_voxels(rmap: RadiationMap, threshold: float, cap: int) -> np.ndarray:
    """(x, y, z, intensity) float32 of voxels whose max-over-isotopes m_p >= threshold."""
    grids = list(rmap)
    if not grids:
        return np.zeros(0, VOXEL_DTYPE)
    merged = grids[0].prob if len(grids) == 1 else np.maximum.reduce([g.prob for g in grids])
    idx = np.argwhere(merged >= np.float32(threshold))
    values = merged[tuple(idx.T)]
    if len(values) > cap:
        keep = np.argpartition(values, len(values) - cap)[-cap:]
        idx, values = idx[keep], values[keep]
    centres = grids[0].centres(idx)
    out = np.zeros(len(values), VOXEL_DTYPE)
    out["x"], out["y"], out["z"] = centres.T
    out["intensity"] = values
    return out


def voxels_message(points: np.ndarray, frame: str, stamp):
    from msg_adapters.pointcloud import array_to_pointcloud2

    return array_to_pointcloud2(points, frame_id=frame, stamp=stamp)


def sources_message(sources: list[SourceEstimate], frame: str, stamp):
    from geometry_msgs.msg import Point, Pose, PoseArray, Quaternion
    from std_msgs.msg import Header

    msg = PoseArray(header=Header(frame_id=frame, stamp=stamp))
    for s in sources:
        x, y, z = (float(v) for v in s.position)
        msg.poses.append(
            Pose(position=Point(x=x, y=y, z=z), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
        )
    return msg


def markers_message(sources: list[SourceEstimate], frame: str, stamp, voxel: float):
    from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
    from std_msgs.msg import ColorRGBA, Header
    from visualization_msgs.msg import Marker, MarkerArray

    out = MarkerArray(markers=[Marker(action=Marker.DELETEALL, ns="", id=0)])
    out.markers[0].header = Header(frame_id=frame, stamp=stamp)
    for n, s in enumerate(sources):
        r, g, b = isotope_colour(s.isotope)
        x, y, z = (float(v) for v in s.position)
        size = float(2.0 * s.spread_m)  # exact: fim_planner reads the spread back from it
        pose = Pose(position=Point(x=x, y=y, z=z), orientation=Quaternion(w=1.0))
        sphere = Marker(
            header=Header(frame_id=frame, stamp=stamp),
            ns="sources",
            id=n,
            type=Marker.SPHERE,
            action=Marker.ADD,
            pose=pose,
            scale=Vector3(x=size, y=size, z=size),
            color=ColorRGBA(r=float(r), g=float(g), b=float(b), a=0.6),
        )
        label_pose = Pose(
            position=Point(x=x, y=y, z=z + size / 2 + 0.15), orientation=Quaternion(w=1.0)
        )
        label = Marker(
            header=Header(frame_id=frame, stamp=stamp),
            ns="labels",
            id=n,
            type=Marker.TEXT_VIEW_FACING,
            action=Marker.ADD,
            pose=label_pose,
            scale=Vector3(x=0.0, y=0.0, z=0.15),
            color=ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0),
            text=f"{s.isotope} p={s.confidence:.2f} +/-{s.spread_m:.2f} m",
        )
        out.markers += [sphere, label]
    return out


def remove_stale_temporaries(snapshot: Path) -> int:
    """Delete temporaries a killed writer left beside the snapshot (the snapshot is intact)."""
    n = 0
    for tmp in snapshot.parent.glob(f".{snapshot.name}.*.tmp"):
        with contextlib.suppress(OSError):
            tmp.unlink()
            n += 1
    return n


def make_node():
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray
    from rclpy.node import Node
    from sensor_msgs.msg import Image, PointCloud2
    from std_srvs.srv import Trigger
    from visualization_msgs.msg import MarkerArray

    from msg_adapters.dwell import DwellAssembler
    from msg_adapters.estimates import estimates_message

    class RadiationMapper(Node):
        def __init__(self) -> None:
            super().__init__(NODE_NAME)
            self.p = declare_parameters(self, PARAMETERS)
            self.mlem3d = None
            if self.p["mode"] == "mlem3d":  # events + odometry in; gamma_loc.nodes.mapper_mlem3d
                self.mlem3d = mapper_mlem3d.Mlem3dMode(self, self.p)
                return
            b = np.asarray(self.p["bounds"], dtype=np.float64).reshape(2, 3)
            self.rmap_args = {
                "bounds": b,
                "voxel": float(self.p["voxel_size"]),
                "occupancy_threshold": float(self.p["occupancy_threshold"]),
                "alpha_mode": str(self.p["alpha_mode"]),
            }
            self.rmap = RadiationMap(**self.rmap_args)
            path = str(self.p["snapshot_path"])
            self.snapshot = Path(path).expanduser() if path else None
            if self.snapshot is not None and self.p["restore"]:
                self._restore()
            self.assembler = DwellAssembler()
            latched = latched_qos(1)
            self.pub_voxels = self.create_publisher(PointCloud2, "/radiation_map/voxels", latched)
            self.pub_sources = self.create_publisher(PoseArray, "/radiation_map/sources", latched)
            self.pub_markers = self.create_publisher(
                MarkerArray, "/radiation_map/markers", latched
            )
            self.pub_estimates = self.create_publisher(
                PointCloud2, "/radiation_map/estimates", latched
            )
            inbound = latched_qos(16)
            self.create_subscription(Image, self.p["image_topic"], self._on_image, inbound)
            self.create_subscription(
                DiagnosticArray, self.p["dwell_topic"], self._on_record, inbound
            )
            self.create_service(Trigger, "~/reset", self._on_reset)
            self.create_service(Trigger, "~/save", self._on_save)
            self.add_on_set_parameters_callback(self._republish_later)
            self._republish_timer = None
            self.publish()
            self.get_logger().info(
                f"ready: grid {self.rmap.shape} at {self.rmap.voxel:g} m, "
                f"{self.rmap.dwell_count} dwell(s) restored, snapshot {self.snapshot or 'off'}"
            )

        # ---- persistence ----------------------------------------------------------------------
        def _restore(self) -> None:
            remove_stale_temporaries(self.snapshot)
            try:
                restored, _ = load_snapshot(self.snapshot)
            except FileNotFoundError:
                return
            except SnapshotError as err:
                self.get_logger().error(f"ignoring snapshot: {err}")
                return
            same = (
                restored.shape == self.rmap.shape
                and np.allclose(restored.bounds, self.rmap.bounds)
                and restored.occupancy_threshold == self.rmap.occupancy_threshold
                and restored.alpha_mode == self.rmap.alpha_mode
            )
            if not same:
                self.get_logger().warning(
                    f"snapshot {self.snapshot} was made with another grid or Algorithm 1 "
                    "setting; starting an empty map (the file is replaced at the next dwell)"
                )
                return
            self.rmap = restored

        def _save(self) -> float:
            if self.snapshot is None:
                return 0.0
            t0 = time.perf_counter()
            save_snapshot(
                self.rmap, self.snapshot, extra={"node": self.get_fully_qualified_name()}
            )
            return time.perf_counter() - t0

        # ---- dwell input ----------------------------------------------------------------------
        def _on_image(self, msg) -> None:
            self._apply(self.assembler.add_image(msg))

        def _on_record(self, msg) -> None:
            self._apply(self.assembler.add_record(msg))

        def _apply(self, dwells) -> None:
            if not dwells:
                return
            applied = False
            for dwell in dwells:
                t0 = time.perf_counter()
                try:
                    rep = self.rmap.update(dwell)
                except ValueError as err:
                    self.get_logger().error(f"dwell {dwell.dwell_id} {dwell.isotope}: {err}")
                    continue
                if not rep.applied:
                    self.get_logger().info(
                        f"dwell {rep.dwell_id} {rep.isotope} already in the map; ignored"
                    )
                    continue
                applied = True
                self.get_logger().info(
                    f"dwell {rep.dwell_id} {rep.isotope} applied: counts {rep.counts}, "
                    f"{rep.duration:.1f} s, alpha_c {rep.alpha_c:.3f}, alpha_t {rep.alpha_t:.3f}, "
                    f"{rep.positive_voxels} positive voxels, "
                    f"{(time.perf_counter() - t0) * 1e3:.1f} ms"
                )
            if applied:
                try:
                    dt = self._save()
                except OSError as err:
                    self.get_logger().error(f"snapshot {self.snapshot} not written: {err}")
                    dt = float("nan")
                self.publish()
                self.get_logger().info(
                    f"map saved ({dt * 1e3:.1f} ms) and published: {self.rmap.dwell_count} dwells"
                )

        # ---- output ---------------------------------------------------------------------------
        def current_sources(self) -> list[SourceEstimate]:
            per_isotope = int(self.get_parameter("max_sources").value)
            return self.rmap.sources(
                threshold=float(self.get_parameter("source_threshold").value),
                relative=float(self.get_parameter("source_relative_threshold").value),
                min_voxels=int(self.get_parameter("min_source_voxels").value),
                max_per_isotope=per_isotope,
            )

        def publish(self) -> None:
            stamp = self.get_clock().now().to_msg()
            frame = self.p["map_frame"]
            points = map_voxels(
                self.rmap,
                float(self.get_parameter("publish_threshold").value),
                int(self.get_parameter("max_published_voxels").value),
            )
            sources = self.current_sources()
            self.pub_voxels.publish(voxels_message(points, frame, stamp))
            self.pub_estimates.publish(estimates_message(sources, frame, stamp))
            self.pub_sources.publish(sources_message(sources, frame, stamp))
            self.pub_markers.publish(markers_message(sources, frame, stamp, self.rmap.voxel))

        def _republish_later(self, params):
            from rcl_interfaces.msg import SetParametersResult

            # Thresholds changed at run time: republish once the new values are in place.
            if self._republish_timer is None:
                self._republish_timer = self.create_timer(0.05, self._republish_once)
            return SetParametersResult(successful=True)

        def _republish_once(self) -> None:
            if self._republish_timer is not None:
                self._republish_timer.cancel()
                self.destroy_timer(self._republish_timer)
                self._republish_timer = None
            self.publish()

        # ---- services -------------------------------------------------------------------------
        def _on_reset(self, request, response):
            self.rmap = RadiationMap(**self.rmap_args)
            try:
                self._save()
            except OSError as err:
                response.success = False
                response.message = f"map cleared, but snapshot {self.snapshot} not written: {err}"
                self.publish()
                return response
            self.publish()
            response.success = True
            response.message = "map cleared"
            self.get_logger().info("map reset")
            return response

        def _on_save(self, request, response):
            if self.snapshot is None:
                response.success = False
                response.message = "snapshot_path is empty: saving is disabled"
                return response
            try:
                dt = self._save()
            except OSError as err:
                response.success = False
                response.message = f"{self.snapshot}: {err}"
                return response
            response.success = True
            response.message = (
                f"saved {self.snapshot} ({self.rmap.dwell_count} dwells, {dt * 1e3:.0f} ms)"
            )
            return response

    return RadiationMapper()


def main(args: list[str] | None = None) -> int:
    return run_node(make_node, args)


if __name__ == "__main__":
    raise SystemExit(main())
