"""Transports and the simulated camera server over real loopback sockets and a pty pair."""

from __future__ import annotations

import itertools
import os
import socket
import threading
import time

import numpy as np
import pytest
from ros_harness import wait_until
from test_polaris_codec import assert_hits_match, make_hits

from gamma_loc.listmode import HIT_DTYPE
from gamma_loc.polaris.codec import encode_hits
from gamma_loc.polaris.recording import load_hits, write_recording
from gamma_loc.polaris.server import (
    CameraServer,
    ControlServer,
    ExternalClock,
    SerialSink,
    TcpSink,
    UdpSink,
    WallClock,
    split_records,
)
from gamma_loc.polaris.transport import (
    Backoff,
    ControlClient,
    ControlError,
    FileTransport,
    SerialTransport,
    TcpTransport,
    UdpTransport,
)

FAST = Backoff(initial_s=0.05, cap_s=0.2)


class PoissonSource:
    """Plausible random events at ``rate`` per camera second (stand-in for the Monte Carlo)."""

    def __init__(self, rate: float = 2000.0, seed: int = 0) -> None:
        self.rate, self.rng, self.next_id = rate, np.random.default_rng(seed), 0

    def __call__(self, t0: float, t1: float) -> np.ndarray:
        n = int(self.rng.poisson(self.rate * (t1 - t0)))
        hits = make_hits(self.rng, n) if n else np.zeros(0, HIT_DTYPE)
        if n:
            counts = np.bincount(hits["event"], minlength=n)
            hits["t"] = np.repeat(np.sort(self.rng.uniform(t0, t1, n)), counts)
            hits["event"] += self.next_id
            self.next_id += n
        return hits


def collect(transport, until, timeout: float = 10.0) -> np.ndarray:
    parts, deadline = [], time.monotonic() + timeout
    while time.monotonic() < deadline:
        parts += [b.hits for b in transport.drain()]
        if until(parts):
            break
        time.sleep(0.02)
    return np.concatenate(parts) if parts else np.zeros(0, HIT_DTYPE)


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def reader_threads() -> int:
    return sum(t.name.startswith("polaris-") for t in threading.enumerate())


# ---------------------------------------------------------------------------------- TCP


def test_tcp_stream_with_control_commands(tmp_path):
    sink = TcpSink(0)
    served = tmp_path / "served.plm"
    server = CameraServer(
        PoissonSource(), sink, WallClock(), served_path=served, sync_period_s=0.1
    )
    control = ControlServer(0, on_command=server.on_command)
    server.start()
    tr = TcpTransport(
        "127.0.0.1", sink.port, control_port=control.port, commands=["ResetIndex", "Start"],
        backoff=FAST,
    )  # fmt: skip
    tr.start()
    try:
        assert wait_until(lambda: tr.state == "connected")
        assert wait_until(lambda: server.sync_enabled)
        got = collect(tr, lambda p: sum(x.size for x in p) > 3000)
        assert tr.status().control.startswith("ok")
        server.stop()
        # Every hit served arrives, in order, with the wire's units.
        more = collect(tr, lambda p: got.size + sum(x.size for x in p) >= server.served_hits)
    finally:
        server.stop()
        tr.stop()
        control.close()
        sink.close()
    served_hits, _ = load_hits(served)
    got = np.concatenate([got, more])
    assert got.size == served_hits.size > 3000
    assert_hits_match(got, served_hits)
    assert tr.decoder.stats.sync_records >= 1
    assert tr.decoder.stats.bytes_skipped == 0


def test_control_reply_is_checked():
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)

    def liar():
        conn, _ = listener.accept()
        with conn:
            conn.recv(100)
            conn.sendall(b"Sure thing.\r\n")

    t = threading.Thread(target=liar, daemon=True)
    t.start()
    client = ControlClient("127.0.0.1", listener.getsockname()[1])
    with pytest.raises(ControlError, match=r"unexpected reply 'Sure thing\.'"):
        client.command("Start")
    client.close()
    listener.close()
    with pytest.raises(ValueError, match="unknown control command"):
        TcpTransport("127.0.0.1", 1, control_port=2, commands=["Launch"])


