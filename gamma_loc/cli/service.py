"""``gamma-loc service call NAME`` / ``service list``: call our Trigger services.

    gamma-loc service call /radiation_mapper/save     # write the map snapshot now
    gamma-loc service call /radiation_mapper/reset    # forget every dwell
    gamma-loc service call /fim_planner/reset         # start a new mission

Prints the response (``success``, ``message``) as YAML; exits 1 if ``success`` is false.
"""

from __future__ import annotations

import argparse
import json
import sys

from gamma_loc.cli.errors import CliError

HELP = "call a node's Trigger service (save, reset, ...)"
TRIGGER = "std_srvs/srv/Trigger"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("verb", choices=("call", "list"), help="call NAME, or list services")
    parser.add_argument("name", nargs="?", help="service, e.g. /radiation_mapper/save")
    parser.add_argument("--timeout", type=float, default=10.0, metavar="S", help="default 10 s")
    parser.add_argument("--json", action="store_true", help="print the response as JSON")


def run(args: argparse.Namespace) -> int:
    if not args.timeout > 0:
        raise CliError(f"--timeout must be > 0 seconds, got {args.timeout}")
    if args.verb == "call" and not args.name:
        raise CliError("service call needs a service NAME, e.g. /radiation_mapper/save")
    from gamma_loc.tooling import graph, ros_calls
    from gamma_loc.tooling.ros_context import ros_session

    with ros_session("gamma_loc_service") as session:
        if args.verb == "list":
            graph.wait_for_discovery(session, min_wait=2.0, max_wait=args.timeout)
            for name, types in sorted(ros_calls.service_names(session).items()):
                if not name.endswith(("_parameters", "_parameter_types", "type_description")):
                    print(f"{name}  {', '.join(types)}")
            return 0
        name = args.name if args.name.startswith("/") else f"/{args.name}"
        return _call_trigger(session, name, args)


def _call_trigger(session, name: str, args: argparse.Namespace) -> int:
    from std_srvs.srv import Trigger

    from gamma_loc.tooling import msgdict, ros_calls

    types = ros_calls.service_names(session).get(name)
    if types and TRIGGER not in types:
        raise CliError(f"{name} is a {', '.join(types)}: only {TRIGGER} services can be called")
    response = ros_calls.call(session, Trigger, name, Trigger.Request(), args.timeout, "service")
    plain = msgdict.to_plain(response)
    print(json.dumps(plain) if args.json else msgdict.plain_to_text(plain))
    sys.stdout.flush()
    return 0 if response.success else 1
