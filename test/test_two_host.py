"""Robot and base station on two hosts over a constrained link (docs/ros.md, "Two hosts").

Two network namespaces this test creates, joined by a veth pair shaped by a token bucket at 2, 5
and 20 Mbit/s (``test/netrig.py``; the kernel has no netem, so no loss or added delay), DDS
discovery between them with ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``, and the short bundled
mission (``demo_short``, seed 1, ``gamma-loc demo``'s simulated clock at 10x) split over them:

- placement (a): sim-camera, driver, imager and sim_robot on the robot; mapper and planner on
  the base (the operator's monitor there too);
- placement (b): everything on the robot; the base only monitors and echoes the map.

Each run writes its bytes per topic, latencies and link counters to ``two_host_<p>_<r>.json``
under ``$GAMMA_LOC_TWO_HOST_OUT`` (default: the test's tmp dir) for the table in docs/ros.md.
The rig's namespaces are removed after each test, pass or fail, and checked gone.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import netrig
import numpy as np
import pytest
import yaml
from ros_harness import ros_env, run_cli

from msg_adapters.bag import read_messages, read_raw

pytestmark = [pytest.mark.long, pytest.mark.ros, pytest.mark.timeout(1800)]  # 8 missions

ROOT = Path(__file__).resolve().parents[1]
MISSION = Path(__file__).parent / "netrig_mission.py"
SEED = 1
SCENARIO = "demo_short"
ERROR_BOUND_M = 0.10  # the demo's success bound (gamma_loc.cli.demo.SUCCESS_ERROR_M)
TIME_FACTOR = 1.5  # (a) at 5 Mbit/s: mission time within this x the one-host run
MAP_SHARE_BUDGET = 0.25  # README topic table: /radiation_map/voxels at most this of the link
PLACEMENTS = {
    "a": "sim_camera,camera_driver,mlem_imager,sim_robot",
    "b": "sim_camera,camera_driver,mlem_imager,sim_robot,radiation_mapper,fim_planner",
}
RATES_MBIT = (2.0, 5.0, 20.0)
VOXELS_MIN_PERIOD_S = yaml.safe_load((ROOT / "config" / "radiation_mapper.yaml").read_text())[
    "radiation_mapper"
]["ros__parameters"]["voxels_min_period"]


def _out_dir(tmp_path_factory) -> Path:
    where = os.environ.get("GAMMA_LOC_TWO_HOST_OUT")
    path = Path(where) if where else tmp_path_factory.mktemp("two_host")
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory) -> Path:
    return _out_dir(tmp_path_factory)


@pytest.fixture(scope="module")
def one_host(out_dir) -> dict:
    """The same mission on one host over loopback: the reference time and error."""
    out = out_dir / "one_host"
    res = run_cli(
        ["demo", "--out", out, "--scenario", SCENARIO, "--seed", SEED, "--timeout", "600"],
        timeout=900,
    )
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    return json.loads((out / "summary.json").read_text())


@pytest.fixture
def make_rig(request):
    """Build a rig at a rate; deleted at teardown whatever happened, and checked gone."""
    reason = netrig.available()
    if reason:
        pytest.skip(f"two-host rig: {reason}")
    netrig.remove_stale()
    rigs: list[netrig.NetRig] = []

    def build(rate_mbit: float) -> netrig.NetRig:
        rig = netrig.NetRig(rate_mbit, tag=str(len(rigs)))
        rigs.append(rig)
        return rig.up()

    def teardown() -> None:
        for rig in rigs:
            rig.down()
        left = [r for r in rigs if r.exists() or r.links_left()]
        assert not left, f"rig not removed: {[r.robot.namespace for r in left]}"

    request.addfinalizer(teardown)
    return build


# GAMMA_LOC_TWO_HOST_FLOW_CONTROL=0: the same runs without config/fastdds_link.xml (the control
# measurement in docs/ros.md)
FLOW_CONTROL = os.environ.get("GAMMA_LOC_TWO_HOST_FLOW_CONTROL", "1") != "0"


def _run_mission(rig: netrig.NetRig, placement: str, out: Path) -> subprocess.CompletedProcess:
    env = ros_env(netrig.discovery_env(rig, "subnet", flow_control=FLOW_CONTROL))
    argv = [
        *rig.base.exec_prefix(), sys.executable, str(MISSION),
        "--robot-ns", rig.robot.namespace, "--robot", PLACEMENTS[placement],
        "--out", str(out), "--scenario", SCENARIO, "--seed", str(SEED), "--timeout", "420",
    ]  # fmt: skip
    if placement == "b":
        argv.append("--map-echo")
    return subprocess.run(
        argv, capture_output=True, text=True, timeout=900, env=env, cwd=ROOT,
        stdin=subprocess.DEVNULL,
    )  # fmt: skip


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _bag_bytes(bag: Path) -> dict[str, dict[str, float]]:
    """Per topic: messages, serialized bytes, and the span of log times (wall clock, s)."""
    stats: dict[str, dict[str, float]] = {}
    for topic, _type, t_ns, raw in read_raw(bag):
        s = stats.setdefault(topic, {"messages": 0, "bytes": 0, "t0": np.inf, "t1": 0.0})
        s["messages"] += 1
        s["bytes"] += len(raw)
        s["t0"] = min(s["t0"], t_ns * 1e-9)
        s["t1"] = max(s["t1"], t_ns * 1e-9)
    return stats


def _latencies_ms(sent: dict[int, int], received: list[list[int]]) -> list[float]:
    """One-way latencies (ms) of messages matched by header stamp: the two hosts share a clock."""
    return [(rx - sent[stamp]) * 1e-6 for stamp, rx in received if stamp in sent]


def _percentiles(values: list[float]) -> dict[str, float | int]:
    if not values:
        return {"n": 0}
    v = np.asarray(values)
    return {"n": len(v), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max())}  # fmt: skip


def analyse(out: Path, rig_rate_mbit: float, counters: dict) -> dict:
    """The figures of one run: bytes/s per topic (wall and simulated), what crossed the link,
    odometry / dwell / goal latencies, the map's share."""
    summary = json.loads((out / "summary.json").read_text())
    rig = json.loads((out / "rig.json").read_text())
    wall = float(rig["mission_wall_s"])
    sim = float(summary["sim_s"])
    topics: dict[str, dict] = {}
    for host in ("robot", "base"):
        copies = rig["flows"][host]["copies"]  # topic -> subscribing processes on the other
        published = set(rig["flows"][host]["published"])
        for topic, s in _bag_bytes(out / f"{host}.mcap").items():
            if topic not in published:
                continue  # the robot's copy of the goal, for its latency only
            topics[topic] = {
                "from": host, "crosses": topic in copies, "copies": copies.get(topic, 0),
                "messages": int(s["messages"]), "bytes": int(s["bytes"]),
                "bytes_per_wall_s": s["bytes"] / wall, "bytes_per_sim_s": s["bytes"] / sim,
                # one copy per subscribing process on the other host
                "link_bytes_per_wall_s": s["bytes"] * copies.get(topic, 0) / wall,
            }  # fmt: skip
    robot_sent = {
        topic: {_stamp_ns(m): t for _, m, t in read_messages(out / "robot.mcap", [topic])}
        for topic in ("/odom", "/gamma_camera/dwell")
    }
    goal_host = "robot" if "fim_planner" in rig["robot"] else "base"
    goal_sent = {_stamp_ns(m): t for _, m, t in read_messages(out / f"{goal_host}.mcap",
                                                              ["/goal_pose"])}  # fmt: skip
    goal_rx = [[_stamp_ns(m), t] for _, m, t in read_messages(out / "robot.mcap", ["/goal_pose"])]
    latency = {
        topic: _percentiles(_latencies_ms(robot_sent[topic], rig["received"][topic]))
        for topic in robot_sent
    }
    latency["/goal_pose"] = _percentiles(_latencies_ms(goal_sent, goal_rx))
    link_bps = rig_rate_mbit * 1e6 / 8
    voxels = topics.get("/radiation_map/voxels", {})
    crossing_up = sum(t["bytes"] * t["copies"] for t in topics.values() if t["from"] == "robot")
    return {
        "rate_mbit": rig_rate_mbit,
        "robot": rig["robot"],
        "success": summary["success"], "stop_reason": summary["stop_reason"],
        "error_m": summary["error_m"], "sim_s": sim, "mission_wall_s": wall,
        "waypoints": summary["waypoints"],
        "topics": topics,
        "latency_ms": latency,
        "link": counters,
        "link_robot_to_base_bytes_per_wall_s": counters["robot"]["tx_bytes"] / wall,
        "crossing_robot_to_base_payload_bytes": crossing_up,
        "map_link_bytes_per_wall_s": voxels.get("link_bytes_per_wall_s", 0.0),
        "map_share_of_link": voxels.get("link_bytes_per_wall_s", 0.0) / link_bps,
    }  # fmt: skip