def test_tcp_reconnects_forever_without_leaking():
    # Reserve a port, then nobody listens: connects are refused over and over.
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    threads0, fds0 = reader_threads(), open_fds()
    tr = TcpTransport("127.0.0.1", port, backoff=Backoff(initial_s=0.01, cap_s=0.03))
    tr.start()
    assert wait_until(lambda: tr.connect_failures >= 30)
    assert reader_threads() == threads0 + 1
    # At most the socket of the attempt in flight (+ slack for other threads of the process).
    assert open_fds() <= fds0 + 3
    # The camera comes up: data flows; it goes down and up again several times.
    source = PoissonSource(rate=500.0)
    for cycle in range(4):
        sink = TcpSink(port)
        server = CameraServer(source, sink, WallClock())
        server.start()
        assert wait_until(lambda c=cycle: tr.generation == c + 1), tr.status()
        got = collect(tr, lambda p: sum(x.size for x in p) > 50)
        assert got.size > 50
        server.stop()
        sink.close()
        assert wait_until(lambda: tr.state != "connected")
        assert tr.status().outage_s >= 0.0
    st = tr.status()
    assert st.disconnects == 4 and st.connects == 4
    tr.stop()
    assert not tr.running
    assert reader_threads() == threads0
    assert open_fds() <= fds0 + 2


# ---------------------------------------------------------------------------------- UDP


def test_udp_datagrams_of_whole_records(tmp_path):
    tr = UdpTransport("127.0.0.1", 0, backoff=FAST)
    tr.start()
    assert wait_until(lambda: tr.bound_port)
    served = tmp_path / "served.plm"
    sink = UdpSink("127.0.0.1", tr.bound_port)
    server = CameraServer(PoissonSource(3000.0), sink, WallClock(), served_path=served)
    server.start()
    try:
        collect(tr, lambda p: sum(x.size for x in p) > 2000)
    finally:
        server.stop()
        sink.close()
    wait_until(lambda: tr.decoder.stats.hits >= server.served_hits)
    tr.stop()
    served_hits, _ = load_hits(served)
    # Everything we drained before plus after the stop.
    assert tr.decoder.stats.hits == served_hits.size
    assert tr.decoder.stats.bytes_skipped == 0


def test_split_records_keeps_records_whole():
    hits = make_hits(np.random.default_rng(2), 500)
    data = encode_hits(hits)
    pieces = split_records(data, hits, limit=300)
    assert b"".join(pieces) == data
    assert max(len(p) for p in pieces) <= 300
    for piece in pieces:  # each piece decodes on its own without skipping a byte
        tr = UdpTransport()
        out = tr.decoder.feed(piece)
        assert tr.decoder.buffered == 0 and out.size > 0


# ------------------------------------------------------------------------------- serial


def test_serial_over_a_pty_pair(tmp_path):
    sink = SerialSink("pty", settle_s=0.3)
    served = tmp_path / "served.plm"
    server = CameraServer(PoissonSource(1000.0), sink, WallClock(), served_path=served)
    server.start()
    time.sleep(0.3)  # nobody reads yet: nothing is served
    assert server.served_hits == 0
    tr = SerialTransport(sink.path, 921600, backoff=FAST)
    tr.start()
    try:
        collect(tr, lambda p: sum(x.size for x in p) > 1000)
    finally:
        server.stop()
    wait_until(lambda: tr.decoder.stats.hits >= server.served_hits)
    tr.stop()
    sink.close()
    served_hits, _ = load_hits(served)
    assert served_hits.size > 1000
    assert tr.decoder.stats.hits == served_hits.size
    assert tr.decoder.stats.bytes_skipped == 0


