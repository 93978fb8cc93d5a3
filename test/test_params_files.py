"""Parameter files name only declared parameters, with exactly the declared types and ranges.

ROS is strict where YAML is loose: ``speed: 1`` for a double parameter makes rclpy refuse the
override at start-up (INTEGER is not DOUBLE), an array must hold one element type, and a name no
node declares is silently ignored -- a typo that leaves the default in force. The checker below
applies those rules to every ``config/*.yaml``, to the files ``gamma-loc up`` generates, and to
the static tables themselves (every parameter described, numbers with a range).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import pytest
import yaml

from gamma_loc.tooling import docs, node_graph

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
BUILTIN = {"use_sim_time": "bool"}  # declared by every rclpy node


def ros_type(value: Any) -> str:
    """The ROS parameter type rcl's YAML parser gives a value, or 'invalid: why'."""
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        if not value:
            return "invalid: empty list (rcl cannot type it)"
        kinds = {ros_type(v) for v in value}
        if len(kinds) != 1:
            return f"invalid: mixed element types {sorted(kinds)}"
        kind = kinds.pop()
        return f"{kind}_array" if not kind.endswith("_array") else "invalid: nested list"
    return f"invalid: {type(value).__name__}"


def check_params_file(path: Path) -> list[str]:
    """Problems in one ROS 2 params file (empty list: fine)."""
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        return [f"{path.name}: not YAML ({err})"]
    if not isinstance(data, dict) or not data:
        return [f"{path.name}: expected a mapping of node names"]
    problems = []
    for section, body in data.items():
        node = str(section).lstrip("/")
        wildcard = section == "/**"
        if not wildcard and node not in node_graph.NODES:
            problems.append(f"{path.name}: {section}: not a gamma_loc node ({node_graph.NODES})")
            continue
        if not isinstance(body, dict) or set(body) != {"ros__parameters"}:
            problems.append(f"{path.name}: {section}: expected only 'ros__parameters'")
            continue
        targets = node_graph.NODES if wildcard else (node,)
        for name, value in (body["ros__parameters"] or {}).items():
            for target in targets:
                problems += _check_value(path.name, target, name, value, wildcard)
    return problems


def _check_value(where: str, node: str, name: str, value: Any, wildcard: bool) -> list[str]:
    declared = docs.declared_parameters(node)
    assert declared is not None, f"gamma_loc.nodes.{node} is not built"
    got = ros_type(value)
    if name in BUILTIN:
        want = BUILTIN[name]
        return [] if got == want else [f"{where}: {node}.{name}: {got}, declared {want}"]
    spec = declared.get(name)
    if spec is None:
        return [] if wildcard else [f"{where}: {node}.{name}: not declared by {node}"]
    if got != spec.type_name:
        return [f"{where}: {node}.{name}: {got} ({value!r}), declared {spec.type_name}"]
    reason = spec.validate(value)
    return [f"{where}: {node}: {reason}"] if reason else []


PARAM_FILES = sorted(CONFIG.glob("*.yaml"))


def test_config_dir_has_parameter_files():
    assert PARAM_FILES, f"no parameter files in {CONFIG}"
    for node in node_graph.NODES:  # one per node: what the launch file and `up` load first
        assert (CONFIG / f"{node}.yaml").is_file(), f"config/{node}.yaml missing"
    # every node that has a file is a real node with a built module; the rest are presets
    # of several nodes for `gamma-loc up --params` (checked like any other file below)
    presets = {"gamma_loc", "multi_source", "two_host_link"}
    for f in PARAM_FILES:
        assert docs.declared_parameters(f.stem) is not None or f.stem in presets, f


@pytest.mark.parametrize("path", PARAM_FILES, ids=[p.name for p in PARAM_FILES])
def test_parameter_file_matches_declarations(path):
    assert check_params_file(path) == []


def test_checker_catches_the_mistakes_ros_would_punish(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "sim_robot:\n  ros__parameters:\n"
        "    speed: 1\n"  # integer for a double: rclpy refuses it at start-up
        "    start: [1.0, 1, 1.0]\n"  # mixed array
        "    sped: 0.5\n"  # typo: silently ignored by ROS
        "    rate: 5000.0\n"  # outside the declared range
        "not_a_node:\n  ros__parameters: {}\n"
    )
    problems = "\n".join(check_params_file(bad))
    for needle in (
        "speed: integer",
        "start: invalid: mixed",
        "sped: not declared",
        "rate",
        "not_a_node",
    ):
        assert needle in problems, problems


def test_every_parameter_is_described_with_a_range_and_a_valid_default():
    for node in node_graph.NODES:
        declared = docs.declared_parameters(node)
        assert declared, f"{node} declares no parameters"
        for spec in declared.values():
            assert spec.description.strip(), f"{node}.{spec.name}: no description"
            if spec.type_name in ("integer", "double", "integer_array", "double_array"):
                assert spec.range is not None, f"{node}.{spec.name}: number without a range"
            default = list(spec.default) if isinstance(spec.default, tuple) else spec.default
            assert ros_type(default) == spec.type_name or spec.type_name.endswith("_array")
            assert spec.validate(default) is None, f"{node}.{spec.name}: default invalid"


@pytest.mark.parametrize(
    "scenario", sorted((CONFIG / "scenarios").glob("*.yaml")), ids=lambda p: p.name
)
def test_files_generated_by_up_sim_are_valid(tmp_path, scenario):
    """What ``gamma-loc up --sim --scenario F`` hands the nodes passes the same checks."""
    from gamma_loc.cli import up

    parser = argparse.ArgumentParser()
    up.add_arguments(parser)
    args = parser.parse_args(["--sim", "--scenario", str(scenario), "--fresh"])
    specs = up.plan(args, tmp_path)
    names = [s.name for s in specs]
    assert names == ["sim_camera", *node_graph.NODES[:4], "sim_robot"]
    generated = sorted(tmp_path.glob("*.yaml"))
    assert [g.name for g in generated] == ["mode_params.yaml", "scenario_params.yaml"]
    for g in generated:
        assert check_params_file(g) == [], g.read_text()
    # the sim world's bounds reach mapper and planner; the robot starts where the scenario says
    from gamma_loc.sim.scenario import load_scenario

    sc = load_scenario(scenario)
    values = yaml.safe_load((tmp_path / "scenario_params.yaml").read_text())
    bounds = [float(v) for v in sc.bounds.ravel()]
    assert values["radiation_mapper"]["ros__parameters"]["bounds"] == bounds
    assert values["fim_planner"]["ros__parameters"]["bounds"] == bounds
    if sc.robot is not None:
        start = [float(v) for v in sc.robot.start[:3]]
        assert values["sim_robot"]["ros__parameters"]["start"] == start
    driver = yaml.safe_load((tmp_path / "mode_params.yaml").read_text())["camera_driver"]
    camera = next(s for s in specs if s.name == "sim_camera").argv
    assert str(driver["ros__parameters"]["port"]) == camera[camera.index("--tcp") + 1]
