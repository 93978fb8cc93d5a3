"""Helpers for tests that talk DDS or start our console scripts as real processes.

- :func:`ros_env`: the environment every ROS process of this test run gets (own domain id,
  localhost discovery, field checks on).
- :func:`spin_until`: spin nodes until a condition holds or a timeout passes.
- :class:`ConsoleProcess`: start ``.venv/bin/<script>`` (a node or ``gamma-loc``) as a subprocess
  with output captured to a file, and stop it cleanly (SIGINT, then SIGTERM, then SIGKILL).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

BIN_DIR = Path(sys.executable).parent


def ros_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_PYTHON_CHECK_FIELDS"] = "1"
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONFAULTHANDLER"] = "1"  # a process aborted by a test prints its threads' stacks
    env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "0")
    if extra:
        env.update(extra)
    return env


def spin_until(
    nodes,
    condition: Callable[[], bool],
    timeout: float = 60.0,
    executor=None,
    step: float = 0.05,
) -> bool:
    """Spin ``nodes`` (one node or a list) until ``condition()`` is true; False on timeout."""
    from rclpy.executors import SingleThreadedExecutor

    nodes = nodes if isinstance(nodes, list | tuple) else [nodes]
    own = executor is None
    if own:
        executor = SingleThreadedExecutor(context=nodes[0].context)
        for n in nodes:
            executor.add_node(n)
    deadline = time.monotonic() + timeout
    try:
        while True:
            if condition():
                return True
            if time.monotonic() >= deadline:
                return False
            executor.spin_once(timeout_sec=step)
    finally:
        if own:
            for n in nodes:
                executor.remove_node(n)
            executor.shutdown()


def wait_until(condition: Callable[[], bool], timeout: float = 60.0, step: float = 0.02) -> bool:
    """Poll ``condition()`` (no ROS) until it is true; False on timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(step)
    return bool(condition())


def script_path(name: str) -> str:
    path = BIN_DIR / name
    if not path.exists():
        raise FileNotFoundError(f"console script {name} not found in {BIN_DIR} (pip install -e .)")
    return str(path)


class ConsoleProcess:
    """A console script running as a real process; use as a context manager."""

    def __init__(
        self,
        script: str,
        args: Sequence[str] = (),
        env: dict[str, str] | None = None,
        cwd: str | os.PathLike | None = None,
    ) -> None:
        self.script = script
        self.args = [str(a) for a in args]
        self._log = tempfile.NamedTemporaryFile(  # noqa: SIM115 - lives as long as the process
            prefix=f"{script}-", suffix=".log", delete=False, mode="w+b"
        )
        self.log_path = Path(self._log.name)
        self.proc = subprocess.Popen(
            [script_path(script), *self.args],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=ros_env(env),
            cwd=cwd,
            start_new_session=True,  # our signals reach only it and its children
        )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def wait_for_output(self, text: str, timeout: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output():
                return True
            if not self.alive():
                return text in self.output()
            time.sleep(0.1)
        return False

    def kill(self, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to the process group (SIGKILL by default: a crash)."""
        if self.alive():
            os.killpg(self.proc.pid, sig)
            self.proc.wait(timeout=10)

    def abort_with_stacks(self, timeout: float = 10.0) -> str:
        """SIGABRT a hung process (faulthandler prints every thread's Python stack); returns
        the tail of its output, for the failure message."""
        if self.alive():
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.proc.pid, signal.SIGABRT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=timeout)
        return self.output()[-4000:]

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then SIGTERM, then SIGKILL; returns the exit code."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if not self.alive():
                break
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                continue
        return self.proc.wait()

    def __enter__(self) -> ConsoleProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
        self._log.close()


def run_cli(args: Sequence[str], timeout: float = 120.0, env=None, cwd=None):
    """Run ``gamma-loc ARGS`` to completion; returns the CompletedProcess (text mode)."""
    return subprocess.run(
        [script_path("gamma-loc"), *[str(a) for a in args]],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=ros_env(env),
        cwd=cwd,
        stdin=subprocess.DEVNULL,
    )
