"""Usage mistakes and parameter typos: one line naming the problem, exit 2 (issue 17).

Every test runs the real command. Parameter files are checked against the nodes' own
``PARAMETERS`` tables before anything starts, everywhere they are read.
"""

from __future__ import annotations

import ast
import io
import sys
from pathlib import Path

import pytest
from ros_harness import run_cli

from gamma_loc.tooling.supervisor import ProcessSpec, Supervisor

ROOT = Path(__file__).resolve().parents[1]


def _one_line(res) -> str:
    err = res.stderr.strip()
    assert err.count("\n") == 0, err
    return err


@pytest.mark.parametrize(
    "args, needle",
    [
        (["up", "--sim", "--bogus"], "--bogus"),
        (["up"], "--sim --tcp"),
        (["echo"], "topic"),
        (["eval", "active", "--nope"], "--nope"),
        (["play", "x.mcap", "--rate", "fast"], "--rate"),
    ],
)
def test_argparse_errors_are_one_line_exit_2(args, needle):
    res = run_cli(args, timeout=60)
    assert res.returncode == 2, res.stderr
    err = _one_line(res)
    assert needle in err and "usage:" not in err, err


def test_tcp_port_out_of_range_names_the_range():
    res = run_cli(["up", "--tcp", "localhost:99999"], timeout=60)
    assert res.returncode == 2
    err = _one_line(res)
    assert "1..65535" in err and "99999" in err, err


