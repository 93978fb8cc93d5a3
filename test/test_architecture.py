"""The shape of the package (docs/architecture.md): layers, no cycles, small functions, thin nodes.

The layer and "no ROS in the core" contracts live in ``.importlinter`` and are checked by the
real tool; the size rules are the architecture issue's: no function over 120 lines anywhere, and
in ``gamma_loc/nodes`` one module-level Node class per module, files of at most 300 lines and
functions of at most 80.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import grimp

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted((ROOT / "gamma_loc").rglob("*.py")) + sorted(
    (ROOT / "msg_adapters").rglob("*.py")
)
NODE_DIR = ROOT / "gamma_loc" / "nodes"
NODE_MODULES = ["camera_driver", "mlem_imager", "radiation_mapper", "fim_planner", "sim_robot"]


def _functions(path: Path):
    for n in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef):
            yield n, n.end_lineno - n.lineno + 1


def test_import_contracts_hold():
    linter = Path(sys.executable).parent / "lint-imports"
    res = subprocess.run(
        [str(linter), "--no-cache", "--config", str(ROOT / ".importlinter")],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stdout[-6000:] + res.stderr[-2000:]
    assert " 0 broken" in res.stdout, res.stdout[-2000:]


def _strongly_connected(adj: dict[str, list[str]]) -> list[list[str]]:
    """Tarjan's components of more than one node (iterative: the graph has ~200 modules)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    for root in adj:
        if root in index:
            continue
        work = [(root, iter(adj[root]))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        x = stack.pop()
                        on_stack.discard(x)
                        comp.append(x)
                        if x == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
            elif w not in index:
                index[w] = low[w] = len(index)
                stack.append(w)
                on_stack.add(w)
                work.append((w, iter(adj[w])))
            elif w in on_stack:
                low[v] = min(low[v], index[w])
    return out


def _module_graph() -> dict[str, list[str]]:
    graph = grimp.build_graph("gamma_loc", "msg_adapters")
    mods = set(graph.modules)
    return {m: sorted(graph.find_modules_directly_imported_by(m) & mods) for m in sorted(mods)}


def test_no_module_import_cycles():
    cycles = _strongly_connected(_module_graph())
    assert not cycles, f"module import cycles: {cycles}"


def test_no_import_cycles_between_packages():
    def top(m: str) -> str:
        return ".".join(m.split(".")[:2]) if m.startswith("gamma_loc.") else m.split(".")[0]

    edges: dict[str, set[str]] = defaultdict(set)
    for importer, imported in _module_graph().items():
        for m in imported:
            if top(importer) != top(m):
                edges[top(importer)].add(top(m))
    adj = {k: sorted(v) for k, v in edges.items()}
    for targets in list(adj.values()):
        for t in targets:
            adj.setdefault(t, [])
    cycles = _strongly_connected(adj)
    assert not cycles, f"package import cycles: {cycles}"


def test_no_function_over_120_lines():
    long = [
        f"{p.relative_to(ROOT)}:{f.lineno} {f.name} ({n} lines)"
        for p in SOURCES
        for f, n in _functions(p)
        if n > 120
    ]
    assert not long, "functions over 120 lines:\n" + "\n".join(long)


def test_nodes_are_thin():
    problems = []
    for path in sorted(NODE_DIR.glob("*.py")):
        lines = len(path.read_text().splitlines())
        if lines > 300:
            problems.append(f"{path.name}: {lines} lines (> 300)")
        problems += [
            f"{path.name}:{f.lineno} {f.name} ({n} lines > 80)"
            for f, n in _functions(path)
            if n > 80
        ]
    assert not problems, "\n".join(problems)


def test_one_module_level_node_class_per_node_module():
    for name in NODE_MODULES:
        tree = ast.parse((NODE_DIR / f"{name}.py").read_text())
        top = [
            n.name
            for n in tree.body
            if isinstance(n, ast.ClassDef)
            and any(getattr(b, "id", getattr(b, "attr", "")) == "Node" for b in n.bases)
        ]
        nested = [
            n.name
            for f in tree.body
            if isinstance(f, ast.FunctionDef)
            for n in ast.walk(f)
            if isinstance(n, ast.ClassDef)
        ]
        mains = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "main"]
        assert len(top) == 1, f"{name}: module-level Node classes {top}"
        assert not nested, f"{name}: classes defined inside functions {nested}"
        assert mains, f"{name}: no main()"
    extra = {p.stem for p in NODE_DIR.glob("*.py")} - set(NODE_MODULES) - {"__init__", "common"}
    assert not extra, f"node modules that are not nodes: {sorted(extra)}"
