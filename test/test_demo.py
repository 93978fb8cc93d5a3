"""``gamma-loc demo`` end to end: six real processes over DDS on simulated time, short scenario."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ros_harness import run_cli

from msg_adapters.bag import bag_topics, read_messages
from msg_adapters.bag_config import read_bag_config

pytestmark = pytest.mark.ros


def test_short_demo_localizes_the_source_through_the_real_processes(tmp_path):
    out = tmp_path / "demo"
    res = run_cli(
        ["demo", "--out", out, "--scenario", "demo_short", "--seed", "1", "--timeout", "240"],
        timeout=300,
    )
    log = (out / "nodes.log").read_text() if (out / "nodes.log").exists() else ""
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:] + log[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] is True
    assert summary["stop_reason"] == "converged"
    # 10 cm is what the scenario's 200-cone dwells deliver (docs/planning.md, "demo_short")
    assert summary["error_m"] <= 0.10
    truth = np.array([4.0, 2.6, 1.4])  # config/scenarios/demo_short.yaml
    best = summary["sources"][0]
    assert (
        np.linalg.norm([best["x"] - truth[0], best["y"] - truth[1], best["z"] - truth[2]]) <= 0.10
    )
    assert best["spread_m"] < 0.15
    assert summary["waypoints"] >= 3 and summary["distance_m"] > 0.5 and summary["dwell_s"] > 10
    assert "[demo]" in res.stdout and "SUCCESS" in res.stdout  # progress was printed

    # Every topic of the graph is in the bag, logged on simulated time.
    names = {t.name for t in bag_topics(out / "run.mcap")}
    for topic in (
        "/gamma_camera/events",
        "/gamma_camera/image",
        "/gamma_camera/dwell",
        "/odom",
        "/radiation_map/sources",
        "/goal_pose",
        "/mission/state",
    ):
        assert topic in names, names
    # What a replay needs is in the bag, from the running nodes, as `gamma-loc record` stores it
    cfg, problems = read_bag_config(out / "run.mcap")
    assert not problems and not cfg.missing(), (problems, cfg.values)
    assert sorted(summary["bag_config"]) == sorted(cfg.values)
    assert cfg.values["bounds"] == pytest.approx([0.0, 0.0, 0.0, 6.0, 5.0, 3.0])  # demo_short
    assert cfg.values["isotopes"] == ["Cs-137"] and cfg.values["voxel_size"] > 0
    assert cfg.origin["bounds"] == "/radiation_mapper bounds"
    goals = list(read_messages(out / "run.mcap", ["/goal_pose"]))
    # One goal between each two waypoints, but for the start: when the first dwell's image comes
    # late (a cold cache on a fresh clone: 6.5 s to image it), the camera's next dwell at the
    # start counts as a waypoint too, before the first goal.
    assert summary["waypoints"] - 2 <= len(goals) <= summary["waypoints"] - 1
    t_log = np.array([t_ns for _, _, t_ns in goals]) * 1e-9
    # Logged on the simulated clock (it starts at 10 s), not the wall clock (~1.7e9 s).
    assert np.all(t_log > 10.0) and t_log.max() <= 10.0 + summary["sim_s"] + 1.0

    import open3d as o3d

    cloud = o3d.io.read_point_cloud(str(out / "map.ply"))
    assert len(cloud.points) == summary["map_voxels"] > 0
    assert (out / "mission.png").stat().st_size > 10_000


def test_demo_refuses_a_bad_scenario_with_one_line(tmp_path):
    res = run_cli(["demo", "--out", tmp_path, "--scenario", tmp_path / "nope.yaml"], timeout=60)
    assert res.returncode == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "nope.yaml" in lines[0] and "Traceback" not in res.stderr
    res = run_cli(
        ["demo", "--out", tmp_path, "--scenario", "demo_short", "--start", "50,1,1"], timeout=60
    )
    assert res.returncode == 2 and "--start" in res.stderr


def test_the_clock_waits_for_a_simulated_camera_that_is_behind():
    """The sim camera serves an interval once odometry covers it, so it can fall behind: the
    demo's clock then holds (the driver would otherwise re-date the late stream), but never
    longer than GATE_TIMEOUT_S of wall time."""
    from gamma_loc.cli import demo

    gate = demo.ClockGate(dwell_limit_s=61.5)
    mon = demo.Monitor(gate)
    assert not gate.holds(0.0, mon, 100.0)  # no camera heard yet: time runs
    mon.camera_served = 100.0 - demo.CAMERA_LAG_S / 2
    assert not gate.holds(0.0, mon, 100.0)
    mon.camera_served = 100.0 - 2 * demo.CAMERA_LAG_S
    assert gate.holds(1.0, mon, 100.0) and gate.holds(2.0, mon, 100.0)
    assert not gate.holds(2.0 + demo.GATE_TIMEOUT_S, mon, 100.0)  # stuck camera: time runs
    mon.camera_served = 100.0  # caught up, then behind again: a new hold
    assert not gate.holds(30.0, mon, 100.0)
    mon.camera_served = 99.0
    assert gate.holds(31.0, mon, 100.0) and gate.camera_holds == 2
