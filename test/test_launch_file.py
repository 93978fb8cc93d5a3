"""launch/gamma_loc.launch.py: checked statically everywhere, run where ``launch`` exists.

pip installs (this venv) have no ``launch``/``launch_ros``, so the static checks read the file's
syntax tree: declared arguments, every argument it reads, the nodes it starts, the parameters it
sets and the ``gamma-loc sim-camera`` command line -- each against the code it must agree with.
Where ``launch`` and ``launch_ros`` are importable (apt Jazzy), the launch description is also
built and its graph expanded for the default and the simulated set-up.
"""

from __future__ import annotations

import argparse
import ast
import importlib.util
from pathlib import Path

from gamma_loc.nodes.camera_driver import TRANSPORTS
from gamma_loc.tooling import docs, node_graph

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / "launch" / "gamma_loc.launch.py"


def _installed(module: str) -> bool:
    """A real package, not this repo's launch/ directory seen as a namespace package."""
    spec = importlib.util.find_spec(module)
    return spec is not None and spec.origin is not None


LAUNCH_IMPORTABLE = all(_installed(m) for m in ("launch", "launch_ros", "ament_index_python"))
REQUIRED_ARGUMENTS = {
    "transport", "host", "port", "control_port", "udp_port", "serial_device", "file",
    "sim", "scenario", "params_file", "use_sim_time", "rviz",
}  # fmt: skip


def _tree() -> ast.Module:
    return ast.parse(LAUNCH_FILE.read_text(), filename=str(LAUNCH_FILE))


def _literal(tree: ast.Module, name: str):
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == name for t in node.targets
        ):
            return ast.literal_eval(node.value)
    raise AssertionError(f"{name} is not a module-level literal in {LAUNCH_FILE.name}")


def _calls(tree: ast.AST, func_name: str) -> list[ast.Call]:
    def name_of(f: ast.expr) -> str | None:
        if isinstance(f, ast.Name):
            return f.id
        if isinstance(f, ast.Attribute):
            return f.attr
        return None

    return [n for n in ast.walk(tree) if isinstance(n, ast.Call) and name_of(n.func) == func_name]


def _setup_console_scripts() -> set[str]:
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "NODES":
            return set(ast.literal_eval(node.value))
    raise AssertionError("setup.py has no NODES table")


def test_static_syntax_arguments_nodes_and_parameters():
    compile(LAUNCH_FILE.read_text(), str(LAUNCH_FILE), "exec")  # syntax
    tree = _tree()
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in functions

    arguments = _literal(tree, "ARGUMENTS")
    names = [a[0] for a in arguments]
    assert len(names) == len(set(names)), "an argument is declared twice"
    assert set(names) >= REQUIRED_ARGUMENTS, REQUIRED_ARGUMENTS - set(names)
    for name, default, description in arguments:
        assert isinstance(default, str) and description.strip(), name
    # every argument the file reads is declared
    read = {
        c.args[1].value
        for f in ("_arg", "_flag")
        for c in _calls(tree, f)
        if len(c.args) == 2 and isinstance(c.args[1], ast.Constant)
    }
    assert read, "the launch file reads no arguments?"
    assert read <= set(names), read - set(names)
    assert set(names) <= read, f"declared but never used: {set(names) - read}"

    # the nodes it starts are this package's console scripts, the same set `gamma-loc up` knows
    nodes = _literal(tree, "CORE_NODES") + _literal(tree, "SIM_NODES")
    assert set(nodes) == set(node_graph.NODES)
    assert set(nodes) <= _setup_console_scripts()
    executables = {
        kw.value.id if isinstance(kw.value, ast.Name) else kw.value.value
        for c in _calls(tree, "Node")
        for kw in c.keywords
        if kw.arg == "executable"
    }
    assert executables == {"node", "rviz2"}  # the loop variable over the node tables, and rviz

    # camera_driver parameters it sets are declared; transports are the driver's
    declared = docs.declared_parameters("camera_driver")
    for call in _calls(tree, "update"):
        for kw in call.keywords:
            assert kw.arg in declared, f"camera_driver has no parameter {kw.arg!r}"
    compared = {
        c.comparators[0].value
        for c in ast.walk(tree)
        if isinstance(c, ast.Compare)
        and isinstance(c.left, ast.Name)
        and c.left.id == "transport"
        and isinstance(c.comparators[0], ast.Constant)
    }
    assert compared == set(TRANSPORTS), compared
    # the node_graph helpers it calls exist
    for attr in {
        n.attr
        for n in ast.walk(tree)
        if isinstance(n, ast.Attribute)
        and isinstance(n.value, ast.Name)
        and n.value.id == "node_graph"
    }:
        assert hasattr(node_graph, attr), f"node_graph.{attr} does not exist"
    # shipped files it refers to exist (setup.py installs config/ and launch/ into share/)
    assert (ROOT / "config" / "scenarios" / _literal(tree, "DEFAULT_SCENARIO")).is_file()
    assert "gamma_loc.rviz" in LAUNCH_FILE.read_text()
    assert (ROOT / "config" / "gamma_loc.rviz").is_file()


