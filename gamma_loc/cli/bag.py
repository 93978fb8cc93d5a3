"""``gamma-loc bag info BAG [--json]``: what a rosbag2 / MCAP file holds.

Like ``ros2 bag info``: storage, duration, start and end, message count, and per topic its type,
message count and the QoS its publishers offered.
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import UTC, datetime
from pathlib import Path

from gamma_loc.cli.errors import CliError, InputError

HELP = "bag info BAG: topics, types, counts, QoS, time span"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("verb", choices=("info",), help="info: summarise the bag")
    parser.add_argument("bag", type=Path, help="a rosbag2 directory or a single .mcap file")
    parser.add_argument("--json", action="store_true", help="one JSON object")


def _stamp(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, tz=UTC).isoformat(timespec="milliseconds")


def summary(path: Path) -> dict:
    from rosbags.rosbag2 import Reader

    from msg_adapters.bag import BagError, bag_topics

    try:
        topics = bag_topics(path)  # BagError names the file
        reader = Reader(path)
        reader.open()
    except BagError as err:
        raise CliError(str(err)) from None
    except Exception as err:
        raise InputError(path, f"not a readable rosbag2/MCAP bag ({err})") from None
    try:
        count = reader.message_count
        start, end = (reader.start_time, reader.end_time) if count else (0, 0)
        files = [str(p) for p in getattr(reader, "paths", [])]
    finally:
        reader.close()
    return {
        "bag": str(path),
        "files": files,
        "messages": count,
        "duration_s": (end - start) / 1e9 if count else 0.0,
        "start_ns": start,
        "end_ns": end,
        "topics": [
            {
                "name": t.name,
                "type": t.type_name,
                "count": t.count,
                "qos": [_qos(q) for q in t.offers],
            }
            for t in sorted(topics, key=lambda t: t.name)
        ],
    }


def _qos(q) -> str:
    reliability = q.reliability.name.lower()
    durability = q.durability.name.lower()
    depth = f", depth {q.depth}" if q.depth else ""
    return f"{reliability}, {durability}{depth}"


def run(args: argparse.Namespace) -> int:
    if not args.bag.exists():
        raise InputError(args.bag, "no such bag (file or directory)")
    info = summary(args.bag)
    if args.json:
        json.dump(info, sys.stdout)
        sys.stdout.write("\n")
        return 0
    print(f"Bag:          {info['bag']}")
    print(f"Duration:     {info['duration_s']:.3f} s")
    if info["messages"]:
        print(f"Start:        {_stamp(info['start_ns'])}")
        print(f"End:          {_stamp(info['end_ns'])}")
    print(f"Messages:     {info['messages']}")
    width = max((len(t["name"]) for t in info["topics"]), default=0)
    print(f"Topics ({len(info['topics'])}):")
    for t in info["topics"]:
        qos = f"  [{'; '.join(sorted(set(t['qos'])))}]" if t["qos"] else ""
        print(f"  {t['name']:<{width}}  {t['type']}  {t['count']} msgs{qos}")
    return 0
