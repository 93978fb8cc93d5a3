"""``radiation_mapper`` with ``mode: mlem3d``: joint 3D list-mode MLEM + point-source fits.

Instead of the imager's per-dwell sky images, this mode takes the list-mode events and the
odometry themselves (free-moving: every event is posed at its own time) and, every
``mlem3d_update_period`` seconds while new events come in, reconstructs all events of the mission
in world voxels (coarse to fine) and fits point sources with activities and covariances
(:mod:`gamma_loc.mapping.mlem3d.online`, on a worker thread). It publishes on the mapper's topics:

- ``/radiation_map/voxels``: the leaf voxels whose activity density is >= ``publish_threshold``
  of the largest (``intensity`` = that ratio), frame ``map``;
- ``/radiation_map/sources``: the fitted sources (PoseArray, most expected counts first);
- ``/radiation_map/markers``: spheres of 2 x the position sigma (what ``fim_planner`` reads back
  as the spread), labels with isotope, activity and sigmas;
- ``/radiation_map/sources/covariance`` (std_msgs/Float64MultiArray, latched): one 4 x 4
  covariance per source in the PoseArray's order, over (x, y, z) in m and activity in uCi; layout
  dims ``source`` (K), ``row`` (4), ``col`` (4);
- ``/radiation_map/sources/activity`` (std_msgs/Float64MultiArray, latched): K x 2, activity
  and its sigma in uCi; layout dims ``source``, ``value``.

The accumulated cones, recording intervals and poses are written atomically to
``snapshot_path`` with the suffix ``.mlem3d.npz`` after every update and reloaded on start.
"""

from __future__ import annotations

import contextlib
import threading
import time
from pathlib import Path

import numpy as np

from gamma_loc.nodes.common import ParamSpec, TopicSpec, energy_windows_error

MODES = ("occupancy", "mlem3d")


def _check_isotopes(value) -> str | None:
    return energy_windows_error(value, "needs at least one isotope name")


MODE_PARAMETER = ParamSpec(
    "mode",
    "occupancy",
    "'occupancy' (the paper: Algorithm 1 on the imager's dwell images) or 'mlem3d' (joint 3D "
    "list-mode MLEM of all events + point-source fits with covariances; docs/beyond.md)",
    choices=MODES,
    read_only=True,
)

PARAMETERS = [
    ParamSpec(
        "mlem3d_isotopes",
        ["Cs-137"],
        "mlem3d: isotopes reconstructed (energy windows)",
        read_only=True,
        check=_check_isotopes,
    ),
    ParamSpec(
        "mlem3d_camera_mount",
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        "mlem3d: base_link -> gamma_camera [x, y, z (m), roll, pitch, yaw (rad)]",
        range=(-100.0, 100.0),
        length=6,
        read_only=True,
    ),
    ParamSpec(
        "mlem3d_events_topic",
        "/gamma_camera/events",
        "mlem3d: list-mode events in",
        read_only=True,
    ),
    ParamSpec("mlem3d_odom_topic", "/odom", "mlem3d: robot odometry in", read_only=True),
    ParamSpec(
        "mlem3d_coarse_voxel",
        0.5,
        "mlem3d: coarse voxel edge, m",
        range=(0.05, 5.0),
        read_only=True,
    ),
    ParamSpec(
        "mlem3d_levels",
        3,
        "mlem3d: refinements (each halves the voxel)",
        range=(0, 6),
        read_only=True,
    ),
    ParamSpec(
        "mlem3d_iterations",
        20,
        "mlem3d: MLEM iterations on the coarse grid",
        range=(1, 1000),
        read_only=True,
    ),
    ParamSpec(
        "mlem3d_fine_iterations",
        15,
        "mlem3d: MLEM iterations per refinement",
        range=(1, 1000),
        read_only=True,
    ),
    ParamSpec(
        "mlem3d_max_events",
        20000,
        "mlem3d: most events in the 3D MLEM (the fit: all)",
        range=(100, 1e7),
        read_only=True,
    ),
    ParamSpec(
        "mlem3d_update_period",
        10.0,
        "mlem3d: seconds between reconstructions",
        range=(0.5, 3600.0),
        read_only=True,
    ),
    ParamSpec(
        "fit_max_sources",
        6,
        "mlem3d: most point sources fitted per isotope",
        range=(1, 50),
        read_only=True,
    ),
    ParamSpec(
        "fit_criterion",
        "bic",
        "mlem3d: number of sources by 'bic' or 'aic'",
        choices=("bic", "aic"),
        read_only=True,
    ),
]