@pytest.mark.parametrize("rate_mbit", RATES_MBIT, ids=lambda r: f"{r:g}mbit")
@pytest.mark.parametrize("placement", sorted(PLACEMENTS))
def test_mission_over_a_constrained_link(placement, rate_mbit, make_rig, one_host, out_dir):
    rig = make_rig(rate_mbit)
    run_out = out_dir / f"{placement}_{rate_mbit:g}mbit"
    before = {"robot": rig.robot.counters(), "base": rig.base.counters()}
    res = _run_mission(rig, placement, run_out)
    after = {"robot": rig.robot.counters(), "base": rig.base.counters()}
    log = (run_out / "nodes.log").read_text()[-3000:] if (run_out / "nodes.log").exists() else ""
    assert (run_out / "rig.json").exists(), res.stdout[-3000:] + res.stderr[-3000:] + log
    counters = {h: {k: after[h][k] - before[h][k] for k in after[h]} for h in after}
    figures = analyse(run_out, rate_mbit, counters)
    figures["flow_control"] = FLOW_CONTROL
    figures["one_host"] = {k: one_host[k] for k in ("success", "error_m", "sim_s", "waypoints")}
    (out_dir / f"two_host_{placement}_{rate_mbit:g}mbit.json").write_text(
        json.dumps(figures, indent=2)
    )
    detail = json.dumps({k: v for k, v in figures.items() if k != "topics"}, indent=1)

    # The link really carried the traffic: what crossed (payload) fits in what the veth sent.
    assert counters["robot"]["tx_bytes"] >= 0.9 * figures["crossing_robot_to_base_payload_bytes"]
    # The map never takes more than its documented share of the link, and the mapper sent at
    # most one voxel cloud per voxels_min_period (config/radiation_mapper.yaml) of mission time.
    assert figures["map_share_of_link"] <= MAP_SHARE_BUDGET, detail
    clouds = figures["topics"]["/radiation_map/voxels"]["messages"]
    assert clouds <= figures["sim_s"] / VOXELS_MIN_PERIOD_S + 2, (clouds, detail)
    # Nothing the other host needs was starved: every crossing topic flowed, and the operator
    # got odometry and dwell records from the robot all mission long.
    for topic, t in figures["topics"].items():
        if t["crosses"] and topic not in ("/diagnostics",):
            assert t["messages"] > 0, (topic, detail)
    for topic in ("/odom", "/gamma_camera/dwell"):
        assert figures["latency_ms"][topic]["n"] > 0, (topic, detail)
    if placement == "a":
        assert figures["latency_ms"]["/goal_pose"]["n"] > 0, detail
    if placement == "a" and rate_mbit >= 5.0:
        assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:] + log
        assert figures["success"] and figures["stop_reason"] == "converged", detail
        assert figures["error_m"] <= ERROR_BOUND_M, detail
        # Mission time (simulated seconds: what the robot spends) against the one-host run.
        assert figures["sim_s"] <= TIME_FACTOR * one_host["sim_s"], detail


def test_rig_is_removed_even_when_the_test_body_fails(make_rig):
    rig = make_rig(5.0)
    assert rig.exists()
    names = (rig.robot.namespace, rig.base.namespace)
    rig.down()  # what the finalizer does after a failure, here by hand to look at the result
    assert not rig.exists() and not rig.links_left()
    assert not set(names) & set(netrig.rig_namespaces())
    # A killed run's leftovers (a dead creator's pid) are cleaned by name prefix.
    stale = f"{netrig.PREFIX}-999999999-robot0"
    subprocess.run(["ip", "netns", "add", stale], check=True)
    assert stale in netrig.remove_stale()
    assert stale not in netrig.rig_namespaces()
