"""A bag recorded by ``gamma-loc record`` during ``up --sim`` replays with ``gamma-loc map`` and
``gamma-loc up --replay`` to the live run's sources with no flag given (long run): the mount
(z 0.7 m, on /tf_static) and the room's bounds travel in the bag (msg_adapters.bag_config)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray
from ros_harness import ConsoleProcess, run_cli, spin_until

from gamma_loc.nodes.common import latched_qos
from msg_adapters.bag_config import read_bag_config

pytestmark = [pytest.mark.ros, pytest.mark.long, pytest.mark.timeout(1800)]

SOURCES = "/radiation_map/sources"
BOUNDS = [0.0, 0.0, 0.0, 5.0, 4.0, 3.0]
TRUTH = np.array([3.6, 2.4, 1.2])
SCENARIO = """\
name: bag_config_room
bounds: [[0.0, 0.0, 0.0], [5.0, 4.0, 3.0]]
sources:
  - {isotope: Cs-137, activity_uCi: 2000.0, position: [3.6, 2.4, 1.2]}
background_cps: 5.0
robot: {start: [1.0, 1.0, 0.3], speed: 0.5, planar: true}
camera_mount: [0.0, 0.0, 0.7, 0.0, 0.0, 0.0]
"""
FAST = """\
mlem_imager:
  ros__parameters:
    min_cones: 150
    settle_time: 0.5
    resolution_deg: 4.0
"""


def _poses(msg: PoseArray) -> np.ndarray:
    return np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses])


def _wait_sources(ros_node, live, n_dwells: int, timeout: float) -> bool:
    return spin_until(ros_node, lambda: len([m for m in live if m.poses]) >= n_dwells, timeout)


def test_recorded_sim_run_replays_to_the_same_sources_with_no_flag(tmp_path, ros_node):
    scenario, params, bag = tmp_path / "room.yaml", tmp_path / "fast.yaml", tmp_path / "run"
    scenario.write_text(SCENARIO)
    params.write_text(FAST)
    live: list[PoseArray] = []
    ros_node.create_subscription(PoseArray, SOURCES, live.append, latched_qos())
    up_args = ["up", "--sim", "--scenario", scenario, "--params", params, "--seed", "4"]
    with (
        ConsoleProcess("gamma-loc", up_args) as up,
        ConsoleProcess("gamma-loc", ["record", bag]) as rec,
    ):
        assert _wait_sources(ros_node, live, 3, 300), up.output()[-4000:]
        assert rec.stop() == 0, rec.output()
        assert "on /gamma_loc/config" in rec.output() and "bounds" in rec.output(), rec.output()
        assert up.stop() == 0, up.output()[-4000:]
    for m in [m for m in live if m.poses]:
        print("live", np.round(_poses(m), 2).tolist())
    live_sources = _poses([m for m in live if m.poses][-1])
    assert np.linalg.norm(live_sources[0] - TRUTH) < 0.5, live_sources

    cfg, problems = read_bag_config(bag)
    assert not problems, problems
    assert cfg.values["camera_mount"] == pytest.approx([0, 0, 0.7, 0, 0, 0])
    assert cfg.origin["camera_mount"] == "/tf_static base_link -> gamma_camera"
    assert cfg.values["bounds"] == pytest.approx(BOUNDS)

    # gamma-loc map, no flag: the dwells at z 0.3 + 0.7, the room's box
    res = run_cli(["map", bag, "--json", "--out", tmp_path / "map"], timeout=600)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert np.ravel(summary["bounds"]).tolist() == pytest.approx(BOUNDS)
    assert all(d["z"] == pytest.approx(1.0, abs=1e-6) for d in summary["dwell_list"])
    mapped = np.array([[s[k] for k in "xyz"] for s in summary["sources"]])
    print(f"live {np.round(live_sources[0], 3)}, map {np.round(mapped[0], 3)}")
    assert np.linalg.norm(mapped[0] - live_sources[0]) < 0.3, (mapped, live_sources)

    # up --replay, no flag: the graph maps the bag's inputs in the recorded configuration
    replayed: list[PoseArray] = []
    ros_node.create_subscription(PoseArray, SOURCES, replayed.append, latched_qos())
    with ConsoleProcess("gamma-loc", ["up", "--replay", bag, "--rate", "4"]) as rep:
        assert rep.wait_for_output("bag config: camera_mount", 120), rep.output()[-3000:]
        done = spin_until(ros_node, lambda: "play finished" in rep.output(), 600)
        assert done, rep.output()[-4000:]
        assert spin_until(ros_node, lambda: any(m.poses for m in replayed), 120)
        rep.stop()
    again = _poses([m for m in replayed if m.poses][-1])
    print(f"up --replay {np.round(again[0], 3)} (truth {TRUTH})")
    assert np.all((again >= np.array(BOUNDS[:3]) - 1e-6) & (again <= np.array(BOUNDS[3:]) + 1e-6))
    assert np.linalg.norm(again[0] - live_sources[0]) < 0.3, (again, live_sources)
