"""Faults on the camera link, with real processes on loopback.

``gamma-loc sim-camera`` (or a pty camera in this process) -> fault injector (this process) ->
``camera_driver`` process -> this test's subscriber. The injectors log exactly what they let
through; each test lines the driver's events up against that log (event keys: every hit's
position in um and energy in eV, as on the wire) to show what was lost and that nothing was
invented, altered or doubled, and checks that the driver lived through it and said so on
``/diagnostics``.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from helpers.faults_net import TcpFaultProxy, UdpFaultRelay, event_keys, event_records
from helpers.faults_ros import (
    DriverWatch,
    driver,
    free_port,
    hits_keys,
    match_events,
    runs,
    wire_key,
)
from helpers.faults_serial import PtyCamera
from ros_harness import ConsoleProcess

from gamma_loc.listmode import HIT_DTYPE
from gamma_loc.polaris.codec import DecoderConfig, encode_hits, encode_sync

pytestmark = pytest.mark.ros

SCENARIO = """\
bounds: [[0.0, 0.0, 0.0], [6.0, 6.0, 3.0]]
sources:
  - {isotope: Cs-137, activity_uCi: 1500.0, position: [2.0, 1.0, 1.0]}
background_cps: 5.0
"""


BACK_TOLERANCE_S = DecoderConfig().time_back_tolerance_s


@pytest.fixture
def scenario(tmp_path):
    path = tmp_path / "scenario.yaml"
    path.write_text(SCENARIO)
    return path


def sim_camera(scenario, *args) -> ConsoleProcess:
    return ConsoleProcess(
        "gamma-loc", ["sim-camera", "--scenario", str(scenario), "--pose", "1,1,0.5", *args]
    )


def expected_keys(records_per_connection: list[list[bytes]]) -> tuple[list, list[int]]:
    """Event keys of everything let through, and the index where each connection starts."""
    keys, starts = [], []
    for records in records_per_connection:
        starts.append(len(keys))
        keys += [wire_key(k) for k in event_keys(b"".join(records))]
    return keys, starts


def received_keys(watch: DriverWatch) -> list:
    return hits_keys(watch.hits())


def imager_records(ros_node) -> list[dict[str, str]]:
    from diagnostic_msgs.msg import DiagnosticArray

    from gamma_loc.nodes.common import latched_qos
    from msg_adapters.dwell import dwell_statuses

    records: list[dict[str, str]] = []

    def on_record(msg) -> None:
        records.extend({kv.key: kv.value for kv in s.values} for s in dwell_statuses(msg))

    ros_node.create_subscription(DiagnosticArray, "/gamma_camera/dwell", on_record, latched_qos())
    return records


def rec_summary(records: list[dict[str, str]]) -> str:
    if not records:
        return "none"
    r = records[0]
    span = float(r["end"]) - float(r["start"])
    return f"{r['dwell_id']}: {span:.2f} s, {r['imaged_events']} cones"


def test_tcp_connection_reset_twice_reconnects_and_loses_only_what_was_in_flight(
    ros_node, scenario
):
    """... and the imager's dwell running through the resets completes."""
    port, cport = free_port(), free_port()
    watch = DriverWatch(ros_node)
    records = imager_records(ros_node)
    imager_args = ["-p", "assume_static:=true", "-p", "min_cones:=300", "-p", "settle_time:=0.2"]
    drops: list[float] = []
    with sim_camera(scenario, "--tcp", port, "--control-port", cport) as sim:
        assert sim.wait_for_output("serving tcp", 30), sim.output()
        with (
            TcpFaultProxy(("127.0.0.1", port), paused=True) as proxy,
            driver(f"port:={proxy.port}", f"control_port:={cport}", "reconnect_max_s:=0.3") as drv,
            ConsoleProcess("mlem_imager", ["--ros-args", *imager_args]) as imager,
        ):
            assert watch.wait_for_driver(), drv.output()
            assert watch.spin(lambda: ros_node.count_subscribers("/gamma_camera/events") > 1, 30)
            watch.spin(lambda: False, 1.0)  # the imager's subscription matched too
            proxy.resume()
            for n_conn in (1, 2):
                target = watch.n_hits() + 600
                assert watch.spin(lambda t=target: watch.n_hits() > t, 30), drv.output()
                assert len(proxy.connections) == n_conn
                drops.append(time.time())
                assert proxy.drop(), "the proxy did not reset the connection"
            target = watch.n_hits() + 600
            assert watch.spin(lambda: watch.n_hits() > target, 30), drv.output()
            assert watch.spin(lambda: bool(records), 30), imager.output()
            assert imager.alive(), imager.output()
            # Stop the camera side cleanly (no reset): every byte sent must arrive.
            proxy.stop_listening()
            sim.stop()
            assert watch.spin(lambda: proxy.live() is None, 60)
            watch.wait_quiet()
            assert watch.spin(lambda: watch.last().get("disconnects") == "3", 60), watch.last()
            diag = watch.last()
            assert drv.alive(), drv.output()
        assert drv.proc.returncode == 0, drv.output()  # a clean exit, not a crash

    assert [c.how for c in proxy.connections] == ["dropped", "dropped", "upstream closed"]
    assert diag["generation"] == "3" and diag["connects"] == "3", diag
    assert diag["dropped_hits"] == "0", diag

    expected, starts = expected_keys([c.records for c in proxy.connections])
    m = match_events(received_keys(watch), expected)
    assert not m.unknown and m.duplicates == 0 and m.in_order, m
    # Only the tail of each reset connection may be lost: the bytes in flight at the reset.
    lost_runs = runs(m.missing)
    for first, last in lost_runs:
        ends = [s - 1 for s in starts[1:]]
        assert last in ends, (lost_runs, starts)
        assert last - first < 200, (lost_runs, starts)
    print(
        f"\ntcp resets: 2 resets, {m.expected} events let through, {len(m.missing)} lost "
        f"(in flight), {len(m.unknown)} invented, {m.duplicates} doubled; driver generation "
        f"{diag['generation']}; dwell {rec_summary(records)}"
    )
    assert len(lost_runs) <= 2
    assert m.expected - len(m.missing) == m.received > 1000
    # The dwell that was running when the link went down completed with all its cones.
    rec = records[0]
    assert float(rec["start"]) < drops[0] < float(rec["end"]), (rec, drops)
    assert int(rec["imaged_events"]) >= 270  # min_cones 300, less the few MLEM drops


