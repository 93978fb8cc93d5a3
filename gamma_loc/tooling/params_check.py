"""Check parameter files and per-node settings against the nodes' declared parameters.

The one source of truth is each node module's static ``PARAMETERS`` table (``ParamSpec``: type,
range, choices, length, custom check) -- the same table the node declares its descriptors from
and validates every set against. Checking here, before any process starts, turns a typo
(``min_cone: 100``, a section ``mlem_imagr:``) into one line naming the file, the key and the
closest valid name, instead of a run that silently goes on with the defaults.

Used by ``gamma-loc up --params``, the scenario's ``extra.demo.nodes`` sections (``up --sim``,
``demo``) and the launch file's ``params_file``.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from gamma_loc.errors import InputError

# Parameters rclpy declares on every node itself.
BUILTIN_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
WILDCARDS = frozenset({"/**", "**"})


def _closest(name: str, valid: Iterable[str]) -> str:
    match = difflib.get_close_matches(name, sorted(valid), n=1, cutoff=0.5)
    return f" (did you mean {match[0]}?)" if match else ""


def declared(nodes: Iterable[str]) -> dict[str, dict[str, Any]]:
    """node -> {parameter name -> ParamSpec} from the node modules' tables."""
    from gamma_loc.tooling.docs import declared_parameters

    out = {}
    for node in nodes:
        specs = declared_parameters(node)
        if specs is not None:
            out[node] = specs
    return out


def check_node_values(
    where: object,
    node: str,
    values: Mapping[str, Any],
    specs: Mapping[str, dict[str, Any]],
    prefix: str = "",
) -> None:
    """Raise InputError(where, 'prefix.node.param: reason') for the first bad entry."""
    key = f"{prefix}{node}"
    if node not in specs:
        raise InputError(where, f"{key}: not a gamma_loc node{_closest(node, specs)}")
    if not isinstance(values, Mapping):
        raise InputError(where, f"{key}: expected a mapping of parameter: value")
    table = specs[node]
    for name, value in values.items():
        _check_one(where, f"{key}.{name}", str(name), value, [table])


def _check_one(
    where: object, key: str, name: str, value: Any, tables: list[Mapping[str, Any]]
) -> None:
    if name in BUILTIN_PARAMETERS:
        if name == "use_sim_time" and not isinstance(value, bool):
            raise InputError(where, f"{key}: expected bool, got {value!r}")
        return
    owners = [t[name] for t in tables if name in t]
    if not owners:
        valid = {n for t in tables for n in t} | BUILTIN_PARAMETERS
        raise InputError(where, f"{key}: unknown parameter{_closest(name, valid)}")
    for spec in owners:
        reason = spec.validate(value)
        if reason:
            raise InputError(where, f"{key.rsplit('.', 1)[0]}.{reason}")


def check_params_data(where: object, data: Any, nodes: Iterable[str]) -> None:
    """A parsed ROS 2 params file: ``<node or /**>: {ros__parameters: {...}}`` sections."""
    specs = declared(nodes)
    if not isinstance(data, Mapping) or not data:
        raise InputError(
            where, "not a ROS 2 params file: expected '<node>: {ros__parameters: {...}}' sections"
        )
    for section, body in data.items():
        node = str(section)
        if not isinstance(body, Mapping) or not isinstance(body.get("ros__parameters"), Mapping):
            raise InputError(where, f"{node}: expected a 'ros__parameters:' mapping")
        extra = [k for k in body if k != "ros__parameters"]
        if extra:
            raise InputError(where, f"{node}.{extra[0]}: expected only 'ros__parameters'")
        params = body["ros__parameters"]
        if node in WILDCARDS:
            for name, value in params.items():
                _check_one(where, f"{node}.{name}", str(name), value, list(specs.values()))
            continue
        bare = node.lstrip("/")
        if bare not in specs:
            raise InputError(where, f"{node}: not a gamma_loc node{_closest(bare, specs)}")
        for name, value in params.items():
            _check_one(where, f"{node}.{name}", str(name), value, [specs[bare]])


def load_params_file(path: Path) -> Any:
    """The YAML of a params file; InputError naming the file and line for unreadable ones."""
    import yaml

    try:
        return yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise InputError(path, "not a text (YAML) file") from None
    except OSError as err:
        raise InputError(path, f"cannot read: {err.strerror or err}") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise InputError(path, f"invalid YAML{line}: {problem}") from None


def check_params_file(path: Path, nodes: Iterable[str] | None = None) -> None:
    """Raise InputError (one line: file, key, closest valid name) for a bad params file."""
    from gamma_loc.tooling.node_graph import NODES

    check_params_data(path, load_params_file(path), NODES if nodes is None else nodes)


def main(argv: list[str] | None = None) -> int:
    """``python -m gamma_loc.tooling.params_check FILE...``: exit 2 with the reason, else 0."""
    import sys

    for arg in sys.argv[1:] if argv is None else argv:
        try:
            check_params_file(Path(arg))
        except InputError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