TOPICS = [
    TopicSpec(
        "/gamma_camera/events",
        "sensor_msgs/msg/PointCloud2",
        "sub",
        "mode mlem3d: list-mode events",
        "reliable, depth 100",
    ),
    TopicSpec(
        "/odom",
        "nav_msgs/msg/Odometry",
        "sub",
        "mode mlem3d: robot pose in map",
        "default, depth 50",
    ),
    TopicSpec(
        "/radiation_map/sources/covariance",
        "std_msgs/msg/Float64MultiArray",
        "pub",
        "mode mlem3d: 4x4 covariance (x, y, z m; activity uCi) per source, PoseArray order",
        "reliable, transient local, depth 1",
    ),
    TopicSpec(
        "/radiation_map/sources/activity",
        "std_msgs/msg/Float64MultiArray",
        "pub",
        "mode mlem3d: activity and sigma (uCi) per source",
        "reliable, transient local, depth 1",
    ),
]


def online_settings(p: dict):
    """The core's settings from the node's parameter values (tests call it without ROS)."""
    from gamma_loc.estimation.apsl import FitConfig
    from gamma_loc.mapping.mlem3d.mlem import Mlem3dConfig
    from gamma_loc.mapping.mlem3d.online import OnlineSettings

    b = [float(v) for v in p["bounds"]]
    return OnlineSettings(
        isotopes=tuple(str(v) for v in p["mlem3d_isotopes"]),
        bounds=(tuple(b[:3]), tuple(b[3:])),
        camera_mount=tuple(float(v) for v in p["mlem3d_camera_mount"]),
        mlem=Mlem3dConfig(
            coarse_voxel_m=float(p["mlem3d_coarse_voxel"]),
            levels=int(p["mlem3d_levels"]),
            coarse_iterations=int(p["mlem3d_iterations"]),
            fine_iterations=int(p["mlem3d_fine_iterations"]),
        ),
        fit=FitConfig(max_sources=int(p["fit_max_sources"]), criterion=str(p["fit_criterion"])),
        max_mlem_events=int(p["mlem3d_max_events"]),
    )


def voxel_points(results, threshold: float, cap: int) -> np.ndarray:
    """x y z intensity float32 of leaf voxels with density >= threshold x the largest."""
    from gamma_loc.nodes.radiation_mapper import VOXEL_DTYPE

    parts = []
    for r in results.values():
        if r.mlem is None:
            continue
        dens = r.mlem.density_bq_per_m3()
        if dens.size == 0 or dens.max() <= 0:
            continue
        rel = dens / dens.max()
        keep = np.flatnonzero(rel >= threshold)
        if keep.size > cap:
            keep = keep[np.argsort(-rel[keep])[:cap]]
        pts = np.zeros(keep.size, VOXEL_DTYPE)
        c = r.mlem.voxels.centres[keep]
        pts["x"], pts["y"], pts["z"] = c[:, 0], c[:, 1], c[:, 2]
        pts["intensity"] = rel[keep]
        parts.append(pts)
    return np.concatenate(parts) if parts else np.zeros(0, VOXEL_DTYPE)


def covariance_message(sources):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

    k = len(sources)
    data = np.array([s.covariance for s in sources], dtype=np.float64).reshape(k, 4, 4)
    dims = [
        MultiArrayDimension(label="source", size=k, stride=16 * k),
        MultiArrayDimension(label="row", size=4, stride=16),
        MultiArrayDimension(label="col", size=4, stride=4),
    ]
    return Float64MultiArray(
        layout=MultiArrayLayout(dim=dims, data_offset=0), data=[float(v) for v in data.ravel()]
    )


