"""Run a group of child processes: prefixed log lines, first-death detection, clean stop.

Children run in sessions of their own, so a terminal's Ctrl-C reaches only the supervisor, which
then sends each child exactly one SIGINT (a second one could interrupt a node's shutdown, e.g.
the mapper writing its snapshot), then SIGTERM, then SIGKILL to those that do not stop. On Linux
each child also gets PR_SET_PDEATHSIG, so a supervisor killed outright does not leave orphans.
"""

from __future__ import annotations

import collections
import contextlib
import ctypes
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import IO, Any

_PR_SET_PDEATHSIG = 1


def _load_prctl() -> Callable[[], None] | None:
    """A preexec function asking the kernel to SIGTERM the child when we die (Linux only), and
    giving the child the default SIGINT: we stop children with SIGINT, and a child started from
    a shell's background job (``cmd &``) inherits an ignored SIGINT, which Python keeps."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        prctl, set_handler = libc.prctl, libc.signal
    except (OSError, AttributeError):
        return None
    set_handler.argtypes, set_handler.restype = [ctypes.c_int, ctypes.c_void_p], ctypes.c_void_p

    # Resolved before forking: the child only makes two C calls between fork and exec.
    def preexec() -> None:
        prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        set_handler(signal.SIGINT, signal.SIG_DFL.value)

    return preexec


_PREEXEC = _load_prctl()


@dataclass
class ProcessSpec:
    name: str
    argv: list[str]
    may_finish: bool = False  # exiting 0 is expected (a player at the end of its bag)
    description: str = ""


@dataclass
class Child:
    spec: ProcessSpec
    proc: subprocess.Popen
    tail: collections.deque = field(default_factory=lambda: collections.deque(maxlen=20))
    reader: threading.Thread | None = None
    reported: bool = False

    @property
    def name(self) -> str:
        return self.spec.name


def describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


class Supervisor:
    def __init__(
        self,
        specs: Sequence[ProcessSpec],
        env: dict[str, str] | None = None,
        out: IO[str] | None = None,
    ) -> None:
        self.specs = list(specs)
        self.env = env
        self.out = out if out is not None else sys.stderr
        self.children: list[Child] = []
        self._lock = threading.Lock()
        self._stopping = False

    def log(self, name: str, line: str) -> None:
        with self._lock:
            self.out.write(f"[{name}] {line}\n")
            self.out.flush()

    def start(self) -> None:
        """Start every child; reader threads only after the last fork (preexec + threads)."""
        for spec in self.specs:
            try:
                proc = subprocess.Popen(
                    spec.argv,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    stdin=subprocess.DEVNULL,
                    env=self.env,
                    start_new_session=True,
                    preexec_fn=_PREEXEC,  # one prctl call, resolved before fork
                )
            except OSError as err:
                self.stop()
                raise RuntimeError(f"cannot start {spec.name} ({spec.argv[0]}): {err}") from err
            self.children.append(Child(spec, proc))
        for child in self.children:
            child.reader = threading.Thread(
                target=self._forward, args=(child,), name=f"log-{child.name}", daemon=True
            )
            child.reader.start()

    def _forward(self, child: Child) -> None:
        assert child.proc.stdout is not None
        held: list[str] = []  # a traceback that may turn out to be our own SIGINT's
        for raw in iter(child.proc.stdout.readline, b""):
            line = raw.decode(errors="replace").rstrip("\n")
            own = f"[{child.name}] "
            line = line[len(own) :] if line.startswith(own) else line  # not "[play] [play]"
            child.tail.append(line)
            if held or (self._stopping and line.startswith("Traceback (most recent call")):
                held.append(line)
                if line.startswith((" ", "\t", "Traceback")):
                    continue  # the traceback's frames: wait for its last line
                if line.strip() == "KeyboardInterrupt" and self._stopping:
                    self.log(child.name, "stopped while starting (interrupted)")
                else:
                    for kept in held:
                        self.log(child.name, kept)
                held = []
                continue
            self.log(child.name, line)
        for kept in held:
            self.log(child.name, kept)

    def poll(self) -> list[Child]:
        """Children that have exited since the last poll."""
        ended = []
        for child in self.children:
            if not child.reported and child.proc.poll() is not None:
                child.reported = True
                if child.reader is not None:
                    child.reader.join(timeout=2.0)  # its last lines explain the exit
                ended.append(child)
        return ended

    def running(self) -> list[Child]:
        return [c for c in self.children if c.proc.poll() is None]

    def why(self, child: Child) -> str:
        code = child.proc.returncode
        lines = [ln.strip() for ln in child.tail if ln.strip()]
        # The line that names the problem, not the "at file:line" trailer after it.
        telling = [ln for ln in lines if re.search(r"error|exception|fatal|refused", ln, re.I)]
        last = (telling or lines or [""])[-1]
        return describe_exit(code) + (f"; last output: {last}" if last else "")

    def stop(self, timeout: float = 10.0) -> list[str]:
        """SIGINT, then SIGTERM, then SIGKILL; names of children that needed SIGKILL.

        A child still importing when our SIGINT arrives dies with a KeyboardInterrupt
        traceback: that is our own stop, not news, so its output says so in one line."""
        self._stopping = True
        escalation = ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0))
        killed: list[str] = []
        for sig, wait in escalation:
            alive = self.running()
            if not alive:
                break
            for child in alive:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(child.proc.pid, sig)
                if sig == signal.SIGKILL:
                    killed.append(child.name)
            deadline = time.monotonic() + wait
            while self.running() and time.monotonic() < deadline:
                time.sleep(0.05)
        for child in self.children:
            if child.reader is not None:
                child.reader.join(timeout=2.0)
        return killed

    def exit_codes(self) -> dict[str, Any]:
        return {c.name: c.proc.returncode for c in self.children}
