"""Markdown tables of the nodes' topics, services and parameters, generated from the code.

This is the one module of ``gamma_loc.tooling`` and ``gamma_loc.cli`` that imports node modules
(to read their static tables); the rest know the nodes by name and talk to them over DDS.

Every node module declares ``PARAMETERS`` (``ParamSpec``) and ``TOPICS`` (``TopicSpec``)
statically; README.md carries the tables rendered here between markers, and a test checks that
they still agree with the code::

    <!-- BEGIN gamma_loc.tooling.docs:topics -->
    ...generated...
    <!-- END gamma_loc.tooling.docs:topics -->

Keys: ``topics``, ``services``, ``parameters:<node>`` for each node, and ``parameters`` (all
nodes, one sub-heading each). ``python -m gamma_loc.tooling.docs --update README.md`` rewrites
every marked section in place; ``--check README.md`` exits 1 if one is stale; without options it
prints all tables.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import re
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from gamma_loc.tooling.node_graph import NODES

MARKER = "gamma_loc.tooling.docs"


def node_module(node: str) -> Any:
    return importlib.import_module(f"gamma_loc.nodes.{node}")


def declared_parameters(node: str) -> dict[str, Any] | None:
    """name -> ParamSpec of a node module's static table; None if there is no such module."""
    if importlib.util.find_spec(f"gamma_loc.nodes.{node}") is None:
        return None
    return {spec.name: spec for spec in getattr(node_module(node), "PARAMETERS", [])}


def node_tables() -> dict[str, tuple[list[Any], list[Any]]]:
    """node -> (PARAMETERS, TOPICS) for every node module."""
    out = {}
    for node in NODES:
        module = node_module(node)
        out[node] = (list(getattr(module, "PARAMETERS", [])), list(getattr(module, "TOPICS", [])))
    return out


def published_depths() -> dict[str, int]:
    """topic -> history depth our nodes publish it with (from their TOPICS tables): DDS does not
    share a publisher's depth, so a recording cannot know it, and ``play`` would latch 1."""
    depths: dict[str, int] = {}
    for _params, topics in node_tables().values():
        for spec in topics:
            found = re.search(r"depth (\d+)", spec.qos) if spec.direction == "pub" else None
            if found:
                depths[spec.topic] = max(depths.get(spec.topic, 0), int(found.group(1)))
    return depths


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _table(header: Iterable[str], rows: Iterable[Iterable[object]]) -> str:
    header = list(header)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _value(value: object) -> str:
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, str):
        return f"`{value}`" if value else "`''`"
    if isinstance(value, list | tuple):
        return "`[" + ", ".join(_value(v).strip("`") for v in value) + "]`"
    return f"`{value!r}`"


def service_name(node: str, name: str) -> str:
    return f"/{node}/{name[2:]}" if name.startswith("~/") else name


def topics_table() -> str:
    """One row per topic: type, QoS (as published), publishers, subscribers, content."""
    topics: dict[str, dict[str, Any]] = {}
    for node, (_params, specs) in node_tables().items():
        for spec in specs:
            if spec.direction == "srv":
                continue
            entry = topics.setdefault(
                spec.topic, {"type": spec.type_name, "pub": [], "sub": [], "spec": None}
            )
            entry[spec.direction].append(node)
            # QoS and content as the publisher states them; a subscriber's if none publishes.
            if entry["spec"] is None or (
                spec.direction == "pub" and entry["spec"].direction != "pub"
            ):
                entry["spec"] = spec
    rows = []
    for topic in sorted(topics):
        e = topics[topic]
        rows.append(
            [
                f"`{topic}`",
                e["type"],
                e["spec"].qos,
                ", ".join(e["pub"]) or "(outside)",
                ", ".join(e["sub"]) or "-",
                e["spec"].description,
            ]
        )
    return _table(["topic", "type", "QoS", "published by", "subscribed by", "content"], rows)


def services_table() -> str:
    rows = []
    for node, (_params, specs) in node_tables().items():
        for spec in specs:
            if spec.direction == "srv":
                rows.append(
                    [f"`{service_name(node, spec.topic)}`", spec.type_name, spec.description]
                )
    return _table(["service", "type", "does"], rows)


def parameters_table(node: str) -> str:
    params, _topics = node_tables()[node]
    rows = [
        [
            f"`{p.name}`",
            p.type_name,
            _value(p.default),
            p.allowed(),
            "yes" if p.read_only else "",
            p.description,
        ]
        for p in params
    ]
    return _table(["parameter", "type", "default", "allowed", "read-only", "meaning"], rows)


def all_parameters() -> str:
    parts = [f"#### `{node}`\n\n{parameters_table(node)}" for node in NODES]
    return "\n\n".join(parts)


def sections() -> dict[str, str]:
    out = {"topics": topics_table(), "services": services_table(), "parameters": all_parameters()}
    out.update({f"parameters:{node}": parameters_table(node) for node in NODES})
    return out


_SECTION = re.compile(
    r"(<!-- BEGIN " + re.escape(MARKER) + r":(?P<key>[\w:]+) -->\n)(?P<body>.*?)"
    r"(\n?<!-- END " + re.escape(MARKER) + r":(?P=key) -->)",
    re.S,
)


def marked_sections(text: str) -> dict[str, str]:
    return {m["key"]: m["body"].strip("\n") for m in _SECTION.finditer(text)}


def update(text: str) -> str:
    generated = sections()

    def replace(m: re.Match) -> str:
        key = m["key"]
        if key not in generated:
            raise KeyError(f"unknown generated section {key!r} (known: {', '.join(generated)})")
        return f"{m.group(1)}{generated[key]}\n{m.group(4).lstrip(chr(10))}"

    return _SECTION.sub(replace, text)


def stale_sections(text: str) -> list[str]:
    generated = sections()
    return [k for k, body in marked_sections(text).items() if generated.get(k) != body]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gamma_loc.tooling.docs", description=__doc__)
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--update", type=Path, metavar="FILE", help="rewrite marked sections")
    group.add_argument("--check", type=Path, metavar="FILE", help="exit 1 if a section is stale")
    args = parser.parse_args(argv)
    if args.update is not None:
        text = args.update.read_text()
        new = update(text)
        if new != text:
            args.update.write_text(new)
        print(f"{args.update}: {len(marked_sections(new))} generated sections", file=sys.stderr)
        return 0
    if args.check is not None:
        stale = stale_sections(args.check.read_text())
        if stale:
            print(f"{args.check}: stale sections: {', '.join(stale)}", file=sys.stderr)
            return 1
        return 0
    for key, body in sections().items():
        if ":" not in key:
            print(f"<!-- BEGIN {MARKER}:{key} -->\n{body}\n<!-- END {MARKER}:{key} -->\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