def test_serial_device_missing_is_retried():
    tr = SerialTransport("/dev/does-not-exist-gamma", backoff=Backoff(initial_s=0.01, cap_s=0.02))
    tr.start()
    assert wait_until(lambda: tr.connect_failures >= 5)
    assert "does-not-exist" in tr.status().last_error
    tr.stop()


# --------------------------------------------------------------------------------- file


def test_file_replay_rate_and_loop(tmp_path):
    hits = make_hits(np.random.default_rng(3), 400, t0=50.0)
    path = tmp_path / "rec.plm.gz"
    write_recording(path, hits)
    span = float(hits["t"][-1] - hits["t"][0])  # ~0.4 s
    fast = FileTransport(path, rate=0)
    fast.start()
    got = collect(fast, lambda p: sum(x.size for x in p) >= hits.size, timeout=10)
    fast.stop()
    assert_hits_match(got, hits)
    # rate 2: the replay takes about span/2 and times are on the replay timeline.
    half = FileTransport(path, rate=2.0, loop=True)
    t_start = time.monotonic()
    half.start()
    got = collect(half, lambda p: sum(x.size for x in p) >= 2 * hits.size, timeout=10)
    elapsed = time.monotonic() - t_start
    half.stop()
    assert got.size >= 2 * hits.size
    assert elapsed >= span / 2 * 0.9  # the second lap cannot end before one full lap
    first = got[: hits.size]
    assert np.allclose(first["t"] - first["t"][0], (hits["t"] - hits["t"][0]) / 2.0, atol=1e-9)
    assert np.all(np.diff(got["t"]) >= 0)  # the loop continues the timeline forwards
    assert got["event"][hits.size] > got["event"][hits.size - 1]


def test_file_missing_reports_and_retries(tmp_path):
    tr = FileTransport(tmp_path / "nope.plm", backoff=Backoff(initial_s=0.01, cap_s=0.02))
    tr.start()
    assert wait_until(lambda: tr.connect_failures >= 2)
    assert "nope.plm" in tr.status().last_error and "no such file" in tr.status().last_error
    tr.stop()


# ---------------------------------------------------------------------------- clocks


def test_external_clock_serves_each_elapsed_interval():
    sim_t = {"now": None}
    seen: list[tuple[float, float]] = []

    def source(t0, t1):
        seen.append((t0, t1))
        return PoissonSource(100.0)(t0, t1)

    class NullSink:
        def send(self, data, hits):
            return True

    server = CameraServer(source, NullSink(), ExternalClock(lambda: sim_t["now"]))
    assert server.step() == 0  # no /clock yet
    sim_t["now"] = 100.0
    server.step()
    for t in (100.5, 101.0, 103.0):
        sim_t["now"] = t
        server.step()
    assert seen == [(100.0, 100.5), (100.5, 101.0), (101.0, 103.0)]
    sim_t["now"] = 10.0  # /clock restarted: no interval spans the jump
    server.step()
    sim_t["now"] = 10.25
    server.step()
    assert seen[-1] == (10.0, 10.25)


def test_time_scale_runs_the_camera_clock_faster():
    seen: list[tuple[float, float]] = []

    class NullSink:
        def send(self, data, hits):
            return True

    def source(t0, t1):
        seen.append((t0, t1))
        return PoissonSource(10.0)(t0, t1)

    t_start = time.monotonic()
    server = CameraServer(source, NullSink(), WallClock(time_scale=20.0), period_s=0.02)
    server.start()

    def covered() -> float:
        return seen[-1][1] - seen[0][0] if seen else 0.0

    try:
        assert wait_until(lambda: covered() >= 5.0, timeout=120)
    finally:
        server.stop()
    elapsed = time.monotonic() - t_start
    # Never ahead of the scaled clock, and well ahead of the wall clock (a 1x clock could not
    # cover more than the wall time elapsed), whatever the load made the threads wait.
    assert elapsed < covered() <= 20.0 * elapsed
    assert all(b == c for (_, b), (c, _) in itertools.pairwise(seen))  # no gaps