def test_garbage_spliced_into_the_tcp_stream_is_skipped_and_counted(ros_node, scenario):
    port, cport = free_port(), free_port()
    watch = DriverWatch(ros_node)
    args = ["--tcp", port, "--control-port", cport, "--sync-period", "0.2"]
    with sim_camera(scenario, *args) as sim:
        assert sim.wait_for_output("serving tcp", 30), sim.output()
        with (
            TcpFaultProxy(("127.0.0.1", port), garbage_every=5, seed=7, paused=True) as proxy,
            driver(f"port:={proxy.port}", f"control_port:={cport}", "reconnect_max_s:=0.3") as drv,
        ):
            assert watch.wait_for_driver(), drv.output()
            proxy.resume()
            assert watch.spin(lambda: watch.n_hits() > 3000, 40), drv.output()
            proxy.stop_listening()
            sim.stop()
            assert watch.spin(lambda: proxy.live() is None, 60)
            watch.wait_quiet()
            assert watch.spin(lambda: watch.last().get("disconnects") == "1", 60), watch.last()
            diag = watch.last()
            assert drv.alive(), drv.output()

    (conn,) = proxy.connections
    assert conn.garbage_bursts > 100
    expected, _ = expected_keys([conn.records])
    m = match_events(received_keys(watch), expected)
    # Garbage never turns into events, nothing is doubled or reordered ...
    assert not m.unknown and m.duplicates == 0 and m.in_order, m
    # ... and the records around it survive. A forged sync record can swallow the record after
    # a burst (see test_badinput_stream.py); that costs at most a few events per hundred bursts.
    print(
        f"\ngarbage: {conn.garbage_bursts} bursts, {conn.garbage_bytes} bytes spliced into "
        f"{len(conn.records)} records; driver skipped {diag['bytes_skipped']} bytes; "
        f"{len(m.missing)} of {m.expected} events lost, {len(m.unknown)} invented"
    )
    assert len(m.missing) <= 4 + conn.garbage_bursts // 100, (len(m.missing), conn.garbage_bursts)
    assert int(diag["bytes_skipped"]) >= conn.garbage_bytes, (diag, conn.garbage_bytes)
    assert int(diag["published_hits"]) == watch.n_hits()
    assert int(diag["sync_records"]) > 0
    assert diag["generation"] == "1", diag  # garbage is not a reason to reconnect


