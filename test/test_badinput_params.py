"""Bad parameters, at start-up and at run time, for every node (real processes over DDS).

The cases are generated from each node's ``PARAMETERS`` (``gamma_loc.nodes.common.ParamSpec``),
so a parameter added later is covered without touching this file:

- start-up: an out-of-range value and a wrong-typed value on the command line make the node
  exit with code 2 and one ``error:`` line naming the parameter and its allowed range;
- run time: for every writable parameter, ``set_parameters`` with an out-of-range value, a
  non-finite value, a wrong-typed value and (for choices) an unknown choice is refused with a
  reason naming the parameter and its allowed range or choices, and the value stays as it was;
  a read-only parameter is refused as such.
"""

from __future__ import annotations

import math
import re
import subprocess
import time
from dataclasses import dataclass

import pytest
from helpers.faults_ros import free_port
from ros_harness import ConsoleProcess, spin_until

from gamma_loc.nodes import (
    camera_driver,
    fim_planner,
    mlem_imager,
    radiation_mapper,
    sim_robot,
)
from gamma_loc.nodes.common import ParamSpec

pytestmark = pytest.mark.ros

NODES = {
    "camera_driver": camera_driver,
    "mlem_imager": mlem_imager,
    "radiation_mapper": radiation_mapper,
    "fim_planner": fim_planner,
    "sim_robot": sim_robot,
}
NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def safe_overrides(node: str, tmp_path, but: str = "") -> list[str]:
    """What each node needs to start quietly in a test (no real camera, files in tmp); none
    for the parameter of ``but`` (rcl keeps the first of two overrides of one name)."""
    skip = but.split(":=")[0] + ":=" if but else None
    overrides = {
        "camera_driver": [f"port:={free_port()}", "control_port:=0"],
        "mlem_imager": [],
        "radiation_mapper": [
            f"snapshot_path:={tmp_path / 'map.npz'}",
            "bounds:=[0.0, 0.0, 0.0, 4.0, 4.0, 2.0]",
        ],
        "fim_planner": [f"state_file:={tmp_path / 'planner.json'}"],
        "sim_robot": [],
    }[node]
    return [o for o in overrides if skip is None or not o.startswith(skip)]


def start(node: str, overrides: list[str]) -> ConsoleProcess:
    args = ["--ros-args"]
    for o in overrides:
        args += ["-p", o]
    return ConsoleProcess(node, args)


def numbers_in(text: str) -> list[float]:
    return [float(x) for x in NUMBER.findall(text)]


def names_range(reason: str, spec: ParamSpec) -> bool:
    """The reason names the parameter and shows both ends of its range (any number format)."""
    if spec.name not in reason:
        return False
    if spec.range is None:
        return True
    got = numbers_in(reason)
    return all(any(math.isclose(g, float(end), rel_tol=1e-6) for g in got) for end in spec.range)


def names_choices(reason: str, spec: ParamSpec) -> bool:
    return spec.name in reason and all(c in reason for c in spec.choices or ())


def out_of_range(spec: ParamSpec):
    hi = float(spec.range[1])
    bad = hi + max(1.0, abs(hi))
    if spec.type_name.startswith("integer"):
        bad = int(math.floor(hi)) + max(1, int(abs(hi)))
    if spec.type_name.endswith("_array"):
        n = spec.length or max(1, len(spec.default))
        return [bad] * n
    return bad


def wrong_type(spec: ParamSpec):
    t = spec.type_name
    if t in ("double", "integer"):
        return "not-a-number"
    if t == "bool":
        return "yes"
    if t == "string":
        return 7
    if t == "string_array":
        return [1, 2]
    return "not-a-list"


def startup_cases(node: str) -> list[tuple[str, str, ParamSpec]]:
    """(override, kind, spec): the first ranged number, out of range and wrong-typed (unknown
    choices are refused by the same on-set check; the run-time test covers them all)."""
    specs = NODES[node].PARAMETERS
    ranged = next(s for s in specs if s.range is not None and s.type_name in ("double", "integer"))
    return [
        (f"{ranged.name}:={out_of_range(ranged)}", "range", ranged),
        (f"{ranged.name}:=not-a-number", "type", ranged),
    ]