def activity_message(sources):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

    k = len(sources)
    vals = [v for s in sources for v in (float(s.activity_uci), float(s.activity_sigma_uci))]
    dims = [
        MultiArrayDimension(label="source", size=k, stride=2 * k),
        MultiArrayDimension(label="value", size=2, stride=2),
    ]
    return Float64MultiArray(layout=MultiArrayLayout(dim=dims, data_offset=0), data=vals)


def fitted_messages(fitted, frame: str, stamp):
    """(PoseArray, MarkerArray, covariance, activity) of fitted sources, in that order of
    publication: subscribers pair the arrays with the PoseArray received before them."""
    from gamma_loc.mapping.occupancy.sources import SourceEstimate
    from gamma_loc.nodes.radiation_mapper import markers_message, sources_message

    as_estimates = [
        SourceEstimate(
            position=s.position,
            covariance=s.position_covariance,
            spread_m=s.position_sigma_m,
            confidence=1.0,
            isotope=s.isotope,
            n_voxels=1,
        )
        for s in fitted
    ]
    markers = markers_message(as_estimates, frame, stamp, 0.0)
    for m, s in zip(markers.markers[2::2], fitted, strict=False):
        m.text = (
            f"{s.isotope} {s.activity_uci:.1f}+/-{s.activity_sigma_uci:.1f} uCi "
            f"+/-{s.position_sigma_m:.2f} m"
        )
    return (
        sources_message(as_estimates, frame, stamp),
        markers,
        covariance_message(fitted),
        activity_message(fitted),
    )


