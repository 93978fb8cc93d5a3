"""``gamma-loc map`` on a bag recorded from the simulation: the sources come out where they are."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ros_harness import run_cli

from gamma_loc.geometry import interpolate_pose, make_pose
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World
from msg_adapters.bag import BagWriter
from msg_adapters.events import hits_to_pointcloud2
from msg_adapters.stamps import from_sec
from msg_adapters.transforms import matrix_to_odometry

TRUTH = {"Cs-137": np.array([1.6, 2.6, 1.0]), "Co-60": np.array([3.6, 2.2, 1.4])}
MOUNT_Z = 0.3  # camera 0.3 m above base_link
T0 = 1000.0


def _timeline(stops, dwell=60.0, speed=0.5, settle=2.0):
    """(t_start, t_end, pose0, pose1) segments of a stop-and-go drive (poses of base_link)."""
    segs, t = [], T0
    for k, p in enumerate(stops):
        still = make_pose(p)
        segs.append((t, t + settle + dwell, still, still))
        t += settle + dwell
        if k + 1 < len(stops):
            dt = float(np.linalg.norm(np.subtract(stops[k + 1], p))) / speed
            segs.append((t, t + dt, still, make_pose(stops[k + 1])))
            t += dt
    return segs


def _pose_at(segs, t):
    for a, b, p0, p1 in segs:
        if a <= t <= b:
            return interpolate_pose(a, p0, b, p1, t)
    return segs[-1][3]


def write_sim_bag(path, seed=21, chunk=0.5, extra=None):
    """``extra(bag)``: writes more into the bag before it is closed."""
    world = World(
        sources=[PointSource(iso, 100.0 * UCI_TO_BQ, pos) for iso, pos in TRUTH.items()],
        background_cps=5.0,
    )
    sim = CameraSimulator(world, seed)
    mount = make_pose([0.0, 0.0, MOUNT_Z])
    segs = _timeline([(x, 0.8, 0.2) for x in (1.0, 2.0, 3.0, 4.0)])
    t_end = segs[-1][1]

    def moving_pose(s):
        return _pose_at(segs, s) @ mount

    with BagWriter(path) as bag:
        for t in np.arange(T0, t_end, 0.1):  # odometry at 10 Hz
            odom = matrix_to_odometry(_pose_at(segs, t), stamp=from_sec(t))
            bag.write("/odom", odom, int(round(t * 1e9)))
        for t in np.arange(T0, t_end, chunk):
            moving = any(a <= t < b and not np.array_equal(p0, p1) for a, b, p0, p1 in segs)
            pose = moving_pose if moving else _pose_at(segs, t) @ mount
            hits, _ = sim.simulate(pose, chunk, t)
            if hits.size:
                cloud = hits_to_pointcloud2(hits, stamp_sec=t)
                bag.write("/gamma_camera/events", cloud, int(round((t + chunk) * 1e9)))
        if extra is not None:
            extra(bag)


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("bag") / "sim.mcap"
    write_sim_bag(path)
    return path


def test_map_localizes_the_sources_of_a_simulated_bag(sim_bag, tmp_path):
    out = tmp_path / "out"
    res = run_cli(
        ["map", sim_bag, "--json", "--out", out, "--camera-mount", f"0,0,{MOUNT_Z},0,0,0"],
        timeout=240,
    )
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["dwells"] == 4
    assert sorted(summary["isotopes"]) == ["Co-60", "Cs-137"]  # found from the spectrum
    for d in summary["dwell_list"]:
        assert d["duration_s"] == pytest.approx(60.0, abs=1.5)
        assert d["z"] == pytest.approx(0.2 + MOUNT_Z, abs=1e-6)
    for iso, pos in TRUTH.items():
        mine = [s for s in summary["sources"] if s["isotope"] == iso]
        assert mine, summary["sources"]
        err = float(np.linalg.norm([mine[0]["x"] - pos[0], mine[0]["y"] - pos[1],
                                    mine[0]["z"] - pos[2]]))  # fmt: skip
        print(f"{iso}: error {err:.3f} m, spread {mine[0]['spread_m']:.3f} m")
        assert err < 0.3
        assert set(mine[0]) >= {"x", "y", "z", "isotope", "spread_m"}
    confidences = [s["confidence"] for s in summary["sources"]]
    assert confidences == sorted(confidences, reverse=True)

    from gamma_loc.mapping.occupancy.persistence import load_snapshot

    rmap, extra = load_snapshot(out / "map.npz")
    assert sorted(rmap.isotopes) == ["Co-60", "Cs-137"] and rmap.dwell_count == 4
    assert len(extra["dwells"]) == 4
    import open3d as o3d

    cloud = o3d.io.read_point_cloud(str(out / "map.ply"))
    assert len(cloud.points) == summary["ply_voxels"] > 0
    assert cloud.has_colors()
    assert (out / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_bags_are_one_line_exit_2(tmp_path, capsys):
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"\x00" * 100)
    res = run_cli(["map", garbage])  # a real process: exit code and stderr as a user sees them
    assert res.returncode == 2
    assert "garbage.mcap" in res.stderr and res.stderr.strip().count("\n") == 0

    from gamma_loc.cli import main

    no_odom = tmp_path / "no_odom.mcap"
    with BagWriter(no_odom) as bag:
        bag.write("/odom_other", matrix_to_odometry(np.eye(4), stamp=from_sec(1.0)), 1)
    capsys.readouterr()
    assert main(["map", str(no_odom), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "no_odom.mcap" in err and "/gamma_camera/events" in err
    assert err.strip().count("\n") == 0
    assert main(["map", str(no_odom), "--isotopes", "Unobtainium-1"]) == 2
    assert "Unobtainium-1" in capsys.readouterr().err
