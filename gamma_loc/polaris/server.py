"""A simulated Polaris camera: serves the list-mode wire protocol from a Monte Carlo source.

:class:`CameraServer` owns a *camera clock* and an *event source*. Every ``period_s`` (wall) it
reads the clock; for the interval of camera time elapsed since the last look it asks the source
for the events of that interval (the camera pose is the source's business) and sends their
records to its sink. Camera ticks are the camera clock's time, so with a ROS ``/clock`` the
stream's timestamps are simulation time, and with the wall clock they count from start-up like a
real unit's. Sinks:

- :class:`TcpSink`: the data port (records to every connected client) -- the native interface;
- :class:`UdpSink`: datagrams of whole records to one address;
- :class:`SerialSink`: a serial device, or a pseudo-terminal pair it creates (``device="pty"``)
  whose slave end a driver opens like a serial adapter.

:class:`ControlServer` answers the control-port line commands like a real unit (``Start``/``Stop``
toggle sync records, one per ``sync_period_s`` of camera time; ``ResetIndex`` restarts
their index).

A camera on a robot must be simulated where the robot was: with ``pose_ready`` (the camera time
up to which the source knows its pose, e.g. the newest odometry) the server serves only up to
that time and holds the rest back until the pose covering it has arrived. The hold is bounded:
once the pose has not advanced for ``pose_wait_s`` of wall time (odometry stopped), the interval
is served at the last pose and the server logs why (counted in ``beyond_pose_s``).

Events of an interval nobody receives (no TCP client, no serial reader) are not *served*; only
served events are counted and written to the optional ``served_path`` recording, which is what
end-to-end tests compare the driver's output against.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import socket
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gamma_loc.listmode import HIT_DTYPE, event_slices
from gamma_loc.polaris.codec import HEADER_BYTES, HIT_BYTES, TICK_S, encode_hits, encode_sync
from gamma_loc.polaris.transport import CONTROL_REPLIES

EventSource = Callable[[float, float], np.ndarray]  # (t_start, t_end) -> hits in that interval
MAX_DATAGRAM = 8192


def log(msg: str) -> None:
    print(f"[sim-camera] {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------ clocks


class WallClock:
    """Camera time in seconds since construction, running ``time_scale`` times the wall clock."""

    def __init__(self, time_scale: float = 1.0) -> None:
        if not time_scale > 0:
            raise ValueError("time_scale must be > 0")
        self.time_scale = time_scale
        self._t0 = time.monotonic()

    def now(self) -> float | None:
        return (time.monotonic() - self._t0) * self.time_scale


class ExternalClock:
    """Camera time from a function (e.g. a ROS node clock on ``/clock``); None until it runs."""

    def __init__(self, now: Callable[[], float | None]) -> None:
        self._now = now

    def now(self) -> float | None:
        t = self._now()
        return None if t is None or t <= 0 else float(t)


# ------------------------------------------------------------------------------------- sinks


def split_records(data: bytes, hits: np.ndarray, limit: int = MAX_DATAGRAM) -> list[bytes]:
    """Cut an encoded stream of ``hits`` into pieces of whole records of at most ``limit``."""
    _, counts = event_slices(hits)
    lengths = HEADER_BYTES + HIT_BYTES * counts
    out, start, size = [], 0, 0
    pos = 0
    for length in lengths.tolist():
        if size and size + length > limit:
            out.append(data[start:pos])
            start, size = pos, 0
        size += length
        pos += length
    if size:
        out.append(data[start:pos])
    return out


class TcpSink:
    """The data port: accepts clients and sends every record to each of them."""

    def __init__(self, port: int, host: str = "127.0.0.1", send_timeout: float = 2.0) -> None:
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listen.bind((host, port))
        self._listen.listen(4)
        self._listen.settimeout(0.2)
        self.host, self.port = host, self._listen.getsockname()[1]
        self.send_timeout = send_timeout
        self._clients: list[socket.socket] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._accept, name="sim-camera-accept", daemon=True)
        self._thread.start()

    def describe(self) -> str:
        return f"tcp {self.host}:{self.port}"

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, addr = self._listen.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.settimeout(self.send_timeout)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                self._clients.append(conn)
            log(f"data client {addr[0]}:{addr[1]} connected")

    def ready(self) -> bool:
        with self._lock:
            return bool(self._clients)

    def send(self, data: bytes, hits: np.ndarray) -> bool:
        """True when at least one client took the bytes."""
        delivered = False
        with self._lock:
            for conn in list(self._clients):
                try:
                    conn.sendall(data)
                    delivered = True
                except OSError as err:
                    log(f"data client dropped: {err}")
                    self._clients.remove(conn)
                    with contextlib.suppress(OSError):
                        conn.close()
        return delivered

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self._listen.close()
        self._thread.join(2.0)
        with self._lock:
            for conn in self._clients:
                with contextlib.suppress(OSError):
                    conn.close()
            self._clients.clear()


class UdpSink:
    """Datagrams of whole records to ``host:port`` (UDP cannot know who listens)."""

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def describe(self) -> str:
        return f"udp -> {self.host}:{self.port}"

    def ready(self) -> bool:
        return True

    def send(self, data: bytes, hits: np.ndarray) -> bool:
        for piece in split_records(data, hits):
            try:
                self._sock.sendto(piece, (self.host, self.port))
            except OSError as err:  # e.g. ECONNREFUSED from an earlier ICMP: keep going
                log(f"udp send: {err}")
        return True

    def close(self) -> None:
        self._sock.close()


class SerialSink:
    """Writes the stream to a serial device, or to a pseudo-terminal pair it creates.

    With ``device="pty"`` the slave's path is in :attr:`path`; records are written only while
    some process has the slave open (the master sees no hang-up) and ``settle_s`` after it
    opened, so that a reader's open-time input flush cannot eat served records.
    """

    def __init__(self, device: str, baudrate: int = 921600, settle_s: float = 0.5) -> None:
        self.settle_s = settle_s
        self._serial = None
        self._master: int | None = None
        self._open_since: float | None = None
        if device == "pty":
            import tty

            master, slave = os.openpty()
            tty.setraw(slave)  # no echo, no CR/LF translation: a clean 8-bit line
            self.path = os.ttyname(slave)
            os.close(slave)  # the driver opens it by path; until then the master sees HUP
            self._master = master
        else:
            import serial

            self.path = device
            self._serial = serial.Serial(device, baudrate, write_timeout=2.0)

    def describe(self) -> str:
        return f"serial {self.path}"

    def _reader_present(self) -> bool:
        poller = select.poll()
        poller.register(self._master, select.POLLHUP)
        hup = any(ev & select.POLLHUP for _, ev in poller.poll(0))
        now = time.monotonic()
        if hup:
            self._open_since = None
            return False
        if self._open_since is None:
            self._open_since = now
        return now - self._open_since >= self.settle_s

    def ready(self) -> bool:
        return self._serial is not None or self._reader_present()

    def send(self, data: bytes, hits: np.ndarray) -> bool:
        if self._serial is not None:
            self._serial.write(data)
            return True
        if not self._reader_present():
            return False
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._master, view)
            except OSError as err:
                if err.errno == errno.EIO:  # reader went away mid-write
                    log("serial reader closed the line")
                    return False
                raise
            view = view[n:]
        return True

    def close(self) -> None:
        if self._serial is not None:
            self._serial.close()
        if self._master is not None:
            with contextlib.suppress(OSError):
                os.close(self._master)


# ------------------------------------------------------------------------------- control port


class ControlServer:
    """The control port: one line command in, one line reply out, per connection thread."""

    def __init__(self, port: int, host: str = "127.0.0.1", on_command=None) -> None:
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listen.bind((host, port))
        self._listen.listen(4)
        self._listen.settimeout(0.2)
        self.port = self._listen.getsockname()[1]
        self.on_command = on_command or (lambda cmd: None)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._accept_thread = threading.Thread(target=self._accept, daemon=True)
        self._accept_thread.start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._listen.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            t = threading.Thread(target=self._serve, args=(conn,), daemon=True)
            t.start()
            self._threads = [x for x in self._threads if x.is_alive()] + [t]

    def _serve(self, conn: socket.socket) -> None:
        conn.settimeout(0.2)
        buf = b""
        with conn:
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(1024)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not chunk:
                    return
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    cmd = line.decode("ascii", "replace").strip()
                    if not cmd:
                        continue
                    reply = CONTROL_REPLIES.get(cmd, f"Unknown command: {cmd}")
                    if cmd in CONTROL_REPLIES:
                        self.on_command(cmd)
                    log(f"control: {cmd!r} -> {reply!r}")
                    try:
                        conn.sendall(reply.encode("ascii") + b"\r\n")
                    except OSError:
                        return
                if len(buf) > 4096:
                    return  # not a line protocol client

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self._listen.close()
        self._accept_thread.join(2.0)
        for t in self._threads:
            t.join(1.0)


# ------------------------------------------------------------------------------------ server


class CameraServer:
    """Serves ``source`` events on ``sink`` as the camera clock advances (see module doc)."""

    def __init__(
        self,
        source: EventSource,
        sink,
        clock=None,
        *,
        period_s: float = 0.05,
        max_interval_s: float = 5.0,
        served_path: str | Path | None = None,
        sync_period_s: float = 1.0,
        pose_ready: Callable[[], float | None] | None = None,
        pose_wait_s: float = 5.0,
    ) -> None:
        self.source, self.sink = source, sink
        self.pose_ready, self.pose_wait_s = pose_ready, pose_wait_s
        self.sync_period_s = sync_period_s
        self.clock = clock or WallClock()
        self.period_s, self.max_interval_s = period_s, max_interval_s
        self.sync_enabled = False
        self.sync_index = 0
        self._next_sync: float | None = None
        self.served_hits = 0
        self.served_events = 0
        self.unserved_events = 0
        self.skipped_s = 0.0  # camera time jumped over (clock leaps beyond max_interval_s)
        self.held_s = 0.0  # largest lag of the served end behind the clock (waiting for poses)
        self.beyond_pose_s = 0.0  # camera time served past the pose, after pose_wait_s
        self._seen: float | None = None  # the last clock reading
        self._stall: tuple[float, float] | None = None  # (wall since, pose end) while held
        self._served_file = open(served_path, "wb") if served_path else None  # noqa: SIM115
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last: float | None = None

    @property
    def served_until(self) -> float | None:
        """Camera time up to which the stream has been served (None before the clock runs)."""
        return self._last

    def on_command(self, cmd: str) -> None:
        if cmd == "Start":
            self.sync_enabled = True
        elif cmd == "Stop":
            self.sync_enabled = False
        elif cmd == "ResetIndex":
            self.sync_index = 0

    def step(self) -> int:
        """One look at the clock; serves the elapsed interval. Returns hits served."""
        now = self.clock.now()
        if now is None:
            return 0
        if self._last is None or self._seen is None or now < self._seen:
            if self._seen is not None:
                log(f"camera clock went back {self._seen - now:.3f} s; restarting from {now:.3f}")
            self._last = self._seen = now
            self._stall = None
            return 0
        if now - self._seen > self.max_interval_s:  # a leap of the clock, not a held interval
            start = now - self.max_interval_s
            self.skipped_s += max(0.0, start - self._last)
            self._last = max(self._last, start)
        self._seen = now
        end = self._pose_bound(now) if self.pose_ready is not None else now
        self.held_s = max(self.held_s, now - end)
        if end - self._last < 1e-6:
            return 0
        t0, self._last = self._last, end
        hits = self.source(t0, end)
        if hits.dtype != HIT_DTYPE:
            raise TypeError("event source must return HIT_DTYPE hits")
        data = encode_hits(hits) if hits.size else b""
        if self.sync_enabled:
            data = self._sync_records(t0, end) + data
        if not data:
            return 0
        n_events = int(event_slices(hits)[0].size)
        if not self.sink.send(data, hits):
            self.unserved_events += n_events
            return 0
        self.served_hits += int(hits.size)
        self.served_events += n_events
        if self._served_file is not None:
            self._served_file.write(data)
            self._served_file.flush()
        return int(hits.size)

    def _pose_bound(self, now: float) -> float:
        """Where the served interval may end: ``now`` once the pose covers it, else the pose's
        end (the rest waits), else -- the pose stuck for ``pose_wait_s`` of wall time -- ``now``
        at the last pose, with a log line saying so."""
        ready = self.pose_ready()
        if ready is not None and ready >= now:
            if self._stall is not None and self._stall[0] < 0:
                log(f"pose resumed at camera time {ready:.3f}")
            self._stall = None
            return now
        covered = -np.inf if ready is None else ready
        wall = time.monotonic()
        if self._stall is None or covered > self._stall[1]:
            if self._stall is not None and self._stall[0] < 0:
                log(f"pose resumed at camera time {covered:.3f}")
            self._stall = (wall, covered)  # the pose advanced: the wait starts again
        since, _ = self._stall
        if since >= 0 and wall - since <= self.pose_wait_s:
            return min(now, max(self._last, covered))
        if since >= 0:  # first time past the deadline in this stall
            what = "no pose yet" if ready is None else f"no pose after camera time {ready:.3f}"
            log(
                f"{what} for {self.pose_wait_s:g} s (wall): serving up to the clock at the "
                "last pose until the pose comes back"
            )
            self._stall = (-1.0, covered)
        self.beyond_pose_s += now - max(self._last, covered)
        return now

    def _sync_records(self, t0: float, t1: float) -> bytes:
        """One sync record per ``sync_period_s`` of camera time while sync pulses are on."""
        if self._next_sync is None:
            self._next_sync = float(np.ceil(t0 / self.sync_period_s) * self.sync_period_s)
        out = b""
        while self._next_sync < t1:
            out += encode_sync(round(self._next_sync / TICK_S), index=self.sync_index)
            self.sync_index += 1
            self._next_sync += self.sync_period_s
        return out

    def serve_forever(self) -> None:
        next_wake = time.monotonic()
        while not self._stop.is_set():
            self.step()
            next_wake += self.period_s
            delay = next_wake - time.monotonic()
            if delay < 0:  # the source is slower than real time: do not pile up
                next_wake = time.monotonic()
                delay = 0.0
            self._stop.wait(delay)

    def start(self) -> None:
        self._thread = threading.Thread(target=self.serve_forever, name="sim-camera", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10.0)
        if self._served_file is not None:
            self._served_file.close()
            self._served_file = None


class PoseHistory:
    """Recent stamped poses (e.g. odometry) and the interpolated pose at a time.

    Outside the recorded span the nearest pose holds (a robot standing still keeps its pose).
    """

    def __init__(self, keep_s: float = 30.0) -> None:
        self.keep_s = keep_s
        self._t: list[float] = []
        self._poses: list[np.ndarray] = []

    def add(self, t: float, pose: np.ndarray) -> None:
        if self._t and t < self._t[-1]:  # time went back (bag loop, sim restart): start over
            self._t.clear()
            self._poses.clear()
        self._t.append(float(t))
        self._poses.append(np.asarray(pose, dtype=float))
        while len(self._t) > 2 and self._t[0] < t - self.keep_s:
            self._t.pop(0)
            self._poses.pop(0)

    @property
    def newest(self) -> float | None:
        """The time of the newest pose (None before the first)."""
        return self._t[-1] if self._t else None

    def pose_at(self, t: float) -> np.ndarray | None:
        from gamma_loc.geometry import interpolate_pose

        if not self._t:
            return None
        i = int(np.searchsorted(self._t, t))
        if i == 0:
            return self._poses[0]
        if i >= len(self._t):
            return self._poses[-1]
        return interpolate_pose(self._t[i - 1], self._poses[i - 1], self._t[i], self._poses[i], t)


def events_at_pose(simulator, pose) -> EventSource:
    """Event source from a :class:`gamma_loc.sim.camera.CameraSimulator` and a pose.

    ``pose``: a 4x4 ``T_map_camera`` or a callable ``t -> 4x4`` (e.g. following odometry).
    """

    def source(t0: float, t1: float) -> np.ndarray:
        hits, _truth = simulator.simulate(pose, t1 - t0, t0)
        return hits

    return source