def test_udp_datagrams_lost_reordered_and_duplicated(ros_node, scenario):
    udp_port = free_port(udp=True)
    watch = DriverWatch(ros_node)
    with (
        UdpFaultRelay(
            ("127.0.0.1", udp_port), loss=0.1, duplicate=0.1, reorder=0.15, seed=3
        ) as relay,
        driver("transport:=udp", f"udp_port:={udp_port}") as drv,
    ):
        assert watch.wait_for_driver(), drv.output()
        assert watch.spin(lambda: watch.last().get("state") == "connected", 60), drv.output()
        with sim_camera(scenario, "--udp", f"127.0.0.1:{relay.port}", "--duration", "4") as sim:
            assert watch.spin(lambda: not sim.alive(), 40), sim.output()
        watch.wait_quiet()
        assert drv.alive(), drv.output()
        diag = watch.last()
    assert relay.received > 40, sim.output()
    assert relay.lost and relay.duplicated and relay.reordered
    unique: list[bytes] = []
    seen: set[bytes] = set()
    for d in relay.delivered:
        if d not in seen:
            seen.add(d)
            unique.append(d)
    # What reached the driver, each datagram once, in delivery order, and how late each event
    # came: how far its time lies behind the newest event delivered before it.
    expected, lateness, newest = [], [], -np.inf
    for d in unique:
        events = event_records(d)
        for t, k in events:
            expected.append(wire_key(k))
            lateness.append(newest - t)
        newest = max([newest, *(t for t, _ in events)])
    received = received_keys(watch)
    m = match_events(received, expected)
    assert not m.unknown, m
    # A datagram held back arrives late; its records are kept while within the decoder's
    # tolerance for time running backwards (0.1 s), and only then may be dropped.
    print(
        f"\nudp: {relay.received} datagrams, {len(relay.lost)} lost, {relay.duplicated} "
        f"doubled, {relay.reordered} held back; {m.expected} events delivered, {m.received} "
        f"published, {len(m.missing)} missing, {m.duplicates} doubled; driver dropped "
        f"{diag.get('duplicate_datagrams')} duplicate datagrams"
    )
    late = [i for i in m.missing if lateness[i] <= BACK_TOLERANCE_S - 1e-3]
    assert not late, f"{len(late)} events of delivered datagrams not published, e.g. {late[:5]}"
    assert len(m.missing) <= 0.02 * m.expected
    # A datagram the network doubled is one measurement, not two.
    assert m.duplicates == 0, (
        f"{m.duplicates} events published twice ({relay.duplicated} datagrams duplicated)"
    )
    assert int(diag["bytes_skipped"]) == 0, diag
    assert int(diag["duplicate_datagrams"]) >= relay.duplicated, diag


def _serial_stream(n_events: int, rate: float, t0: float = 50.0) -> bytes:
    """Whole records of plausible events ``1/rate`` s apart, with a sync record every 100."""
    rng = np.random.default_rng(21)
    counts = rng.integers(1, 4, n_events)
    hits = np.zeros(int(counts.sum()), HIT_DTYPE)
    hits["event"] = np.repeat(np.arange(n_events), counts)
    hits["t"] = np.repeat(t0 + np.arange(n_events) / rate, counts)
    for k, half in (("x", 0.0099), ("y", 0.0099), ("z", 0.0074)):
        hits[k] = rng.uniform(-half, half, hits.size)
    hits["energy"] = rng.uniform(30.0, 1500.0, hits.size)
    hits["detector"] = rng.integers(0, 4, hits.size)
    out = b""
    for k in range(0, n_events, 100):
        part = hits[(hits["event"] >= k) & (hits["event"] < k + 100)]
        out += encode_sync(round(part["t"][0] * 1e8), index=k // 100) + encode_hits(part)
    return out


def test_serial_adapter_pulled_and_plugged_back(ros_node, tmp_path):
    link = tmp_path / "ttyPOLARIS"
    watch = DriverWatch(ros_node)
    rate = 400.0
    with (
        PtyCamera(link, _serial_stream(3000, rate), rate=rate) as cam,
        driver("transport:=serial", f"serial_device:={link}", "reconnect_max_s:=0.3") as drv,
    ):
        assert watch.wait_for_driver(), drv.output()
        cam.plug()
        assert watch.spin(lambda: watch.n_hits() > 500, 30), drv.output()
        cam.unplug()  # mid-stream: the writer is still writing
        t_pull = time.monotonic()
        assert watch.spin(lambda: any(t > t_pull and lvl == 2 for t, lvl, _ in watch.diags), 60), (
            drv.output()
        )
        outage = [d for t, lvl, d in watch.diags if t > t_pull and lvl == 2][-1]
        assert outage["state"] in ("disconnected", "connecting"), outage
        assert "serial" in outage["last_error"] or "No such file" in outage["last_error"]
        time.sleep(0.5)  # the device stays away for a while
        cam.plug()  # a new pty behind the same link, like a re-enumerated adapter
        n_before = watch.n_hits()
        assert watch.spin(lambda: watch.n_hits() > n_before + 500, 30), drv.output()
        assert watch.spin(
            lambda: watch.last().get("generation") == "2" and watch.diags[-1][1] == 0, 10
        ), drv.output()
        cam.unplug()
        watch.wait_quiet()
        assert drv.alive(), drv.output()

    expected, starts = expected_keys(cam.sessions)
    m = match_events(received_keys(watch), expected)
    assert not m.unknown and m.duplicates == 0 and m.in_order, m
    print(
        f"\nserial: 2 plug sessions, {len(expected)} events written, {len(m.missing)} lost "
        f"(in the line when pulled), {len(m.unknown)} invented, {m.duplicates} doubled"
    )
    # Lost: at most what was in the line when each adapter was pulled.
    for first, last in runs(m.missing):
        assert last in (starts[1] - 1, len(expected) - 1), (runs(m.missing), starts)
        assert last - first < 100
    assert len(cam.sessions) == 2 and all(len(s) > 150 for s in cam.sessions)
