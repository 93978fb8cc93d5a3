"""The radiation_mapper node as a real process over DDS: dwells in, latched map out, crash-safe."""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from helpers.mapper_inputs import sharp_dwell
from ros_harness import ConsoleProcess, spin_until
from sensor_msgs.msg import Image, PointCloud2
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.nodes.common import latched_qos
from msg_adapters.dwell import dwell_to_messages
from msg_adapters.estimates import estimates_from_message
from msg_adapters.pointcloud import pointcloud2_to_array
from msg_adapters.stamps import to_sec

pytestmark = pytest.mark.ros

SOURCE = np.array([3.2, 2.6, 1.1])
BOUNDS = "[0.0, 0.0, 0.0, 5.0, 4.0, 3.0]"
REMOVED_TOPICS = ("/radiation_map/sources/covariance", "/radiation_map/sources/activity")


def _dwell(n: int) -> DwellImage:
    return sharp_dwell(n, SOURCE)


class Listener:
    def __init__(self, node) -> None:
        self.voxels: list[PointCloud2] = []
        self.estimates: list[PointCloud2] = []
        self.sources: list[PoseArray] = []
        self.markers: list[MarkerArray] = []
        q = latched_qos(1)
        node.create_subscription(PointCloud2, "/radiation_map/voxels", self.voxels.append, q)
        node.create_subscription(PointCloud2, "/radiation_map/estimates", self.estimates.append, q)
        node.create_subscription(PoseArray, "/radiation_map/sources", self.sources.append, q)
        node.create_subscription(MarkerArray, "/radiation_map/markers", self.markers.append, q)


def _publish_dwells(node, dwells):
    q = latched_qos(16)
    pub_img = node.create_publisher(Image, "/gamma_camera/image", q)
    pub_rec = node.create_publisher(DiagnosticArray, "/gamma_camera/dwell", q)
    for d in dwells:
        images, record = dwell_to_messages([d])
        pub_rec.publish(record)  # record first: the assembler pairs in either order
        for im in images:
            pub_img.publish(im)
    return pub_img, pub_rec


def _mapper(snapshot, *extra: str) -> ConsoleProcess:
    args = ["--ros-args", "-p", f"bounds:={BOUNDS}", "-p", f"snapshot_path:={snapshot}"]
    for e in extra:
        args += ["-p", e]
    return ConsoleProcess("radiation_mapper", args)


def _poses(msg: PoseArray) -> np.ndarray:
    return np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses])


def assert_views_agree_with_the_table(node, estimates: PointCloud2, poses: PoseArray, markers):
    """The PoseArray and the markers are the table's views: same sources, same order, and the
    removed per-source arrays are published by nobody."""
    table = estimates_from_message(estimates)
    assert estimates.header.frame_id == poses.header.frame_id == "map"
    assert estimates.header.stamp == poses.header.stamp
    np.testing.assert_array_equal(_poses(poses).reshape(-1, 3), [e.position for e in table])
    spheres = [m for m in markers.markers if m.ns == "sources"]
    assert [m.scale.x for m in spheres] == pytest.approx([2 * e.spread_m for e in table])
    for gone in REMOVED_TOPICS:
        assert node.count_publishers(gone) == 0, gone
    assert node.count_publishers("/radiation_map/estimates") >= 1
    return table


