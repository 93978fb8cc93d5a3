"""The mlem_imager node as a real process over DDS: MC events + odometry in, images out."""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from ros_harness import ConsoleProcess, spin_until
from sensor_msgs.msg import Image, PointCloud2, PointField

from gamma_loc.geometry import make_pose, pose_from_xyz_rpy, rpy_to_matrix
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.listmode import HIT_DTYPE
from gamma_loc.nodes.common import latched_qos, reliable_qos
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World
from msg_adapters.dwell import DwellAssembler
from msg_adapters.events import hits_to_pointcloud2
from msg_adapters.image import image_to_array
from msg_adapters.stamps import from_sec
from msg_adapters.transforms import matrix_to_odometry

pytestmark = pytest.mark.ros

T0 = 5000.0  # stamps of the data (not the wall clock): the node must go by them
ROBOT = make_pose([1.0, 2.0, 0.5], rpy_to_matrix(0.0, 0.0, 0.7))
MOUNT_RPY = [0.1, 0.0, 0.3, 0.0, 0.25, -0.4]
MOUNT = pose_from_xyz_rpy(MOUNT_RPY)
CAMERA = ROBOT @ MOUNT
CS_CAM = np.array([0.8, 0.9, 0.4])  # source directions in the camera frame
CO_CAM = np.array([-0.6, 0.3, -0.7])


def _to_map(v_cam, r=1.5):
    v = v_cam / np.linalg.norm(v_cam)
    return CAMERA[:3, :3] @ (r * v) + CAMERA[:3, 3]


def _sep_deg(a, b):
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    return float(np.degrees(np.arccos(np.clip(a @ b, -1, 1))))


def _garbage_cloud(stamp: float) -> PointCloud2:
    """Three events that no real camera makes: NaN position, 1 m outside, negative energy."""
    rows = [
        (0, 0.0, np.nan, 0.0, 0.0, 300.0, 0),
        (0, 0.0, 0.001, 0.0, 0.0, 361.0, 0),
        (1, 0.0, 1.0, 0.0, 0.0, 300.0, 0),
        (1, 0.0, 0.001, 0.0, 0.0, 361.0, 0),
        (2, 0.0, 0.0, 0.0, 0.0, -40.0, 0),
        (2, 0.0, 0.002, 0.0, 0.0, 700.0, 0),
    ]
    hits = np.array(rows, dtype=HIT_DTYPE)
    hits["t"] = stamp
    return hits_to_pointcloud2(hits, stamp_sec=stamp)


def _malformed_cloud() -> PointCloud2:
    """A cloud without the event fields (x y z only)."""
    msg = PointCloud2(height=1, width=2, is_bigendian=False, point_step=12, row_step=24)
    msg.fields = [
        PointField(name=n, offset=4 * k, datatype=PointField.FLOAT32, count=1)
        for k, n in enumerate("xyz")
    ]
    msg.data = bytes(24)
    msg.is_dense = True
    return msg