def _params(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "p.yaml"
    path.write_text(body)
    return path


@pytest.mark.parametrize(
    "body, needles",
    [
        ("mlem_imager:\n  ros__parameters:\n    min_cone: 100\n", ["min_cone", "min_cones"]),
        ("mlem_imagr:\n  ros__parameters:\n    min_cones: 100\n", ["mlem_imagr", "mlem_imager"]),
        ("mlem_imager:\n  ros__parameters:\n    min_cones: -5\n", ["min_cones", "range"]),
        ("mlem_imager:\n  ros__parameters:\n    min_cones: many\n", ["min_cones", "integer"]),
        ("radiation_mapper:\n  ros__parameters:\n    mode: octree\n", ["mode", "occupancy"]),
        ("/**:\n  ros__parameters:\n    use_sim_tim: true\n", ["use_sim_tim", "use_sim_time"]),
    ],
)
def test_params_file_typos_exit_2_naming_file_key_and_closest(tmp_path, body, needles):
    path = _params(tmp_path, body)
    res = run_cli(["up", "--tcp", "127.0.0.1:11503", "--params", str(path)], timeout=90)
    assert res.returncode == 2, res.stderr[-2000:]
    err = _one_line(res)
    assert str(path) in err, err
    for needle in needles:
        assert needle in err, err


def test_shipped_params_files_pass_the_check():
    from gamma_loc.tooling.params_check import check_params_file

    for path in sorted((ROOT / "config").glob("*.yaml")):
        check_params_file(path)  # raises with the key if a shipped file has a typo


def test_scenario_node_section_typo_exits_2(tmp_path):
    scenario = (ROOT / "config" / "scenarios" / "demo_short.yaml").read_text()
    bad = scenario.replace("mlem_imager: {min_cones: 200", "mlem_imager: {min_cone: 200")
    assert bad != scenario
    path = tmp_path / "typo.yaml"
    path.write_text(bad)
    for command in (["up", "--sim", "--scenario", str(path)], ["demo", "--scenario", str(path)]):
        res = run_cli(command, timeout=120)
        assert res.returncode == 2, (command, res.stderr[-2000:])
        err = _one_line(res)
        assert "extra.demo.nodes.mlem_imager.min_cone" in err and "min_cones" in err, err


def test_up_sim_accepts_bundled_scenario_names(tmp_path):
    """A bundled name resolves to its file (as ``simulate`` and ``demo`` take it); a wrong one
    lists the bundled names. A bad --time-scale fails after the scenario is found."""
    specs, _params, _scenario = _up_plan(tmp_path, "--sim", "--scenario", "demo_short")
    camera = specs["sim_camera"].argv
    scenario = Path(camera[camera.index("--scenario") + 1])
    assert scenario == ROOT / "config" / "scenarios" / "demo_short.yaml", camera
    res = run_cli(["up", "--sim", "--scenario", "demo_short", "--time-scale", "-1"], timeout=90)
    assert res.returncode == 2
    err = _one_line(res)
    assert "--time-scale" in err and "demo_short" not in err, err
    res = run_cli(["up", "--sim", "--scenario", "no_such_world"], timeout=90)
    assert res.returncode == 2 and "bundled: " in _one_line(res)


def test_launch_file_checks_its_params_file(tmp_path):
    """This venv has no ``launch`` wheel: the launch file's own check function is compiled out of
    its syntax tree and run on a typo, and ``_graph`` must call it on ``params_file``."""
    path = ROOT / "launch" / "gamma_loc.launch.py"
    tree = ast.parse(path.read_text(), filename=str(path))
    functions = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    graph_calls = {
        n.func.id
        for n in ast.walk(functions["_graph"])
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
    }
    assert "_check_params_file" in graph_calls
    namespace: dict = {"Path": Path}
    module = ast.Module(body=[functions["_check_params_file"]], type_ignores=[])
    exec(compile(module, str(path), "exec"), namespace)
    check = namespace["_check_params_file"]
    bad = _params(tmp_path, "mlem_imager:\n  ros__parameters:\n    min_cone: 100\n")
    with pytest.raises(RuntimeError) as refused:
        check(str(bad))
    line = str(refused.value)
    assert "\n" not in line and str(bad) in line and "min_cones" in line, line
    check(str(ROOT / "config" / "mlem_imager.yaml"))  # a shipped file passes


def test_node_help_prints_usage_and_does_not_start():
    import subprocess

    exe = Path(sys.executable).parent / "sim_robot"
    res = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("usage: sim_robot") and "speed" in res.stdout, res.stdout
    assert "[INFO]" not in res.stdout + res.stderr  # no node came up


def test_supervisor_summarises_the_tracebacks_of_its_own_stop(tmp_path):
    """A sibling still importing when the stop's SIGINT arrives prints no traceback."""
    marker = tmp_path / "slow_is_importing"
    starting = (
        "import pathlib, sys, time; print('importing', flush=True); "
        f"pathlib.Path({str(marker)!r}).touch(); "
        "[time.sleep(0.05) for _ in range(2000)]"
    )
    # fails once the sibling is importing (not after a fixed time: a loaded machine can take
    # longer than that to start a Python process)
    failing = (
        "import os, sys, time\n"
        f"while not os.path.exists({str(marker)!r}): time.sleep(0.02)\n"
        "print('error: bad', flush=True); sys.exit(2)"
    )
    out = io.StringIO()
    sup = Supervisor(
        [
            ProcessSpec("slow", [sys.executable, "-c", starting]),
            ProcessSpec("bad", [sys.executable, "-c", failing]),
        ],
        out=out,
    )
    # Started as a shell's background job (`make test &`, nohup) we would hold an ignored
    # SIGINT, and children inherit it: the supervisor must give them the default back (a
    # fresh-clone run failed so: the sibling ignored the SIGINT and was SIGTERMed, silently).
    import signal

    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        sup.start()
    finally:
        signal.signal(signal.SIGINT, before)
    try:
        ended = []
        import time

        deadline = time.monotonic() + 60
        while not ended and time.monotonic() < deadline:
            ended = sup.poll()
            time.sleep(0.05)
        assert [c.name for c in ended] == ["bad"]
    finally:
        sup.stop(10.0)  # joins the log readers: the output below is complete
    text = out.getvalue()
    assert "[slow] importing" in text, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert "[slow] stopped while starting (interrupted)" in text, text


def _up_plan(tmp_path, *argv):
    import argparse

    import yaml

    from gamma_loc.cli import up

    parser = argparse.ArgumentParser()
    up.add_arguments(parser)
    specs = up.plan(parser.parse_args(list(argv)), tmp_path)
    params = yaml.safe_load((tmp_path / "mode_params.yaml").read_text())
    scenario = yaml.safe_load((tmp_path / "scenario_params.yaml").read_text())
    return {s.name: s for s in specs}, params, scenario


def test_up_sim_time_scale_puts_every_process_on_a_fast_clock(tmp_path):
    specs, params, scenario = _up_plan(
        tmp_path, "--sim", "--scenario", "demo_short", "--time-scale", "10", "--view"
    )
    clock = specs["clock"].argv
    assert clock[clock.index("--scale") + 1] == "10"
    # it creeps until the camera's events arrive and imager and robot are up
    assert "--start-on-events" in clock  # (test_up_time_scale.py)
    assert clock[-4:] == ["--wait-for", "mlem_imager", "--wait-for", "sim_robot"]
    assert "--use-sim-time" in specs["sim_camera"].argv
    assert "--use-sim-time" in specs["view"].argv and "8765" in specs["view"].argv
    for node in ("camera_driver", "mlem_imager", "radiation_mapper", "sim_robot"):
        assert params[node]["ros__parameters"]["use_sim_time"] is True, node
    # the scenario's own node settings (extra.demo.nodes) reach the nodes
    assert scenario["mlem_imager"]["ros__parameters"]["min_cones"] == 200
    assert scenario["fim_planner"]["ros__parameters"]["step_mode"] == "adaptive"


def test_sim_clock_slows_while_the_events_lag_but_not_forever():
    from gamma_loc.tooling.sim_clock import SIM_T0_S, GatedClock

    clock = GatedClock(scale=10.0, max_lead=3.0, max_hold=5.0)
    clock.advance(1.0, 1.0)
    assert clock.seconds == pytest.approx(SIM_T0_S + 10.0)  # no events yet: free running
    clock.latest_event = SIM_T0_S + 5.0  # 5 s behind: real time
    clock.advance(1.0, 2.0)
    clock.advance(1.0, 6.0)
    assert clock.seconds == pytest.approx(SIM_T0_S + 12.0)
    clock.advance(1.0, 7.5)  # slowed 5.5 s wall: go on, and run free until the next event
    clock.advance(1.0, 8.5)
    assert clock.seconds == pytest.approx(SIM_T0_S + 32.0)
    clock.latest_event = clock.seconds - 1.0  # caught up
    clock.advance(0.5, 9.0)
    assert clock.seconds == pytest.approx(SIM_T0_S + 37.0)


# The ROS tooling that docs/ros.md documents command by command.
ROS_TOOLS = ("up", "record", "play", "echo", "hz", "topics", "bag", "param", "service", "view")
SUB_VERBS = {"bag": ("info",), "param": ("list", "get", "set"), "service": ("call", "list")}


def test_every_command_has_an_example_in_readme_and_docs_ros():
    """Every command ``gamma-loc --help`` lists has a row of README's command table that starts
    with an example call (each sub-verb too), and each ROS tool a docs/ros.md section with an
    example in a code block."""
    import re

    res = run_cli(["--help"], timeout=60)
    assert res.returncode == 0, res.stderr
    listed = res.stdout.split("commands:", 1)[1]
    names = re.findall(r"^  ([a-z][a-z-]*) ", listed, flags=re.M)
    assert {"up", "hz", "bag", "param", "service", "view"} <= set(names), names
    readme = (ROOT / "README.md").read_text()
    table = readme.split("## The `gamma-loc` command", 1)[1].split("\n## ", 1)[0]
    rows = [ln for ln in table.splitlines() if ln.startswith("| `gamma-loc ")]
    for name in names:
        calls = [r for r in rows if r.startswith(f"| `gamma-loc {name} ")]
        assert calls, f"README's command table has no example of gamma-loc {name}"
        for verb in SUB_VERBS.get(name, ()):
            assert any(re.search(rf"[ |]{verb}[ \\|`]", r) for r in calls), (name, verb)
    ros_md = (ROOT / "docs" / "ros.md").read_text()
    sections = re.split(r"^## ", ros_md, flags=re.M)
    blocks = "\n".join(re.findall(r"```\n(.*?)```", ros_md, flags=re.S))
    for name in ROS_TOOLS:
        assert any(s.split("\n", 1)[0].count(f"gamma-loc {name}") for s in sections), name
        assert f"gamma-loc {name} " in blocks, f"docs/ros.md has no example of gamma-loc {name}"
        for verb in SUB_VERBS.get(name, ()):
            assert f"gamma-loc {name} {verb}" in blocks, (name, verb)