class Mlem3dMode:
    """Everything the mapper node does in ``mode: mlem3d`` (it owns no other state)."""

    def __init__(self, node, p: dict) -> None:
        from geometry_msgs.msg import PoseArray
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import PointCloud2
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger
        from visualization_msgs.msg import MarkerArray

        from gamma_loc.mapping.mlem3d.online import OnlineMapper3D
        from gamma_loc.nodes.common import latched_qos, reliable_qos

        self.node = node
        self.p = p
        self.core = OnlineMapper3D(online_settings(p))
        self.lock = threading.Lock()
        self.busy = False
        self.worker: threading.Thread | None = None
        path = str(p["snapshot_path"])
        self.snapshot = Path(path).expanduser().with_suffix(".mlem3d.npz") if path else None
        if self.snapshot is not None and p["restore"] and self.snapshot.exists():
            try:
                if not self.core.load(self.snapshot):
                    node.get_logger().warning(f"{self.snapshot}: other windows or bounds; ignored")
            except (OSError, ValueError, KeyError) as err:
                node.get_logger().error(f"ignoring snapshot {self.snapshot}: {err}")
        latched = latched_qos(1)
        self.pub_voxels = node.create_publisher(PointCloud2, "/radiation_map/voxels", latched)
        self.pub_sources = node.create_publisher(PoseArray, "/radiation_map/sources", latched)
        self.pub_markers = node.create_publisher(MarkerArray, "/radiation_map/markers", latched)
        self.pub_estimates = node.create_publisher(
            PointCloud2, "/radiation_map/estimates", latched
        )
        self.pub_cov = node.create_publisher(
            Float64MultiArray, "/radiation_map/sources/covariance", latched
        )
        self.pub_act = node.create_publisher(
            Float64MultiArray, "/radiation_map/sources/activity", latched
        )
        node.create_subscription(
            PointCloud2, p["mlem3d_events_topic"], self._on_events, reliable_qos(100)
        )
        node.create_subscription(Odometry, p["mlem3d_odom_topic"], self._on_odom, 50)
        node.create_service(Trigger, "~/reset", self._on_reset)
        node.create_service(Trigger, "~/save", self._on_save)
        node.create_timer(float(p["mlem3d_update_period"]), self._tick)
        self.malformed = 0
        self.publish()
        node.get_logger().info(
            f"mode mlem3d: {', '.join(self.core.cones)}; coarse {p['mlem3d_coarse_voxel']} m, "
            f"{p['mlem3d_levels']} refinements, update every {p['mlem3d_update_period']} s; "
            f"{sum(self.core.event_count.values())} cones restored"
        )

    # --- inputs ---
    def _on_events(self, msg) -> None:
        from msg_adapters.events import pointcloud2_to_hits

        try:
            hits = pointcloud2_to_hits(msg)
        except (ValueError, TypeError):
            self.malformed += 1
            return
        with self.lock:
            self.core.add_events(hits)

    def _on_odom(self, msg) -> None:
        from msg_adapters.stamps import to_sec
        from msg_adapters.transforms import odometry_to_matrix

        try:
            pose = odometry_to_matrix(msg)
        except ValueError:
            with self.lock:
                self.core.counters["bad_odometry"] += 1
            return
        t = to_sec(msg.header.stamp)
        if t <= 0:
            t = self.node.get_clock().now().nanoseconds * 1e-9
        with self.lock:
            self.core.add_odometry(t, pose)

    # --- reconstruction (worker thread) ---
    def _tick(self) -> None:
        if self.busy or not self.core.dirty:
            return
        self.busy = True
        self.worker = threading.Thread(target=self._work, name="mlem3d", daemon=True)
        self.worker.start()

    def _work(self) -> None:
        t0 = time.perf_counter()
        try:
            with self.lock:
                datas = self.core.snapshot_data()
            results = self.core.compute(datas)
            with self.lock:
                if self.snapshot is not None:
                    self.core.save(self.snapshot)
            self.publish()
            parts = [
                f"{k}: {r.events} cones, {len(r.fit.sources) if r.fit else 0} source(s)"
                for k, r in results.items()
            ]
            self.node.get_logger().info(
                f"mlem3d update [{time.perf_counter() - t0:.1f} s]: " + "; ".join(parts)
            )
        except Exception as err:  # a bad update must not kill the node
            self.node.get_logger().error(f"mlem3d update failed: {type(err).__name__}: {err}")
        finally:
            self.busy = False

    # --- output ---
    def publish(self) -> None:
        from gamma_loc.nodes.radiation_mapper import voxels_message
        from msg_adapters.estimates import estimates_message

        node = self.node
        stamp = node.get_clock().now().to_msg()
        frame = self.p["map_frame"]
        fitted = self.core.fitted_sources()[: int(node.get_parameter("max_sources").value)]
        points = voxel_points(
            self.core.results,
            float(node.get_parameter("publish_threshold").value),
            int(node.get_parameter("max_published_voxels").value),
        )
        self.pub_voxels.publish(voxels_message(points, frame, stamp))
        table = [s.as_estimate() for s in fitted]
        self.pub_estimates.publish(estimates_message(table, frame, stamp))
        sources, markers, cov, act = fitted_messages(fitted, frame, stamp)
        self.pub_sources.publish(sources)
        self.pub_markers.publish(markers)
        self.pub_cov.publish(cov)
        self.pub_act.publish(act)

    # --- services ---
    def _on_reset(self, request, response):
        with self.lock:
            self.core.reset()
            if self.snapshot is not None:
                with contextlib.suppress(OSError):
                    self.core.save(self.snapshot)
        self.publish()
        response.success = True
        response.message = "mlem3d map cleared"
        return response

    def _on_save(self, request, response):
        if self.snapshot is None:
            response.success = False
            response.message = "snapshot_path is empty: saving is disabled"
            return response
        try:
            with self.lock:
                self.core.save(self.snapshot)
        except OSError as err:
            response.success = False
            response.message = f"{self.snapshot}: {err}"
            return response
        response.success = True
        response.message = f"saved {self.snapshot}"
        return response

    def close(self) -> None:
        if self.worker is not None:
            self.worker.join(timeout=30.0)
