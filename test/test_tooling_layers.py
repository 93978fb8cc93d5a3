"""The tools and the command know the nodes by name only: no module of ``gamma_loc.cli`` or
``gamma_loc.tooling`` imports ``gamma_loc.nodes`` (statically or through importlib), except
``gamma_loc.tooling.docs``, which reads the nodes' static tables to generate docs. Since the
tools therefore cannot filter what they write by the node tables at run time, the parameters
they write are checked against those tables here."""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

import yaml

from gamma_loc.tooling import docs, node_graph

ROOT = Path(__file__).resolve().parents[1]
ALLOWED = {ROOT / "gamma_loc" / "tooling" / "docs.py"}


def _module_of(path: Path) -> str:
    return ".".join(path.relative_to(ROOT).with_suffix("").parts)


def _dynamic_name(n: ast.AST) -> str:
    """The module name a string or f-string spells ('gamma_loc.nodes.{}' for
    f'{PACKAGE}.nodes.{node}'), or ''."""
    if isinstance(n, ast.Constant) and isinstance(n.value, str):
        return n.value
    if isinstance(n, ast.JoinedStr):
        text = "".join(v.value if isinstance(v, ast.Constant) else "{}" for v in n.values)
        return "gamma_loc" + text[2:] if text.startswith("{}.nodes") else text
    return ""


def node_imports(source: str, module: str) -> list[str]:
    """What in ``source`` (the text of ``module``) imports gamma_loc.nodes, one line each:
    import statements (relative ones resolved), and module names spelled as strings or
    f-strings (what importlib would import)."""
    found = []
    package = module.rsplit(".", 1)[0]
    tree = ast.parse(source)
    docstrings = {
        id(n.value)
        for n in ast.walk(tree)
        if isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)
    }
    for n in ast.walk(tree):
        names: list[str] = []
        if isinstance(n, ast.Import):
            names = [a.name for a in n.names]
        elif isinstance(n, ast.ImportFrom):
            base = n.module or ""
            if n.level:  # relative: resolve against the importing module's package
                parts = package.split(".")
                parts = parts[: len(parts) - (n.level - 1)]
                base = ".".join([*parts, base] if base else parts)
            names = [base] + [f"{base}.{a.name}" for a in n.names]
        elif isinstance(n, ast.Constant | ast.JoinedStr) and id(n) not in docstrings:
            names = [_dynamic_name(n)]
        for name in names:
            if name == "gamma_loc.nodes" or name.startswith("gamma_loc.nodes."):
                found.append(f"line {n.lineno}: {name}")
                break
    return found


def test_cli_and_tooling_import_no_node_module():
    problems = []
    files = sorted((ROOT / "gamma_loc" / "cli").rglob("*.py"))
    files += sorted((ROOT / "gamma_loc" / "tooling").rglob("*.py"))
    assert len(files) > 20, files
    for path in files:
        if path in ALLOWED:
            continue
        for hit in node_imports(path.read_text(), _module_of(path)):
            problems.append(f"{path.relative_to(ROOT)}: {hit}")
    assert problems == [], "\n".join(problems)


def test_the_check_sees_every_way_of_importing_a_node_module():
    module = "gamma_loc.cli.demo"
    for source in (
        "import gamma_loc.nodes.fim_planner",
        "from gamma_loc.nodes.common import latched_qos",
        "from gamma_loc import nodes",
        "from ..nodes import sim_robot",
        "def f():\n    from gamma_loc.nodes import common\n",
        "import importlib\nimportlib.import_module('gamma_loc.nodes.sim_robot')",
        "import importlib\nimportlib.import_module(f'{PACKAGE}.nodes.{node}')",
        "import importlib.util\nimportlib.util.find_spec(f'gamma_loc.nodes.{n}')",
        "name = f'{PACKAGE}.nodes.{node}'\nimportlib.import_module(name)",
    ):
        assert node_imports(source, module), source
    for source in (
        "from gamma_loc.tooling import node_graph",
        "from msg_adapters.qos import latched_qos",
        "NODES = ('camera_driver', 'mlem_imager')",
        "import importlib\nimportlib.import_module(f'{pkg}.msg')",
    ):
        assert node_imports(source, module) == [], source
    # the docs generator does import them (it is the one exception)
    docs_py = ROOT / "gamma_loc" / "tooling" / "docs.py"
    assert node_imports(docs_py.read_text(), "gamma_loc.tooling.docs")


def _undeclared(per_node: dict) -> list[str]:
    problems = []
    for node, params in per_node.items():
        declared = docs.declared_parameters(node)
        assert declared is not None, node
        problems += [f"{node}.{k}" for k in params if k not in declared and k != "use_sim_time"]
    return problems


def test_what_the_tools_write_is_declared_by_its_node(tmp_path):
    for scenario in sorted((ROOT / "config" / "scenarios").glob("*.yaml")):
        from gamma_loc.sim.scenario import load_scenario

        per_node = node_graph.scenario_parameters(load_scenario(scenario))
        assert _undeclared(per_node) == [], scenario.name
    # the demo's params.yaml (scenario, start, Q0, the scenario's extra.demo block, transport)
    from gamma_loc.cli import demo

    parser = argparse.ArgumentParser()
    demo.add_arguments(parser)
    args = parser.parse_args(["--scenario", "demo_short", "--out", str(tmp_path)])
    demo.process_specs(demo.plan_setup(args), tmp_path, 0)
    written = yaml.safe_load((tmp_path / "params.yaml").read_text())
    per_node = {n: body["ros__parameters"] for n, body in written.items()}
    assert set(per_node) == set(demo.NODES)
    assert _undeclared(per_node) == []


def test_shipped_imager_file_lists_every_parameter_with_its_default():
    """The demo reads the imager's dwell limits from config/mlem_imager.yaml."""
    shipped = node_graph.shipped_parameters("mlem_imager")
    declared = docs.declared_parameters("mlem_imager")
    assert set(shipped) == set(declared)
    for name, spec in declared.items():
        default = list(spec.default) if isinstance(spec.default, tuple) else spec.default
        assert shipped[name] == default, name
