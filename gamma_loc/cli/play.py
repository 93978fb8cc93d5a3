"""``gamma-loc play BAG [--rate R] [--loop] [--topics ...]``: replay with timing and /clock."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from gamma_loc.cli.errors import CliError, InputError

HELP = "replay a rosbag2 file with its timing and /clock"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="a rosbag2 directory or a single .mcap file")
    parser.add_argument(
        "--rate", type=float, default=1.0, metavar="R", help="speed factor (default 1.0)"
    )
    parser.add_argument("--loop", action="store_true", help="start over at the end, until Ctrl-C")
    parser.add_argument(
        "--topics", nargs="+", metavar="TOPIC", help="play only these topics (default: all)"
    )
    parser.add_argument(
        "--delay",
        type=float,
        default=1.0,
        metavar="S",
        help="wait S seconds before the first message so subscribers can connect (default 1)",
    )
    parser.add_argument(
        "--linger",
        type=float,
        default=0.0,
        metavar="S",
        help="keep publishing latched topics S seconds after the end (default 0)",
    )
    parser.add_argument(
        "--wait-for-subscribers",
        nargs="+",
        default=[],
        metavar="TOPIC",
        help="before playing, wait (up to --wait-timeout) until these topics have a subscriber",
    )
    parser.add_argument(
        "--wait-timeout", type=float, default=60.0, metavar="S", help="default 60 s"
    )
    parser.add_argument("--json", action="store_true", help="print message counts as JSON")


def run(args: argparse.Namespace) -> int:
    if not args.rate > 0:
        raise CliError(f"--rate must be > 0, got {args.rate}")
    if args.delay < 0 or args.linger < 0:
        raise CliError("--delay and --linger must be >= 0 seconds")
    if not args.bag.exists():
        raise InputError(args.bag, "no such bag (file or directory)")
    topics = None
    if args.topics:
        topics = [t if t.startswith("/") else f"/{t}" for t in args.topics]

    from gamma_loc.tooling.player import Player, log
    from gamma_loc.tooling.ros_context import ros_session
    from msg_adapters.bag import BagError

    passes = 0
    with ros_session("gamma_loc_play") as session:
        try:
            player = Player(session, args.bag, topics, rate=args.rate)
        except BagError as err:
            raise CliError(str(err)) from None
        except LookupError as err:
            raise InputError(args.bag, str(err)) from None
        try:
            if args.wait_for_subscribers:
                waiting = [t if t.startswith("/") else f"/{t}" for t in args.wait_for_subscribers]
                missing = player.wait_for_subscribers(waiting, args.wait_timeout)
                if missing and not session.stop.is_set():
                    log(f"no subscriber after {args.wait_timeout:g} s: {', '.join(missing)}")
            player.delay(args.delay)
            while player.play_once():
                passes += 1
                if not args.loop:
                    break
                log(f"loop {passes} done, starting over")
            if not session.stop.is_set():
                player.linger(args.linger)
        except BagError as err:
            raise CliError(str(err)) from None
        except LookupError as err:
            raise InputError(args.bag, str(err)) from None
        finally:
            player.close()
    total = sum(player.counts.values())
    looped = f" ({passes} full {'pass' if passes == 1 else 'passes'})" if args.loop else ""
    log(f"published {total} messages on {len(player.counts)} topics{looped}")
    if args.json:
        json.dump({"bag": str(args.bag), "passes": passes, "messages": player.counts}, sys.stdout)
        sys.stdout.write("\n")
    return 0
