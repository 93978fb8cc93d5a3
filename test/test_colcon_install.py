"""``colcon build`` of gamma_loc with PyPI's colcon, in a throwaway workspace (long run: a venv
for colcon, then the build, take minutes).

What it checks (README's colcon section quotes this): the install layout that ``ros2 run`` and
``ros2 launch`` use -- ``lib/gamma_loc/<each node>``, the ament index entry, ``share/gamma_loc/``
with ``package.xml``, the launch file and the config files -- and that every installed node
script starts (logs its first line) from that install and stops cleanly on SIGINT. The ROS
libraries come from the project venv (PyPI wheels), as a sourced ``/opt/ros/jazzy`` would give
them; ``interfaces/`` is skipped by colcon (its ``COLCON_IGNORE``).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import sysconfig
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PINS = ROOT / "test" / "colcon" / "requirements.txt"
NODES = ["sim_robot", "fim_planner", "radiation_mapper", "mlem_imager", "camera_driver"]
NODE_ARGS = {"radiation_mapper": ["-p", "snapshot_path:=''"]}

pytestmark = [pytest.mark.long, pytest.mark.timeout(1800)]


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=900, **kw)
    assert out.returncode == 0, f"{cmd}\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out


def _copy_sources(dest: Path) -> None:
    """The working tree's tracked and untracked-not-ignored files (what a clone would have)."""
    files = _run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT).stdout.split()
    for rel in files:
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def _ros_env(install: Path) -> dict[str, str]:
    """What ``source install/setup.bash`` over the project venv's ROS gives a shell."""
    venv_site = Path(sysconfig.get_paths()["purelib"])
    libs = [str(Path(sys.prefix) / "lib"), *map(str, venv_site.glob("ros_*.libs"))]
    py = f"python{sys.version_info.major}.{sys.version_info.minor}"
    env = dict(os.environ)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    env.update(
        LD_LIBRARY_PATH=os.pathsep.join([*libs, env.get("LD_LIBRARY_PATH", "")]),
        PYTHONPATH=os.pathsep.join(
            [str(install / "gamma_loc" / "lib" / py / "site-packages"), str(venv_site)]
        ),
        AMENT_PREFIX_PATH=os.pathsep.join([str(install / "gamma_loc"), sys.prefix]),
        PYTHONUNBUFFERED="1",
    )
    return env


def _starts(script: Path, env: dict[str, str], extra: list[str]) -> str:
    """Start one node script, wait for its first log line, SIGINT it; returns its output."""
    proc = subprocess.Popen(
        [str(script), "--ros-args", *extra],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        cwd=script.parent,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")))
    reader.start()
    try:
        deadline = time.monotonic() + 300  # numba compiles the installed copy afresh
        while time.monotonic() < deadline and proc.poll() is None:
            if any("[INFO]" in ln for ln in list(lines)):
                break
            time.sleep(0.1)
        text = "".join(lines)
        state = "still running" if proc.poll() is None else f"exited {proc.returncode}"
        assert "[INFO]" in text, f"{script.name} did not start ({state}):\n{text[-3000:]}"
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0, f"{script.name}:\n{''.join(lines)[-3000:]}"
        return text
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        reader.join(timeout=10)


def test_colcon_build_installs_the_ros2_run_layout_and_the_nodes_start(tmp_path):
    colcon_venv = tmp_path / "colcon-venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(colcon_venv)])
    # pip from the project venv installs into the throwaway one (no ensurepip download)
    colcon_py = colcon_venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(colcon_py), "install", "-q",
          "-r", str(PINS)])  # fmt: skip
    ws = tmp_path / "ws"
    _copy_sources(ws / "src" / "gamma_loc")
    env = dict(os.environ, PATH=f"{colcon_venv / 'bin'}{os.pathsep}{os.environ['PATH']}")
    env.pop("PYTHONPATH", None)
    listed = _run([str(colcon_venv / "bin" / "colcon"), "list", "--names-only"], cwd=ws, env=env)
    assert listed.stdout.split() == ["gamma_loc"], listed.stdout  # tf2_msgs is COLCON_IGNOREd
    _run([str(colcon_venv / "bin" / "colcon"), "build", "--event-handlers", "console_direct-"],
         cwd=ws, env=env)  # fmt: skip

    prefix = ws / "install" / "gamma_loc"
    for node in NODES:
        assert os.access(prefix / "lib" / "gamma_loc" / node, os.X_OK), node
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    assert (index / "gamma_loc").exists()
    share = prefix / "share" / "gamma_loc"
    assert (share / "package.xml").read_text() == (ROOT / "package.xml").read_text()
    assert (share / "launch" / "gamma_loc.launch.py").is_file()
    shipped = {p.name for p in (ROOT / "config").glob("*.yaml")} | {"gamma_loc.rviz"}
    assert shipped <= {p.name for p in (share / "config").iterdir()}
    assert (share / "config" / "scenarios").is_dir()

    # the installed scripts run the installed code, not the working tree's
    run_env = _ros_env(ws / "install")
    for node in NODES:
        _starts(prefix / "lib" / "gamma_loc" / node, run_env, NODE_ARGS.get(node, []))
    where = _run(
        [str(colcon_py), "-c", "import gamma_loc; print(gamma_loc.__file__)"],
        env=run_env,
        cwd=tmp_path,  # not the checkout: `python -c` puts the working directory first
    )
    assert str(ws / "install") in where.stdout, where.stdout
