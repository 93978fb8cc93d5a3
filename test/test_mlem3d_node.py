"""radiation_mapper in ``mode: mlem3d`` as a real process over DDS: events and odometry in,
the source table (fitted sources with covariances and activities) out, its RViz views derived
from it; the core's snapshot survives a restart; SIGINT runs the node's shutdown path."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray
from helpers.mapper_inputs import MLEM3D_PARAMS, camera_stops
from nav_msgs.msg import Odometry
from ros_harness import ConsoleProcess, spin_until
from sensor_msgs.msg import PointCloud2
from test_mapper_node import assert_views_agree_with_the_table
from visualization_msgs.msg import MarkerArray

from gamma_loc.mapping.factory import make_mapper
from gamma_loc.mapping.protocol import SnapshotMismatchError
from gamma_loc.nodes.common import latched_qos, reliable_qos
from msg_adapters.estimates import estimates_from_message
from msg_adapters.events import hits_to_pointcloud2
from msg_adapters.stamps import from_sec
from msg_adapters.transforms import matrix_to_odometry

SOURCE = np.array([3.0, 3.1, 1.2])
BOUNDS = [0.0, 0.0, 0.0, 5.0, 4.0, 2.5]


@pytest.fixture(scope="module")
def mission():
    return camera_stops(SOURCE)


def _params(snapshot) -> dict:
    return {"bounds": BOUNDS, **MLEM3D_PARAMS, "snapshot_path": str(snapshot)}


def test_core_poses_events_waits_for_odometry_and_survives_a_snapshot(mission, tmp_path):
    core = make_mapper("mlem3d", _params(tmp_path / "m.npz"))
    t, pose, hits = mission[0]
    core.add_events(hits)  # before any odometry: queued
    assert core.event_count["Cs-137"] == 0 and core.pending.size == hits.size
    for tt in np.arange(t - 1.0, t + 31.0, 0.1):
        core.add_pose(float(tt), pose)
    n = core.event_count["Cs-137"]
    assert n > 20 and core.pending.size == 0
    assert core.counters["posed_events"] == core.counters["events"]
    assert core.trajectory().live_s == pytest.approx(30.0, abs=1.0)
    core.save(tmp_path / "m.npz")
    again = make_mapper("mlem3d", _params(tmp_path / "m.npz"))
    assert again.load(tmp_path / "m.npz")
    assert again.event_count == core.event_count
    assert again.trajectory().live_s == pytest.approx(core.trajectory().live_s)
    other = make_mapper("mlem3d", {**_params(tmp_path / "x"), "bounds": [0, 0, 0, 9, 9, 9]})
    with pytest.raises(SnapshotMismatchError):
        other.load(tmp_path / "m.npz")


def _publish_mission(ros_node, mission) -> None:
    pub_ev = ros_node.create_publisher(PointCloud2, "/gamma_camera/events", reliable_qos(100))
    pub_od = ros_node.create_publisher(Odometry, "/odom", 50)
    assert spin_until(ros_node, lambda: pub_ev.get_subscription_count() > 0, timeout=60)
    assert spin_until(ros_node, lambda: pub_od.get_subscription_count() > 0, timeout=60)
    for t, pose, hits in mission:
        for k, tt in enumerate(np.arange(t - 2.0, t + 32.0, 0.5)):
            pub_od.publish(matrix_to_odometry(pose, stamp=from_sec(float(tt))))
            if k % 10 == 9:  # best-effort odometry, depth 50: never a burst that overruns it
                spin_until(ros_node, lambda: False, timeout=0.01)
        for lo in range(0, hits.size, 400):
            part = hits[lo : lo + 400]
            # keep events whole: extend the chunk to the end of its last event
            hi = lo + part.size
            while hi < hits.size and hits["event"][hi] == hits["event"][hi - 1]:
                hi += 1
            pub_ev.publish(hits_to_pointcloud2(hits[lo:hi]))
        spin_until(ros_node, lambda: False, timeout=0.3)


@pytest.mark.ros
def test_node_publishes_the_fitted_table_and_closes_on_sigint(ros_node, mission, tmp_path):
    snap = tmp_path / "state" / "map.npz"
    args = ["--ros-args", "-p", "mode:=mlem3d", "-p", "mlem3d_update_period:=1.0"]
    for k, v in _params(snap).items():
        args += ["-p", f"{k}:={v}"]
    estimates: list[PointCloud2] = []
    sources: list[PoseArray] = []
    markers: list[MarkerArray] = []
    q = latched_qos(1)
    ros_node.create_subscription(PointCloud2, "/radiation_map/estimates", estimates.append, q)
    ros_node.create_subscription(PoseArray, "/radiation_map/sources", sources.append, q)
    ros_node.create_subscription(MarkerArray, "/radiation_map/markers", markers.append, q)
    with ConsoleProcess("radiation_mapper", args) as proc:
        assert proc.wait_for_output("mode mlem3d", timeout=60), proc.output()
        _publish_mission(ros_node, mission)

        def found() -> bool:
            if not estimates or estimates[-1].width == 0:
                return False
            best = estimates_from_message(estimates[-1])[0]
            # all three dwells in: close to the source and precise
            return np.linalg.norm(best.position - SOURCE) < 0.2 and best.spread_m < 0.15

        assert spin_until(ros_node, found, timeout=120), proc.output()[-3000:]

        # ... and the views of that same table (published right after it, same stamp)
        def same_stamp() -> bool:
            if not (sources and markers):
                return False
            return sources[-1].header == estimates[-1].header == markers[-1].markers[-1].header

        assert spin_until(ros_node, same_stamp, timeout=60), proc.output()[-3000:]
        views = (estimates[-1], sources[-1], markers[-1])
        table = assert_views_agree_with_the_table(ros_node, *views)
        best = table[0]
        np.testing.assert_allclose(best.covariance, best.covariance.T, rtol=1e-9, atol=1e-15)
        assert np.linalg.eigvalsh(best.covariance).min() > 0
        assert best.activity_uci == pytest.approx(400.0, rel=0.4)
        assert 0 < best.activity_sigma_uci < 0.3 * best.activity_uci
        assert best.isotope == "Cs-137" and best.n_events > 0
        assert any("uCi" in m.text for m in markers[-1].markers)
        # SIGINT: run_node calls close(): the worker ends after its update, the snapshot stays
        assert proc.stop() == 0, proc.output()[-3000:]
        out = proc.output()
        assert "closed: worker stopped, final snapshot" in out, out[-3000:]
        assert "Traceback" not in out, out[-3000:]
    assert snap.with_suffix(".mlem3d.npz").exists()