def test_sigkill_and_restart_republish_the_same_map_and_sources(ros_node, tmp_path):
    snapshot = tmp_path / "state" / "map.npz"
    listen = Listener(ros_node)
    keep = _publish_dwells(ros_node, [_dwell(n) for n in range(3)])  # latched, stays up
    first = _mapper(snapshot)
    try:
        newest = _dwell(2).end

        def holds_all_three() -> bool:  # each view of the map, stamped with the newest dwell
            views = (listen.voxels, listen.estimates, listen.sources, listen.markers)
            return all(views) and all(
                to_sec(v[-1].header.stamp) == pytest.approx(newest)
                for v in (listen.voxels, listen.estimates, listen.sources)
            )

        ok = spin_until(
            ros_node,
            lambda: "3 dwells" in first.output() and holds_all_three(),
            timeout=120,
        )
        assert ok and listen.sources[-1].poses, first.output()
        voxels_before = pointcloud2_to_array(listen.voxels[-1]).copy()
        sources_before = _poses(listen.sources[-1])
        assert len(voxels_before) > 0
        assert np.linalg.norm(sources_before[0] - SOURCE) < 0.15, first.output()
        first.kill()  # SIGKILL: no shutdown hook runs
    finally:
        first.stop()
    n_vox, n_src = len(listen.voxels), len(listen.sources)
    second = _mapper(snapshot)
    try:
        ok = spin_until(
            ros_node,
            lambda: len(listen.voxels) > n_vox and len(listen.sources) > n_src,
            timeout=60,
        )
        assert ok, second.output()
        # The latched dwells arrive again (a loaded machine may take longer than the map)
        spin_until(ros_node, lambda: second.output().count("already in the map") >= 3, 120)
        spin_until(ros_node, holds_all_three, timeout=120)
        out = second.output()
        assert "3 dwell(s) restored" in out, out
        assert "already in the map" in out, out  # the replayed latched dwells are not re-applied
        assert " applied:" not in out, out
        voxels_after = pointcloud2_to_array(listen.voxels[-1])
        np.testing.assert_array_equal(voxels_after, voxels_before)
        np.testing.assert_array_equal(_poses(listen.sources[-1]), sources_before)
        assert [f.name for f in listen.voxels[-1].fields] == ["x", "y", "z", "intensity"]
        assert listen.voxels[-1].header.frame_id == "map"
        assert listen.markers and any(
            m.text.startswith("Cs-137") for m in listen.markers[-1].markers
        )
        assert spin_until(
            ros_node, lambda: listen.estimates[-1].header == listen.sources[-1].header, 10
        )
        table = assert_views_agree_with_the_table(
            ros_node, listen.estimates[-1], listen.sources[-1], listen.markers[-1]
        )
        assert table[0].isotope == "Cs-137" and 0 < table[0].confidence <= 1
        # stamped with the newest dwell the map holds (the planner pairs maps to dwells by it)
        assert to_sec(listen.estimates[-1].header.stamp) == pytest.approx(_dwell(2).end)
        assert np.isnan(table[0].activity_uci)  # occupancy does not estimate it
    finally:
        second.stop()
    del keep


def test_save_and_reset_services(ros_node, tmp_path):
    snapshot = tmp_path / "map.npz"
    listen = Listener(ros_node)
    mapper = _mapper(snapshot, "publish_threshold:=0.9")
    keep = None
    try:
        assert mapper.wait_for_output("ready:", timeout=60), mapper.output()
        keep = _publish_dwells(ros_node, [_dwell(0), _dwell(2)])
        assert spin_until(ros_node, lambda: "2 dwells" in mapper.output(), timeout=30), (
            mapper.output()
        )
        save = ros_node.create_client(Trigger, "/radiation_mapper/save")
        reset = ros_node.create_client(Trigger, "/radiation_mapper/reset")
        assert save.wait_for_service(timeout_sec=60)
        fut = save.call_async(Trigger.Request())
        assert spin_until(ros_node, fut.done, timeout=60)
        assert fut.result().success and "2 dwells" in fut.result().message
        assert snapshot.exists()
        n = len(listen.voxels)
        fut = reset.call_async(Trigger.Request())
        assert spin_until(ros_node, fut.done, timeout=60)
        assert fut.result().success
        assert spin_until(ros_node, lambda: len(listen.voxels) > n, timeout=60)
        assert listen.voxels[-1].width == 0 and not listen.sources[-1].poses
        assert spin_until(ros_node, lambda: listen.estimates[-1].width == 0, timeout=60)
    finally:
        mapper.stop()
    from gamma_loc.mapping.occupancy.persistence import load_snapshot

    assert load_snapshot(snapshot)[0].dwell_count == 0  # the reset reached the disk
    del keep


def test_bad_parameter_exits_2_naming_it(tmp_path):
    with _mapper(tmp_path / "m.npz", "voxel_size:=0.0") as proc:
        proc.proc.wait(timeout=60)
        assert proc.proc.returncode == 2
        assert "voxel_size" in proc.output()