def test_bad_parameters_at_start_up_exit_2_naming_the_parameter_and_range(tmp_path):
    cases = [
        (node, override, kind, spec)
        for node in NODES
        for override, kind, spec in startup_cases(node)
    ]
    failures = []
    # A few processes at a time: each spends most of its short life importing, so they overlap.
    for k in range(0, len(cases), 4):
        batch = cases[k : k + 4]
        procs = [start(n, [*safe_overrides(n, tmp_path, but=o), o]) for n, o, _, _ in batch]
        try:
            for (node, override, kind, spec), proc in zip(batch, procs, strict=True):
                try:
                    proc.proc.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    stacks = proc.abort_with_stacks()
                    failures.append(f"{node} {override}: still running after 60 s:\n{stacks}")
                    continue
                out = proc.output()
                errors = [ln for ln in out.splitlines() if ln.startswith("error:")]
                ok = proc.proc.returncode == 2 and len(errors) == 1 and "Traceback" not in out
                check = names_choices if kind == "choice" else names_range
                if not ok or not check(errors[0], spec):
                    failures.append(f"{node} {override}: rc {proc.proc.returncode}: {out.strip()}")
        finally:
            for proc in procs:
                proc.stop()
    assert len(cases) >= 2 * len(NODES)
    assert not failures, "\n".join(failures)


@dataclass
class Attempt:
    spec: ParamSpec
    value: object
    kind: str  # range | nan | type | choice | read_only


def runtime_attempts(node: str) -> list[Attempt]:
    out = []
    for s in NODES[node].PARAMETERS:
        if s.read_only:
            out.append(Attempt(s, s.default, "read_only"))
            continue
        if s.range is not None:
            out.append(Attempt(s, out_of_range(s), "range"))
            if s.type_name == "double":
                out.append(Attempt(s, math.nan, "nan"))
        if s.choices:
            out.append(Attempt(s, "no-such-choice", "choice"))
        out.append(Attempt(s, wrong_type(s), "type"))
    return out


def _set(ros_node, client, name: str, value):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    fut = client.call_async(req)
    assert spin_until(ros_node, fut.done, timeout=60), f"set {name}: no answer"
    return fut.result().results[0]


def _get(ros_node, client, names: list[str]) -> list:
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    fut = client.call_async(GetParameters.Request(names=names))
    assert spin_until(ros_node, fut.done, timeout=60)
    return [parameter_value_to_python(v) for v in fut.result().values]


def test_bad_parameters_at_run_time_are_refused_with_name_and_range(ros_node, tmp_path):
    from rcl_interfaces.srv import GetParameters, SetParameters

    procs = {n: start(n, safe_overrides(n, tmp_path)) for n in NODES}
    failures: list[str] = []
    tried = 0
    try:
        for node, proc in procs.items():
            setter = ros_node.create_client(SetParameters, f"/{node}/set_parameters")
            getter = ros_node.create_client(GetParameters, f"/{node}/get_parameters")
            deadline = time.monotonic() + 60
            while not setter.service_is_ready() and time.monotonic() < deadline:
                spin_until(ros_node, setter.service_is_ready, timeout=1)
                assert proc.alive(), proc.output()
            assert setter.service_is_ready(), f"{node} never offered set_parameters"
            attempts = runtime_attempts(node)
            names = sorted({a.spec.name for a in attempts})
            before = _get(ros_node, getter, names)
            for a in attempts:
                tried += 1
                res = _set(ros_node, setter, a.spec.name, a.value)
                where = f"{node}.{a.spec.name} := {a.value!r} ({a.kind})"
                if res.successful:
                    failures.append(f"{where}: accepted")
                    continue
                if a.kind == "read_only":
                    ok = a.spec.name in res.reason and "read-only" in res.reason
                elif a.kind == "choice":
                    ok = names_choices(res.reason, a.spec)
                else:
                    ok = names_range(res.reason, a.spec)
                if not ok:
                    failures.append(f"{where}: reason {res.reason!r} lacks the name or range")
            after = _get(ros_node, getter, names)
            for name, b, c in zip(names, before, after, strict=True):
                if b != c and not (isinstance(b, float) and math.isnan(b) and math.isnan(c)):
                    failures.append(f"{node}.{name} changed from {b!r} to {c!r}")
            assert proc.alive(), proc.output()
    finally:
        for proc in procs.values():
            proc.stop()
    assert tried > 60
    assert not failures, f"{len(failures)} of {tried} refusals wrong:\n" + "\n".join(failures)
