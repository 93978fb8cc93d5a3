"""One ``gamma-loc demo`` mission split over the two hosts of a ``netrig.NetRig``.

Run inside the base station's namespace (``ip netns exec <base> python netrig_mission.py ...``):
this process is the operator's side (the demo's simulated clock and mission monitor). The nodes
of ``--robot`` are started inside the robot's namespace (``ip netns exec <robot>``), the others
here. One ``gamma-loc record`` per host records the topics published on that host (a local
subscriber: it adds nothing to the link), with wall-clock log times the two hosts share, which
give per-topic bytes and the one-way latency of the topics that cross. Writes
``<out>/summary.json`` (the demo's summary) and ``<out>/rig.json`` (placement, link counters).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

OPERATOR = "operator"  # this process: /clock out; state, odom, dwells, goal, table in
OPERATOR_SUBS = (
    "/mission/state",
    "/odom",
    "/gamma_camera/dwell",
    "/goal_pose",
    "/radiation_map/estimates",
)  # fmt: skip  (gamma_loc.cli.demo.Monitor)
ECHO = "map_echo"  # placement (b): the operator's view of the map
ECHO_SUBS = ("/radiation_map/voxels", "/radiation_map/sources", "/radiation_map/markers")
NODE_NAMES = ("camera_driver", "mlem_imager", "radiation_mapper", "fim_planner", "sim_robot")


ROBOT_RECORDER = "robot_recorder"  # records the goal on the robot, for its latency


def node_topics(node: str) -> tuple[set[str], set[str]]:
    """(published, subscribed) topics of a process: a node's from its TOPICS table (occupancy
    mapper), plus ``/clock`` (the demo runs every node on simulated time)."""
    import importlib

    if node == OPERATOR:
        return {"/clock"}, set(OPERATOR_SUBS)
    if node == ECHO:
        return set(), set(ECHO_SUBS)
    if node == ROBOT_RECORDER:
        return set(), {"/goal_pose"}
    if node == "sim_camera":  # follows /odom; serves the driver over the robot's loopback
        return set(), {"/odom", "/clock"}
    table = importlib.import_module(f"gamma_loc.nodes.{node}").TOPICS
    pubs = {t.topic for t in table if t.direction == "pub"}
    subs = {
        t.topic for t in table if t.direction == "sub" and not t.description.startswith("mode ")
    }
    return pubs, subs | {"/clock"}


def flows(robot: set[str], base: set[str]) -> dict[str, dict]:
    """Per host: the topics published there, those with a subscriber on the other host, and
    how many processes there subscribe to each (DDS sends one copy to each)."""
    hosts = {"robot": robot | {ROBOT_RECORDER}, "base": base}
    pubs = {h: set().union(*(node_topics(n)[0] for n in ns)) for h, ns in hosts.items()}
    out: dict[str, dict] = {}
    for here, there in (("robot", "base"), ("base", "robot")):
        copies = {t: sum(t in node_topics(n)[1] for n in hosts[there]) for t in sorted(pubs[here])}
        out[here] = {
            "published": pubs[here],
            "crossing": {t for t, n in copies.items() if n},
            "copies": {t: n for t, n in copies.items() if n},
        }
    return out


def _recorder(gamma_loc: str, bag: Path, topics: set[str], prefix: list[str]):
    from gamma_loc.tooling.supervisor import ProcessSpec

    argv = [*prefix, gamma_loc, "record", str(bag), "--json", "--topics", *sorted(topics)]
    return ProcessSpec(f"record_{bag.stem}", argv, description=f"{len(topics)} topics")


def _log_receipts(mon) -> dict[str, list[list[int]]]:
    """Wrap the monitor's callbacks: when (wall clock) each odometry and dwell record arrived
    here, by header stamp, to match against the publishing host's recorder."""
    received: dict[str, list[list[int]]] = {"/odom": [], "/gamma_camera/dwell": []}
    for topic, name in (("/odom", "on_odom"), ("/gamma_camera/dwell", "on_dwell")):
        inner = getattr(mon, name)

        def hook(msg, inner=inner, log=received[topic]) -> None:
            stamp = msg.header.stamp if hasattr(msg, "header") else None
            if stamp is not None:
                log.append([stamp.sec * 1_000_000_000 + stamp.nanosec, time.time_ns()])
            inner(msg)

        setattr(mon, name, hook)
    return received


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--robot-ns", required=True)
    parser.add_argument("--robot", default="sim_camera,camera_driver,mlem_imager,sim_robot")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--scenario", default="demo_short")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--timeout", type=float, default=600.0)
    parser.add_argument("--map-echo", action="store_true", help="the base echoes the map")
    ns = parser.parse_args(argv)
    import gamma_loc.tooling.recorder as recorder_module
    from gamma_loc.cli import demo
    from gamma_loc.tooling import node_graph as ng
    from gamma_loc.tooling.supervisor import Supervisor

    robot_nodes = set(ns.robot.split(",")) - {""}
    base_nodes = ({"sim_camera", *NODE_NAMES} - robot_nodes) | {OPERATOR}
    if ns.map_echo:
        base_nodes.add(ECHO)
    topic_flows = flows(robot_nodes, base_nodes)

    dparser = argparse.ArgumentParser()
    demo.add_arguments(dparser)
    args = dparser.parse_args(
        ["--out", str(ns.out), "--scenario", ns.scenario, "--seed", str(ns.seed),
         "--timeout", str(ns.timeout)]
    )  # fmt: skip
    out = demo._fresh_out(args.out)
    setup = demo.plan_setup(args)
    specs = demo.process_specs(setup, out, args.seed)
    robot_prefix = ["ip", "netns", "exec", ns.robot_ns]
    for spec in specs:
        if spec.name in robot_nodes:
            spec.argv = [*robot_prefix, *spec.argv]
    gamma_loc = ng.find_executable("gamma-loc")
    # The robot also records the goal (a few hundred bytes once per waypoint), for its latency.
    robot_topics = topic_flows["robot"]["published"] | {"/goal_pose"}
    specs.append(_recorder(gamma_loc, out / "robot.mcap", robot_topics, robot_prefix))
    specs.append(_recorder(gamma_loc, out / "base.mcap", topic_flows["base"]["published"], []))

    class LinkRecorder(recorder_module.Recorder):
        """The demo's bag records nothing here: it would pull every topic over the link."""

        def wanted(self, topic: str) -> bool:
            return False

    recorder_module.Recorder = LinkRecorder  # GraphRun.run imports it at call time
    wall0 = time.monotonic()
    print(f"[rig] kernels warm ({demo.warm_caches(setup):.1f} s)", flush=True)
    log_file = open(out / "nodes.log", "w")  # noqa: SIM115 - closed below
    supervisor = Supervisor(specs, env=demo._child_env(), out=log_file)
    run = demo.GraphRun(args, setup, supervisor, wall0)
    mission_wall: list[float] = []
    original_mission = run._mission

    def timed_mission(*a, **kw):
        t0 = time.monotonic()
        try:
            return original_mission(*a, **kw)
        finally:
            mission_wall.append(time.monotonic() - t0)

    run._mission = timed_mission
    received = _log_receipts(run.mon)
    try:
        run.run()
    finally:
        killed = supervisor.stop(15.0) if supervisor.children else []
        log_file.close()
    summary = demo._finish(args, setup, run, killed, time.monotonic() - wall0)
    rig = {
        "robot": sorted(robot_nodes),
        "base": sorted(base_nodes),
        "flows": {
            h: {k: v if isinstance(v, dict) else sorted(v) for k, v in f.items()}
            for h, f in topic_flows.items()
        },
        "mission_wall_s": mission_wall[0] if mission_wall else None,
        "recorders_exit": {
            c.name: c.proc.returncode for c in supervisor.children if c.name.startswith("record")
        },
        "speed": setup.speed,
        "received": received,  # topic -> [[header stamp ns, wall receive ns], ...]
    }
    (out / "rig.json").write_text(json.dumps(rig, indent=2))
    print(f"[rig] {'SUCCESS' if summary['success'] else 'FAILED'}: {summary['stop_reason']}",
          flush=True)  # fmt: skip
    return 0 if summary["success"] else 1


if __name__ == "__main__":
    sys.exit(main())
