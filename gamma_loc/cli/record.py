"""``gamma-loc record BAG [--topics ...] [--duration S]``: DDS topics -> rosbag2 MCAP.

When the recording ends it also asks the gamma_loc nodes still running for what a replay needs
(camera mount, bounds, voxel size, isotopes) and stores it in the bag on ``/gamma_loc/config``
(``gamma_loc.tooling.config_store``, ``msg_adapters.bag_config``); ``--no-config`` leaves it out.
"""

from __future__ import annotations

import argparse
import json
import sys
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

    from gamma_loc.tooling.config_store import store_config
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
            stored = [] if args.no_config else store_config(session, recorder)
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
