"""``gamma-loc param list|get|set NODE [NAME [VALUE]]``: a running node's parameters.

    gamma-loc param list /mlem_imager                # names, types, allowed values
    gamma-loc param get /mlem_imager min_cones
    gamma-loc param set /mlem_imager min_cones 300   # VALUE is YAML: 300, 0.5, true, [1, 2]

``set`` goes through the node's own checks (range, type, read-only) and prints its reason when
it refuses (exit 1).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from gamma_loc.cli.errors import CliError

HELP = "list / get / set a running node's parameters"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("verb", choices=("list", "get", "set"))
    parser.add_argument("node", help="node name, e.g. /mlem_imager")
    parser.add_argument("name", nargs="?", help="parameter (get, set)")
    parser.add_argument("value", nargs="?", help="set: the new value, as YAML")
    parser.add_argument("--timeout", type=float, default=10.0, metavar="S", help="default 10 s")
    parser.add_argument("--json", action="store_true", help="JSON output")


def _check_usage(args: argparse.Namespace) -> None:
    if not args.timeout > 0:
        raise CliError(f"--timeout must be > 0 seconds, got {args.timeout}")
    if args.verb in ("get", "set") and not args.name:
        raise CliError(f"param {args.verb} needs a parameter NAME")
    if args.verb == "set" and args.value is None:
        raise CliError("param set needs a VALUE (YAML: 300, 0.5, true, [1.0, 2.0], text)")
    if args.verb == "list" and args.name:
        raise CliError("param list takes only NODE")


def _value(text: str) -> Any:
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text  # a plain string


def run(args: argparse.Namespace) -> int:
    _check_usage(args)
    node = args.node if args.node.startswith("/") else f"/{args.node}"
    from gamma_loc.tooling.ros_context import ros_session

    with ros_session("gamma_loc_param") as session:
        if args.verb == "list":
            return _list(session, node, args)
        current = _get(session, node, [args.name], args.timeout)
        if args.verb == "get":
            value = current[args.name]
            print(json.dumps(value) if args.json else _show(value))
            return 0
        return _set(session, node, args.name, _value(args.value), current[args.name], args)


def _show(value: Any) -> str:
    from gamma_loc.tooling import msgdict

    return msgdict.plain_to_text(value)


def _get(session, node: str, names: list[str], timeout: float) -> dict[str, Any]:
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    from gamma_loc.tooling import ros_calls

    request = GetParameters.Request(names=names)
    response = ros_calls.call(
        session, GetParameters, f"{node}/get_parameters", request, timeout, "node"
    )
    values = list(response.values)
    unset = [v.type == ParameterType.PARAMETER_NOT_SET for v in values]
    if len(values) != len(names) or any(unset):  # rclpy answers nothing for an unknown name
        known = _names(session, node, timeout)
        name = next(n for n in names if n not in known)
        raise CliError(f"{node}: no parameter {name!r}{ros_calls.close_names(name, known)}")
    return {n: _plain(parameter_value_to_python(v)) for n, v in zip(names, values, strict=True)}


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, list | tuple) or hasattr(value, "tolist") else value


def _names(session, node: str, timeout: float) -> list[str]:
    from rcl_interfaces.srv import ListParameters

    from gamma_loc.tooling import ros_calls

    response = ros_calls.call(
        session,
        ListParameters,
        f"{node}/list_parameters",
        ListParameters.Request(),
        timeout,
        "node",
    )
    return sorted(response.result.names)


def _list(session, node: str, args: argparse.Namespace) -> int:
    from rcl_interfaces.srv import DescribeParameters

    from gamma_loc.tooling import ros_calls

    names = _names(session, node, args.timeout)
    described = ros_calls.call(
        session,
        DescribeParameters,
        f"{node}/describe_parameters",
        DescribeParameters.Request(names=names),
        args.timeout,
        "node",
    )
    values = _get(session, node, names, args.timeout) if names else {}
    rows = []
    for d in described.descriptors:
        rows.append(
            {
                "name": d.name,
                "value": values.get(d.name),
                "read_only": d.read_only,
                "description": d.description,
            }
        )
    if args.json:
        print(json.dumps(rows))
        return 0
    for row in rows:
        ro = " (read-only)" if row["read_only"] else ""
        print(f"  {row['name']}: {json.dumps(row['value'])}{ro}")
    return 0


def _set(session, node: str, name: str, value: Any, current: Any, args) -> int:
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    from gamma_loc.tooling import ros_calls

    if isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)  # "300" for a double parameter means 300.0
    floats = isinstance(current, list) and current and isinstance(current[0], float)
    if floats and isinstance(value, list):
        value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    try:
        msg = Parameter(name, value=value).to_parameter_msg()
    except (TypeError, ValueError) as err:
        raise CliError(f"{name}: {value!r} is no parameter value ({err})") from None
    response = ros_calls.call(
        session,
        SetParameters,
        f"{node}/set_parameters",
        SetParameters.Request(parameters=[msg]),
        args.timeout,
        "node",
    )
    result = response.results[0]
    if not result.successful:
        raise CliError(f"{node} refused {name}={value!r}: {result.reason}", code=1)
    print(f"{node}: {name} = {json.dumps(value)}")
    return 0
