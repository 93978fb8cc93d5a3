"""``gamma-loc up`` when something goes wrong: which process died, why, and nothing left behind.

(The clean path -- up --sim, Ctrl-C, every node stopping cleanly -- is in
test_tooling_sim_pipeline.py.)
"""

from __future__ import annotations

import os
import re
import signal
import socket
import time

import psutil
from ros_harness import ConsoleProcess, run_cli


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _started(output: str) -> dict[str, int]:
    return {m[1]: int(m[2]) for m in re.finditer(r"\[up\] started (\w+) \(pid (\d+)", output)}


def _running(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _wait_gone(pids, timeout: float = 15.0) -> list[int]:
    deadline = time.monotonic() + timeout
    alive = list(pids)
    while alive and time.monotonic() < deadline:
        alive = [
            p for p in alive if psutil.pid_exists(p) and psutil.Process(p).status() != "zombie"
        ]
        time.sleep(0.1)
    return alive


def _wait_exit(proc: ConsoleProcess, timeout: float) -> int | None:
    try:
        return proc.proc.wait(timeout=timeout)
    except Exception:
        return None


def test_rejected_parameter_stops_the_graph_with_the_reason(tmp_path):
    # Passes the static check of the params file (each value in range); the planner's own
    # start-up check finds the volume too small for its margin.
    bad = tmp_path / "bad.yaml"
    bounds = "[0.0, 0.0, 0.0, 0.1, 0.1, 0.1]"
    bad.write_text(f"fim_planner:\n  ros__parameters:\n    bounds: {bounds}\n")
    args = ["up", "--udp", str(_free_udp_port()), "--params", bad, "--fresh"]
    with ConsoleProcess("gamma-loc", args) as up:
        code = _wait_exit(up, 120)
        out = up.output()
    assert code == 1, out[-3000:]
    pids = _started(out)
    assert set(pids) == {"camera_driver", "mlem_imager", "radiation_mapper", "fim_planner"}, out
    last = out.strip().splitlines()[-1]
    assert last.startswith("gamma-loc up: error: fim_planner exited with code 2"), last
    assert "bounds" in last and "stopped the others" in last, last
    assert "Traceback" not in out and "KeyboardInterrupt" not in out, out[-3000:]
    assert _wait_gone(pids.values()) == [], "children left running"


def test_static_parameter_check_stops_before_anything_starts(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("radiation_mapper:\n  ros__parameters:\n    voxel_size: 5.0\n")
    res = run_cli(["up", "--udp", str(_free_udp_port()), "--params", bad, "--fresh"], timeout=90)
    assert res.returncode == 2, res.stderr[-2000:]
    assert "[up] started" not in res.stderr
    line = res.stderr.strip()
    assert line.count("\n") == 0 and "radiation_mapper.voxel_size" in line, line


def test_killed_node_is_named_and_the_others_stop():
    args = ["up", "--udp", str(_free_udp_port()), "--no-planner", "--fresh"]
    with ConsoleProcess("gamma-loc", args) as up:
        assert up.wait_for_output("[mlem_imager] [INFO]", 90), up.output()[-3000:]
        pids = _started(up.output())
        os.kill(pids["mlem_imager"], signal.SIGKILL)
        code = _wait_exit(up, 60)
        out = up.output()
    assert code == 1, out[-3000:]
    last = out.strip().splitlines()[-1]
    assert "mlem_imager was killed by SIGKILL" in last and "stopped the others" in last, last
    assert _wait_gone(pids.values()) == [], "children left running"
    # the others were asked to stop and did so cleanly (no SIGKILL needed)
    assert "had to kill" not in out


def test_bad_inputs_are_one_line_exit_2(tmp_path):
    for args, needle in (
        (["--replay", tmp_path / "missing.mcap"], "missing.mcap"),
        (["--sim", "--scenario", tmp_path / "nope.yaml"], "nope.yaml"),
        (["--tcp", "127.0.0.1:11503", "--params", tmp_path / "p.yaml"], "p.yaml"),
    ):
        res = run_cli(["up", *args], timeout=60)
        assert res.returncode == 2, (args, res.stderr)
        assert needle in res.stderr and res.stderr.strip().count("\n") == 0, res.stderr
