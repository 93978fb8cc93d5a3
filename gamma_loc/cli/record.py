"""``gamma-loc record BAG [--topics ...] [--duration S]``: DDS topics -> rosbag2 MCAP.

When the recording ends it also asks the gamma_loc nodes still running for what a replay needs
(camera mount, bounds, voxel size, isotopes) and stores it in the bag on ``/gamma_loc/config``
(``msg_adapters.bag_config``); ``--no-config`` leaves it out.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from gamma_loc.cli.errors import CliError, InputError

HELP = "record topics to a rosbag2 MCAP file"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "bag",
        type=Path,
        help="output: a rosbag2 directory, or a single file if it ends in .mcap (must not exist)",
    )
    parser.add_argument(
        "--topics",
        nargs="+",
        metavar="TOPIC",
        help="record only these topics (default: all but /rosout and /parameter_events)",
    )
    parser.add_argument(
        "--duration", type=float, metavar="S", help="stop after S seconds (default: Ctrl-C)"
    )
    parser.add_argument("--json", action="store_true", help="print a summary as JSON on stdout")
    parser.add_argument(
        "--no-config",
        action="store_true",
        help="do not store the nodes' mount / bounds / voxel size / isotopes in the bag",
    )


def _node_parameters(session, node_name: str, names: list[str], timeout: float = 3.0) -> dict:
    """``names`` of a running node through its parameter service ({} if it does not answer)."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    client = session.node.create_client(GetParameters, f"/{node_name}/get_parameters")
    try:
        if not client.wait_for_service(timeout_sec=timeout):
            return {}
        future = client.call_async(GetParameters.Request(names=names))
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            session.executor.spin_once(timeout_sec=0.05)  # also after Ctrl-C: stop is set
        if not future.done() or future.result() is None:
            return {}
        values = [parameter_value_to_python(v) for v in future.result().values]
        return {n: v for n, v in zip(names, values, strict=False) if v is not None}
    finally:
        session.node.destroy_client(client)


def _store_config(session, recorder) -> list[str]:
    """Write /gamma_loc/config from the live nodes; returns the keys stored."""
    from msg_adapters.bag import serialize
    from msg_adapters.bag_config import CONFIG_TOPIC, SOURCES, config_message

    by_node: dict[str, list[str]] = {}
    for pairs in SOURCES.values():
        for node, param in pairs:
            by_node.setdefault(node, []).append(param)
    running = set(session.node.get_node_names())  # ask only nodes that are there: no waiting
    answers = {
        node: _node_parameters(session, node, names) if node in running else {}
        for node, names in by_node.items()
    }
    values, origin = {}, {}
    for key, pairs in SOURCES.items():
        for node, param in pairs:
            v = answers[node].get(param)
            if v is not None and v != []:
                values[key] = list(v) if isinstance(v, list | tuple) else v
                origin[key] = f"/{node} {param}"
                break
    if values:
        raw = serialize(config_message(values, origin))
        recorder.writer.write_raw(CONFIG_TOPIC, recorder.clock(), raw, "std_msgs/msg/String")
    return sorted(values)


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration > 0:
        raise CliError(f"--duration must be > 0 seconds, got {args.duration}")
    topics = None
    if args.topics:
        topics = [t if t.startswith("/") else f"/{t}" for t in args.topics]
    if args.bag.exists():
        raise InputError(args.bag, "already exists (choose a new bag name)")
    if not args.bag.parent.is_dir() and str(args.bag.parent) not in ("", "."):
        raise InputError(args.bag, f"directory {args.bag.parent} does not exist")

    from gamma_loc.tooling.recorder import Recorder, log
    from gamma_loc.tooling.ros_context import ros_session
    from msg_adapters.bag import BagError

    with ros_session("gamma_loc_record") as session:
        try:
            recorder = Recorder(session, args.bag, topics)
        except BagError as err:
            raise CliError(str(err)) from None
        try:
            recorder.run(args.duration)
            stored = [] if args.no_config else _store_config(session, recorder)
        finally:
            recorder.close()  # always: a bag without its summary is what Ctrl-C must not leave
    summary = recorder.summary()
    total = sum(t["messages"] for t in summary["topics"].values())
    log(f"wrote {total} messages on {len(summary['topics'])} topics to {args.bag}")
    if not args.no_config:
        log("stored " + (", ".join(stored) if stored else "no config (no gamma_loc node answered)")
            + " on /gamma_loc/config")  # fmt: skip
    missing = [t for t in topics or [] if t not in summary["topics"]]
    if args.json:
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    if missing:  # a typo must not pass as a recording
        raise CliError(f"never published: {', '.join(missing)} (not in {args.bag})", code=1)
    return 0
