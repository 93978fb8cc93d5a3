"""radiation_mapper in ``mode: mlem3d`` as a real process over DDS: events and odometry in,
fitted sources with covariances out; the core's snapshot survives a restart."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Odometry
from ros_harness import ConsoleProcess, spin_until
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray

from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.mapping.mlem3d.online import OnlineMapper3D
from gamma_loc.nodes.common import latched_qos, reliable_qos
from gamma_loc.nodes.mapper_mlem3d import online_settings
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World
from msg_adapters.events import hits_to_pointcloud2
from msg_adapters.stamps import from_sec
from msg_adapters.transforms import matrix_to_odometry

SOURCE = np.array([3.0, 3.1, 1.2])
BOUNDS = [0.0, 0.0, 0.0, 5.0, 4.0, 2.5]
T0 = 1000.0


@pytest.fixture(scope="module")
def mission():
    """Three 30 s dwells of a 400 uCi Cs-137 source, the robot turning between them."""
    world = World(sources=[PointSource("Cs-137", 400 * UCI_TO_BQ, SOURCE)], background_cps=5.0)
    cam = CameraSimulator(world, 17)
    dwells = []
    for k, x in enumerate((0.8, 2.4, 4.2)):
        pose = make_pose([x, 1.0, 0.5], rpy_to_matrix(0.0, 0.0, 0.8 * k))
        t = T0 + 40.0 * k
        dwells.append((t, pose, cam.simulate(pose, 30.0, t)[0]))
    return dwells


def _params(snapshot) -> dict:
    return {
        "bounds": BOUNDS,
        "mlem3d_isotopes": ["Cs-137"],
        "mlem3d_camera_mount": [0.0] * 6,
        "mlem3d_coarse_voxel": 0.5,
        "mlem3d_levels": 2,
        "mlem3d_iterations": 10,
        "mlem3d_fine_iterations": 8,
        "mlem3d_max_events": 20000,
        "fit_max_sources": 3,
        "fit_criterion": "bic",
        "snapshot_path": str(snapshot),
    }


def test_core_poses_events_waits_for_odometry_and_survives_a_snapshot(mission, tmp_path):
    core = OnlineMapper3D(online_settings(_params(tmp_path / "m.npz")))
    t, pose, hits = mission[0]
    core.add_events(hits)  # before any odometry: queued
    assert core.event_count["Cs-137"] == 0 and core.pending.size == hits.size
    for tt in np.arange(t - 1.0, t + 31.0, 0.1):
        core.add_odometry(float(tt), pose)
    n = core.event_count["Cs-137"]
    assert n > 20 and core.pending.size == 0
    assert core.counters["posed_events"] == core.counters["events"]
    assert core.trajectory().live_s == pytest.approx(30.0, abs=1.0)
    core.save(tmp_path / "m.npz")
    again = OnlineMapper3D(online_settings(_params(tmp_path / "m.npz")))
    assert again.load(tmp_path / "m.npz")
    assert again.event_count == core.event_count
    assert again.trajectory().live_s == pytest.approx(core.trajectory().live_s)
    other = OnlineMapper3D(
        online_settings({**_params(tmp_path / "x"), "bounds": [0, 0, 0, 9, 9, 9]})
    )
    assert not other.load(tmp_path / "m.npz")


@pytest.mark.ros
def test_node_publishes_fitted_sources_with_covariance(ros_node, mission, tmp_path):
    snap = tmp_path / "state" / "map.npz"
    args = ["--ros-args", "-p", "mode:=mlem3d", "-p", "mlem3d_update_period:=1.0"]
    for k, v in _params(snap).items():
        args += ["-p", f"{k}:={v}"]
    sources: list[PoseArray] = []
    covs: list[Float64MultiArray] = []
    acts: list[Float64MultiArray] = []
    q = latched_qos(1)
    ros_node.create_subscription(PoseArray, "/radiation_map/sources", sources.append, q)
    ros_node.create_subscription(
        Float64MultiArray, "/radiation_map/sources/covariance", covs.append, q
    )
    ros_node.create_subscription(
        Float64MultiArray, "/radiation_map/sources/activity", acts.append, q
    )
    pub_ev = ros_node.create_publisher(PointCloud2, "/gamma_camera/events", reliable_qos(100))
    pub_od = ros_node.create_publisher(Odometry, "/odom", 50)
    with ConsoleProcess("radiation_mapper", args) as proc:
        assert proc.wait_for_output("mode mlem3d", timeout=60), proc.output()
        assert spin_until(ros_node, lambda: pub_ev.get_subscription_count() > 0, timeout=20)
        for t, pose, hits in mission:
            for tt in np.arange(t - 2.0, t + 32.0, 0.5):
                pub_od.publish(matrix_to_odometry(pose, stamp=from_sec(float(tt))))
            for lo in range(0, hits.size, 400):
                part = hits[lo : lo + 400]
                # keep events whole: extend the chunk to the end of its last event
                hi = lo + part.size
                while hi < hits.size and hits["event"][hi] == hits["event"][hi - 1]:
                    hi += 1
                pub_ev.publish(hits_to_pointcloud2(hits[lo:hi]))
            spin_until(ros_node, lambda: False, timeout=0.3)

        def found() -> bool:
            if not sources or not sources[-1].poses or not covs or not covs[-1].data:
                return False
            p = sources[-1].poses[0].position
            k = len(sources[-1].poses)
            if len(covs[-1].data) != 16 * k or not acts or len(acts[-1].data) != 2 * k:
                return False
            c = np.array(covs[-1].data).reshape(k, 4, 4)[0, :3, :3]
            sigma = np.sqrt(np.linalg.eigvalsh(c)[-1])
            # all three dwells in: close to the source and precise
            return np.linalg.norm(np.array([p.x, p.y, p.z]) - SOURCE) < 0.2 and sigma < 0.15

        assert spin_until(ros_node, found, timeout=120), proc.output()[-3000:]
        k = len(sources[-1].poses)
        cov = np.array(covs[-1].data).reshape(k, 4, 4)
        assert [d.label for d in covs[-1].layout.dim] == ["source", "row", "col"]
        np.testing.assert_allclose(cov[0], cov[0].T, rtol=1e-9, atol=1e-15)
        assert np.linalg.eigvalsh(cov[0][:3, :3]).min() > 0
        act = np.array(acts[-1].data).reshape(k, 2)
        assert act[0, 0] == pytest.approx(400.0, rel=0.4) and 0 < act[0, 1] < 0.3 * act[0, 0]
    assert snap.with_suffix(".mlem3d.npz").exists()