def test_imager_node_images_each_isotope_of_each_dwell(ros_node):
    world = World(
        sources=[
            PointSource("Cs-137", 400 * UCI_TO_BQ, _to_map(CS_CAM)),
            PointSource("Co-60", 400 * UCI_TO_BQ, _to_map(CO_CAM)),
        ]
    )
    hits, _ = CameraSimulator(world, 17).simulate(CAMERA, 40.0, T0)
    mount = "[" + ", ".join(str(v) for v in MOUNT_RPY) + "]"
    args = [
        "--ros-args",
        "-p", 'isotopes:=["Cs-137", "Co-60"]',
        "-p", f"camera_mount:={mount}",
        "-p", "min_cones:=500",
        "-p", "max_dwell:=60.0",
        "-p", "settle_time:=1.0",
    ]  # fmt: skip
    assembler = DwellAssembler()
    dwells, diags, images = [], [], []

    def on_image(msg):
        images.append(msg)
        dwells.extend(assembler.add_image(msg))

    inbound = latched_qos(16)
    ros_node.create_subscription(Image, "/gamma_camera/image", on_image, inbound)
    ros_node.create_subscription(
        DiagnosticArray, "/gamma_camera/dwell", lambda m: dwells.extend(assembler.add_record(m)),
        inbound,
    )  # fmt: skip
    ros_node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    pub_events = ros_node.create_publisher(PointCloud2, "/gamma_camera/events", reliable_qos(100))
    pub_odom = ros_node.create_publisher(Odometry, "/odom", 50)

    with ConsoleProcess("mlem_imager", args) as node:
        assert node.wait_for_output("imaging Cs-137, Co-60", timeout=60), node.output()
        assert spin_until(ros_node, lambda: pub_events.get_subscription_count() > 0, 60)
        assert spin_until(ros_node, lambda: pub_odom.get_subscription_count() > 0, 60)
        pub_events.publish(_malformed_cloud())
        pub_events.publish(_garbage_cloud(T0 + 0.5))
        for k, t in enumerate(np.arange(T0, T0 + 40.0, 0.5)):
            odom = matrix_to_odometry(ROBOT, stamp=from_sec(t))
            pub_odom.publish(odom)
            if k % 2 == 1:  # an events cloud per second, after its odometry
                sel = (hits["t"] >= t - 0.5) & (hits["t"] < t + 0.5)
                pub_events.publish(hits_to_pointcloud2(hits[sel], stamp_sec=t - 0.5))
            spin_until(ros_node, lambda: False, timeout=0.02)
        ok = spin_until(ros_node, lambda: len(dwells) >= 4, timeout=90)
        assert ok, (len(dwells), len(images), node.output()[-3000:])
        spin_until(ros_node, lambda: any(_garbage_seen(d) for d in diags), timeout=10)
        assert node.alive(), node.output()

    by_iso = {}
    for d in dwells:
        by_iso.setdefault(d.isotope, []).append(d)
    assert set(by_iso) == {"Cs-137", "Co-60"}
    grid = SkyGrid.from_resolution(2.0)
    for iso, truth in (("Cs-137", CS_CAM), ("Co-60", CO_CAM)):
        for d in by_iso[iso]:
            assert np.allclose(d.camera_pose, CAMERA, atol=1e-6)  # odom composed with the mount
            assert d.start >= T0 + 1.0 and d.end <= T0 + 40.0
            assert d.image.shape == grid.shape and d.image.sum() == pytest.approx(
                d.imaged_events, rel=1e-3
            )
            az, el = (
                np.radians(d.extra["peak_azimuth_deg"]),
                np.radians(d.extra["peak_elevation_deg"]),
            )
            peak = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
            assert _sep_deg(peak, truth) < 6.0, (iso, d.dwell_id, d.imaged_events)
    # the images are 32FC1 on the camera frame
    assert all(m.encoding == "32FC1" and m.header.frame_id == "gamma_camera" for m in images)
    assert np.all(np.isfinite(image_to_array(images[0])))
    values = _last_values(diags)
    assert int(values["malformed_messages"]) == 1
    assert int(values["garbage.non_finite"]) == 1
    assert int(values["garbage.outside_crystal"]) == 1
    assert int(values["garbage.energy_out_of_range"]) == 1


def _last_values(diags) -> dict[str, str]:
    for arr in reversed(diags):
        for st in arr.status:
            if st.name.endswith("mlem_imager"):
                return {kv.key: kv.value for kv in st.values}
    return {}


def _imager_message(arr) -> str | None:
    for st in arr.status:
        if st.name.endswith("mlem_imager"):
            return st.message
    return None


def _garbage_seen(arr) -> bool:
    for st in arr.status:
        if st.name.endswith("mlem_imager"):
            v = {kv.key: kv.value for kv in st.values}
            return int(v.get("garbage_events", 0)) >= 3 and int(v.get("dwells", 0)) >= 2
    return False


def test_bad_parameters_are_refused_with_name_and_range():
    with ConsoleProcess("mlem_imager", ["--ros-args", "-p", "iterations:=0"]) as node:
        assert node.proc.wait(timeout=60) != 0
        out = node.output()
    assert "iterations" in out and "[1, 1000]" in out, out
    with ConsoleProcess("mlem_imager", ["--ros-args", "-p", 'isotopes:=["Kr-85x"]']) as node:
        assert node.proc.wait(timeout=60) != 0
        out = node.output()
    assert "isotopes" in out and "unknown isotope" in out, out


