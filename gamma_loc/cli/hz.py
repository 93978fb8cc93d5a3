"""``gamma-loc hz TOPIC [--window N] [--duration S]``: a topic's message rate.

Like ``ros2 topic hz``: every second it prints the rate over the last ``--window`` messages
(mean of the intervals between arrivals), with min / max / std of the intervals. Messages are
not decoded (raw subscription), so a fast point-cloud stream costs little.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import time

from gamma_loc.cli.errors import CliError

HELP = "message rate of a topic"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("topic", help="topic name, e.g. /odom")
    parser.add_argument("--window", type=int, default=100, metavar="N", help="default 100")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument(
        "--timeout", type=float, metavar="S", help="exit 1 if no publisher within S seconds"
    )
    parser.add_argument("--json", action="store_true", help="one JSON object per report")


def rate_report(arrivals: list[float]) -> dict[str, float] | None:
    """Rate and interval statistics of arrival times (s); None for fewer than 2 arrivals."""
    import numpy as np

    if len(arrivals) < 2:
        return None
    gaps = np.diff(np.asarray(arrivals, dtype=float))
    mean = float(gaps.mean())
    return {
        "rate_hz": 1.0 / mean if mean > 0 else float("inf"),
        "min_s": float(gaps.min()),
        "max_s": float(gaps.max()),
        "std_s": float(gaps.std()),
        "window": len(arrivals),
    }


def run(args: argparse.Namespace) -> int:
    topic = args.topic if args.topic.startswith("/") else f"/{args.topic}"
    if args.window < 2:
        raise CliError(f"--window must be >= 2 messages, got {args.window}")
    for flag, value in (("--duration", args.duration), ("--timeout", args.timeout)):
        if value is not None and not value > 0:
            raise CliError(f"{flag} must be > 0 seconds, got {value}")

    from gamma_loc.cli.echo import no_publisher, warn_if_absent
    from gamma_loc.tooling import graph, qos, types
    from gamma_loc.tooling.ros_context import ros_session

    arrivals: collections.deque[float] = collections.deque(maxlen=args.window)
    with ros_session("gamma_loc_hz") as session:
        warn_if_absent(session, topic, "hz", args.timeout)
        type_name = graph.wait_for_publisher(session, topic, args.timeout)
        if type_name is None:
            if session.stop.is_set():
                return 130
            raise no_publisher(session, topic, args.timeout)
        offers = graph.publisher_offers(session.node, topic)
        session.node.create_subscription(
            types.message_class(type_name),
            topic,
            lambda _raw: arrivals.append(time.monotonic()),
            qos.subscription_qos(offers),
            raw=True,
        )
        start = time.monotonic()
        next_report = start + 1.0
        while not session.stop.is_set():
            if args.duration is not None and time.monotonic() - start >= args.duration:
                break
            session.spin_for(max(0.0, next_report - time.monotonic()))
            next_report += 1.0
            report = rate_report(list(arrivals))
            if report is None:
                print(f"{topic}: waiting for messages", file=sys.stderr, flush=True)
            elif args.json:
                print(json.dumps({"topic": topic, **report}), flush=True)
            else:
                print(
                    f"average rate: {report['rate_hz']:.3f} Hz  min: {report['min_s']:.3f} s  "
                    f"max: {report['max_s']:.3f} s  std dev: {report['std_s']:.5f} s  "
                    f"window: {report['window']}",
                    flush=True,
                )
    return 0