def test_static_sim_camera_command_is_accepted_by_the_cli():
    """The ExecuteProcess command line parses with ``gamma-loc sim-camera``'s own parser."""
    from gamma_loc.cli import sim_camera

    tree = _tree()
    (call,) = _calls(tree, "ExecuteProcess")
    cmd = next(kw.value for kw in call.keywords if kw.arg == "cmd")
    argv = []
    for element in cmd.elts[1:]:  # [0] is the executable path
        if isinstance(element, ast.Constant):
            argv.append(element.value)
        else:  # an argument value: a plausible one of the right kind
            argv.append({"scenario": "s.yaml", "seed": "3"}.get(_read_name(element), "11503"))
    assert argv[0] == "sim-camera"
    parser = argparse.ArgumentParser()
    sim_camera.add_arguments(parser)
    args = parser.parse_args(argv[1:])
    assert args.tcp == 11503 and args.scenario == "s.yaml" and args.seed == 3


def _read_name(expr: ast.expr) -> str:
    if isinstance(expr, ast.Name):
        return expr.id
    if isinstance(expr, ast.Call) and len(expr.args) == 2:
        return expr.args[1].value
    return ""


def test_full_launch_description_where_launch_is_installed(record_property):
    """The one conditional: the full run needs apt's launch/launch_ros (not pip-installable).

    The static checks run here too, unconditionally, so this test never passes vacuously.
    """
    test_static_syntax_arguments_nodes_and_parameters()
    test_static_sim_camera_command_is_accepted_by_the_cli()
    record_property("launch_full_run", LAUNCH_IMPORTABLE)
    if not LAUNCH_IMPORTABLE:
        print("launch/launch_ros not importable (pip install): static checks only")
        return
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.utilities import perform_substitutions
    from launch_ros.actions import Node

    from launch import LaunchContext

    spec = importlib.util.spec_from_file_location("gamma_loc_launch", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    declared = [e for e in description.entities if isinstance(e, DeclareLaunchArgument)]
    assert {d.name for d in declared} == {a[0] for a in module.ARGUMENTS}
    (graph,) = [e for e in description.entities if isinstance(e, OpaqueFunction)]
    for overrides, expected in (
        ({}, set(module.CORE_NODES)),
        ({"sim": "true"}, set(module.CORE_NODES) | set(module.SIM_NODES)),
        ({"planner": "false", "transport": "udp"}, set(module.CORE_NODES) - {"fim_planner"}),
    ):
        context = LaunchContext()
        for d in declared:
            context.launch_configurations[d.name] = perform_substitutions(context, d.default_value)
        context.launch_configurations.update(overrides)
        actions = graph.execute(context)
        nodes = {
            perform_substitutions(context, a.node_executable)
            for a in actions
            if isinstance(a, Node)
        }
        assert nodes - {"rviz2"} == expected