def test_motion_free_images_a_turning_robot_slice_by_slice(ros_node):
    """``motion: free``: the robot turns on the spot at 0.3 rad/s for 24 s (never still, so
    stop-and-dwell would image nothing); the node publishes a dwell per 6 s slice, posed at the
    slice's middle, with the source where it is seen from there."""
    robot_at = np.array([1.0, 2.0, 0.0])
    source = robot_at + np.array([1.8, 0.9, 0.9])

    def base(t: float) -> np.ndarray:
        return make_pose(robot_at, rpy_to_matrix(0.0, 0.0, 0.3 * (t - T0)))

    world = World(sources=[PointSource("Cs-137", 800 * UCI_TO_BQ, source)])
    hits, _ = CameraSimulator(world, 23).simulate(lambda t: base(t) @ MOUNT, 24.0, T0)
    mount = "[" + ", ".join(str(v) for v in MOUNT_RPY) + "]"
    args = ["--ros-args", "-p", f"camera_mount:={mount}", "-p", "motion:=free"]
    args += ["-p", "slice_s:=6.0"]
    assembler = DwellAssembler()
    dwells = []
    inbound = latched_qos(16)
    ros_node.create_subscription(
        Image, "/gamma_camera/image", lambda m: dwells.extend(assembler.add_image(m)), inbound
    )
    ros_node.create_subscription(
        DiagnosticArray, "/gamma_camera/dwell", lambda m: dwells.extend(assembler.add_record(m)),
        inbound,
    )  # fmt: skip
    pub_events = ros_node.create_publisher(PointCloud2, "/gamma_camera/events", reliable_qos(100))
    pub_odom = ros_node.create_publisher(Odometry, "/odom", 50)
    diags: list = []
    ros_node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    with ConsoleProcess("mlem_imager", args) as node:
        assert node.wait_for_output("free-moving: slices of 6.0 s", timeout=60), node.output()
        assert spin_until(ros_node, lambda: pub_events.get_subscription_count() > 0, 60)
        assert spin_until(ros_node, lambda: pub_odom.get_subscription_count() > 0, 60)

        # Odometry is best effort (sensor QoS): samples published before the subscription has
        # matched this writer are lost, and slices start at the first one received. Repeat the
        # first sample (later copies are refused as not newer) until the imager is slicing.
        def slicing() -> bool:
            pub_odom.publish(matrix_to_odometry(base(T0), stamp=from_sec(T0)))
            return any(_imager_message(a) == "slicing" for a in diags)

        assert spin_until(ros_node, slicing, timeout=60), node.output()
        for k, t in enumerate(np.arange(T0, T0 + 25.0, 0.05)):
            pub_odom.publish(matrix_to_odometry(base(t), stamp=from_sec(t)))
            if k % 10 == 9:  # an events cloud per 0.5 s, after its odometry
                sel = (hits["t"] >= t - 0.5) & (hits["t"] < t)
                pub_events.publish(hits_to_pointcloud2(hits[sel], stamp_sec=t - 0.5))
            # paced, so that the imager's odometry history (depth 50) is never overrun: a lost
            # sample would make the slice's middle pose an interpolation across a gap
            spin_until(ros_node, lambda: False, timeout=0.01)
        # Odometry is best effort (sensor QoS): a burst can lose samples, the last ones too, and
        # the last slice is cut only once odometry passes its end. Like a real robot's, odometry
        # keeps coming while the test waits.
        later = iter(np.arange(T0 + 25.0, T0 + 1e4, 0.05))

        def four_dwells() -> bool:
            pub_odom.publish(matrix_to_odometry(base(t := next(later)), stamp=from_sec(t)))
            return len(dwells) >= 4

        ok = spin_until(ros_node, four_dwells, timeout=90)
        assert ok, (len(dwells), node.output()[-3000:])
        assert node.alive(), node.output()
    dwells.sort(key=lambda d: d.start)
    spans = [v - T0 for d in dwells[:4] for v in (d.start, d.end)]
    assert spans == pytest.approx([0.0, 6.0, 6.0, 12.0, 12.0, 18.0, 18.0, 24.0], abs=1e-6)
    for d in dwells[:4]:
        cam = base(0.5 * (d.start + d.end)) @ MOUNT
        assert np.allclose(d.camera_pose, cam, atol=1e-4)
        truth = cam[:3, :3].T @ (source - cam[:3, 3])
        az, el = (
            np.radians(d.extra["peak_azimuth_deg"]),
            np.radians(d.extra["peak_elevation_deg"]),
        )
        peak = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        assert _sep_deg(peak, truth) < 8.0, (d.dwell_id, d.imaged_events)
