"""``gamma-loc echo TOPIC [--once] [--json] [--field a.b] [--points N] [--timeout S]``.

The type comes from the graph, so any installed message type works. Text output is YAML as
``ros2 topic echo`` prints it (nested messages as blocks, long arrays shortened); ``--json``
prints one JSON object per message (one line each), with arrays in full up to ``--max-array``
items. ``--field status.0.values`` prints one field; ``--points N`` decodes a PointCloud2's
first N points (``points:`` with one mapping per point, in place of the raw ``data`` bytes).
A topic that is not on the graph gets a warning naming the closest topics that are.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from gamma_loc.cli.errors import CliError

HELP = "print messages of a topic"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("topic", help="topic name, e.g. /radiation_map/sources")
    parser.add_argument("--once", action="store_true", help="print one message, then exit")
    parser.add_argument("--json", action="store_true", help="one JSON object per message")
    parser.add_argument(
        "--timeout",
        type=float,
        metavar="S",
        help="give up (exit 1) if no message arrived within S seconds (default: wait forever)",
    )
    parser.add_argument(
        "--field", metavar="A.B", help="print only this field (dots; numbers index arrays)"
    )
    parser.add_argument(
        "--points",
        type=int,
        metavar="N",
        help="PointCloud2: decode the first N points (replaces the raw data bytes)",
    )
    parser.add_argument(
        "--max-array",
        type=int,
        default=None,
        metavar="N",
        help="summarise arrays longer than N items (default: 8 in text, 100000 in --json; "
        "0: never)",
    )


def _render(msg: Any, args: argparse.Namespace, limit: int | None) -> str:
    from gamma_loc.tooling import msgdict

    plain = msgdict.message_to_dict(msg, None if args.field else limit)
    if args.points is not None:
        if not hasattr(msg, "point_step"):
            raise CliError(f"--points: {type(msg).__name__} is not a PointCloud2")
        plain.pop("data", None)
        plain["points"] = msgdict.decoded_points(msg, args.points)
    if args.field:
        try:
            plain = msgdict.to_plain(msgdict.select_field(plain, args.field), limit)
        except msgdict.FieldError as err:
            raise CliError(f"--field {err}") from None
    if args.json:
        return json.dumps(plain)
    return msgdict.plain_to_text(plain) + "\n---"


DISCOVERY_S = 5.0  # a topic still missing after this long is most likely a typo


def warn_if_absent(session: Any, topic: str, prog: str, timeout: float | None = None) -> None:
    """A warning with close names while waiting; with a --timeout shorter than discovery the
    error at the timeout says it instead (one line)."""
    from gamma_loc.tooling import graph

    if timeout is not None and timeout <= DISCOVERY_S:
        return
    warning = graph.absent_topic_warning(session, topic, DISCOVERY_S)
    if warning:
        print(f"gamma-loc {prog}: {warning}", file=sys.stderr, flush=True)


def no_publisher(session: Any, topic: str, timeout: float) -> CliError:
    import difflib

    from gamma_loc.tooling import graph

    known = sorted(graph.topic_types(session.node))
    close = difflib.get_close_matches(topic, known, n=3, cutoff=0.5)
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    return CliError(f"{topic}: no publisher within {timeout:g} s{hint}", code=1)


def run(args: argparse.Namespace) -> int:
    topic = args.topic if args.topic.startswith("/") else f"/{args.topic}"
    if args.timeout is not None and not args.timeout > 0:
        raise CliError(f"--timeout must be > 0 seconds, got {args.timeout}")
    if args.points is not None and args.points < 0:
        raise CliError(f"--points must be >= 0, got {args.points}")

    import time

    from gamma_loc.tooling import graph, msgdict, qos, types
    from gamma_loc.tooling.ros_context import ros_session

    if args.max_array is not None and args.max_array < 0:
        raise CliError(f"--max-array must be >= 0, got {args.max_array}")
    default_limit = msgdict.JSON_ARRAY_LIMIT if args.json else msgdict.TEXT_ARRAY_LIMIT
    limit = default_limit if args.max_array is None else (args.max_array or None)

    received: list = []
    printed = 0
    with ros_session("gamma_loc_echo") as session:
        start = time.monotonic()
        warn_if_absent(session, topic, "echo", args.timeout)
        remaining = None if args.timeout is None else args.timeout - (time.monotonic() - start)
        wait = None if remaining is None else max(remaining, 0.1)
        type_name = graph.wait_for_publisher(session, topic, wait)
        if type_name is None:
            if session.stop.is_set():
                return 130
            raise no_publisher(session, topic, args.timeout)
        try:
            msg_cls = types.message_class(type_name)
        except types.UnknownTypeError as err:
            raise CliError(f"{topic}: {err}", code=1) from None
        offers = graph.publisher_offers(session.node, topic)
        session.node.create_subscription(
            msg_cls, topic, received.append, qos.subscription_qos(offers, depth=100)
        )
        remaining = None if args.timeout is None else args.timeout - (time.monotonic() - start)
        while not session.stop.is_set():
            got = session.spin_until(lambda: bool(received), remaining)
            if not got:
                if session.stop.is_set():
                    break
                raise CliError(f"{topic}: no message within {args.timeout:g} s", code=1)
            remaining = None  # the timeout is for the first message only
            while received:
                sys.stdout.write(_render(received.pop(0), args, limit) + "\n")
                sys.stdout.flush()
                printed += 1
                if args.once:
                    return 0
    return 0 if printed else 130
