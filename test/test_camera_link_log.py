"""The camera link on the console: polaris.link_log (pure) and ``gamma-loc up --tcp
127.0.0.1:1`` (nothing listens): a warning with the reason, repeated while it keeps retrying."""

from __future__ import annotations

import re
import time
from dataclasses import replace

import pytest
from ros_harness import ConsoleProcess

from gamma_loc.polaris.codec import DecoderStats
from gamma_loc.polaris.link_log import INFO, WARNING, LinkLog
from gamma_loc.polaris.transport import TransportStatus

DOWN = TransportStatus(
    kind="tcp",
    endpoint="tcp://127.0.0.1:1",
    state="connecting",
    generation=0,
    connects=0,
    disconnects=0,
    connect_failures=0,
    bytes_received=0,
    dropped_hits=0,
    queue_depth=0,
    queue_capacity=8,
    last_error="",
    seconds_since_data=None,
    outage_s=0.0,
    control="",
    decoder=DecoderStats(),
)


def test_never_connected_warns_at_the_first_failure_then_every_10_s_with_the_retries():
    log = LinkLog(first_warning_s=2.0, every_s=10.0)
    assert log.update(DOWN, 0.0) == []  # still connecting, no failure yet
    refused = replace(DOWN, connect_failures=1, last_error="[Errno 111] Connection refused")
    ((level, line),) = log.update(refused, 1.0)
    assert level == WARNING and "not connected yet" in line and "1 retries" in line
    assert "Connection refused" in line and "still retrying" in line
    assert log.update(replace(refused, connect_failures=5), 5.0) == []  # throttled
    ((level, line),) = log.update(replace(refused, connect_failures=9), 11.0)
    assert level == WARNING and "9 retries" in line and "for 11.0 s" in line


def test_connect_drop_and_reconnect_each_get_a_line():
    log = LinkLog()
    log.update(DOWN, 0.0)
    up = replace(DOWN, state="connected", connects=1, generation=1, connect_failures=2)
    ((level, line),) = log.update(up, 3.0)
    assert level == INFO and "connected (generation 1" in line and "2 failed attempts" in line
    assert log.update(up, 4.0) == []
    lost = replace(up, state="disconnected", disconnects=1, last_error="reset by peer")
    ((level, line),) = log.update(lost, 5.0)
    assert level == WARNING and "link lost: reset by peer" in line
    back = replace(lost, state="connected", connects=2, generation=2, connect_failures=3)
    ((level, line),) = log.update(back, 6.5)
    assert level == INFO and "reconnected (generation 2" in line and "1 failed attempts" in line
    # a flap between two snapshots still shows as a reconnect
    flap = replace(back, connects=3, disconnects=2, generation=3)
    assert [lv for lv, _ in log.update(flap, 7.0)] == [INFO]


@pytest.mark.ros
def test_up_tcp_to_a_closed_port_warns_and_keeps_retrying():
    args = ["up", "--tcp", "127.0.0.1:1", "--no-planner", "--fresh"]
    with ConsoleProcess("gamma-loc", args) as up:
        assert up.wait_for_output("no port P-1 for the control port", 60), up.output()[-3000:]
        assert up.wait_for_output("not connected yet", 120), up.output()[-3000:]
        pattern = r"tcp://127\.0\.0\.1:1: not connected yet for [\d.]+ s, (\d+) retries"
        assert up.wait_for_output("Connection refused", 60), up.output()[-3000:]

        def retries() -> list[int]:
            return [int(m) for m in re.findall(pattern, up.output())]

        first = retries()[0]
        # the next throttled warning, with more retries: it kept trying
        deadline = time.monotonic() + 120
        while len(retries()) < 2 and up.alive() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert len(retries()) >= 2, up.output()[-3000:]
        assert retries()[-1] > first
        assert up.alive()
        up.stop()
