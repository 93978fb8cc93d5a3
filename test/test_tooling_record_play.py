"""record -> bag -> play -> echo over real DDS between real processes (loopback, own domain).

A stand-in publisher (test/helpers/tooling_publisher.py) offers events, odometry and latched
sources with the DESIGN.md QoS; ``gamma-loc record`` (started first: it must discover topics
that appear later) writes them to MCAP until Ctrl-C; ``gamma-loc play --rate 2`` replays them
while a second recorder and this test listen; ``gamma-loc echo`` reads the latched sources.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from ros_harness import ConsoleProcess, ros_env, run_cli, spin_until
from rosbags.interfaces import QosDurability, QosReliability

from msg_adapters.bag import bag_topics, read_messages, read_raw
from msg_adapters.events import pointcloud2_to_hits

HELPERS = Path(__file__).parent / "helpers"
sys.path.insert(0, str(HELPERS))
from publish_events import make_hits  # noqa: E402

EVENTS, ODOM, SOURCES = "/gamma_camera/events", "/odom", "/radiation_map/sources"


class Publisher:
    """tooling_publisher.py as a process; ``finish()`` stops it and returns its JSON summary."""

    def __init__(self, seconds: float = 60.0) -> None:
        env = ros_env(
            {"PYTHONPATH": os.pathsep.join([str(HELPERS), os.environ.get("PYTHONPATH", "")])}
        )
        self.proc = subprocess.Popen(
            [sys.executable, str(HELPERS / "tooling_publisher.py"), str(seconds), "20"],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        first = self.proc.stdout.readline()
        assert first.strip() == "ready", first + self.proc.stderr.read()

    def finish(self) -> dict:
        self.proc.send_signal(2)
        out, err = self.proc.communicate(timeout=20)
        assert self.proc.returncode == 0, err
        return json.loads(out.strip().splitlines()[-1])

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


def _tick_of(cloud) -> int:
    """Which publisher tick produced this cloud (its hits are make_hits(40, tick))."""
    energy = pointcloud2_to_hits(cloud)["energy"]
    for tick in range(5000):
        if np.array_equal(energy, make_hits(40, tick)["energy"].astype(np.float32)):
            return tick
    raise AssertionError("cloud matches no publisher tick")


def test_record_play_echo_roundtrip(tmp_path, ros_node):
    from rosgraph_msgs.msg import Clock

    bag, replayed = tmp_path / "run", tmp_path / "replayed.mcap"
    pub = None
    with ConsoleProcess("gamma-loc", ["record", bag]) as rec:
        try:
            pub = Publisher()
            for topic in (EVENTS, ODOM, SOURCES):
                assert rec.wait_for_output(f"recording {topic}", 60), rec.output()

            # While the graph is up: topics lists it with types, echo prints any type.
            # generous discovery time: a loaded CI machine may answer after the default 3 s
            listing = run_cli(["topics", "-v", "--wait", "8"], timeout=40)
            assert listing.returncode == 0, listing.stderr
            lines = {ln.split()[0]: ln for ln in listing.stdout.splitlines()}
            assert "sensor_msgs/msg/PointCloud2" in lines[EVENTS]
            assert "nav_msgs/msg/Odometry" in lines[ODOM]
            assert "transient_local" in lines[SOURCES]
            text = run_cli(["echo", EVENTS, "--once", "--timeout", "20"], timeout=40)
            assert text.returncode == 0, text.stderr
            assert "frame_id: gamma_camera" in text.stdout and "items)" in text.stdout

            spin_until(ros_node, lambda: False, timeout=2.0)  # a few more seconds of data
            published = pub.finish()
        finally:
            if pub is not None:
                pub.kill()
        assert rec.stop() == 0, rec.output()  # Ctrl-C closes the bag cleanly
        assert "wrote" in rec.output(), rec.output()

    # --- the bag: types, offered QoS, every message intact and none missing -------------------
    assert (bag / "metadata.yaml").is_file()
    topics = {t.name: t for t in bag_topics(bag)}
    assert topics[EVENTS].type_name == "sensor_msgs/msg/PointCloud2"
    assert topics[ODOM].type_name == "nav_msgs/msg/Odometry"
    assert topics[SOURCES].type_name == "geometry_msgs/msg/PoseArray"
    assert topics[SOURCES].qos.durability == QosDurability.TRANSIENT_LOCAL
    assert topics[EVENTS].qos.durability == QosDurability.VOLATILE
    assert topics[EVENTS].qos.reliability == QosReliability.RELIABLE
    msgs = {EVENTS: [], ODOM: [], SOURCES: []}
    for topic, msg, _t in read_messages(bag):
        msgs[topic].append(msg)
    ticks = [_tick_of(m) for m in msgs[EVENTS]]
    last_tick = published["counts"][EVENTS] - 1
    assert len(ticks) >= 10 and ticks == list(range(ticks[0], last_tick + 1))
    odom_x = [m.pose.pose.position.x for m in msgs[ODOM]]
    np.testing.assert_allclose(odom_x[-1], 0.1 * last_tick)
    np.testing.assert_allclose(np.diff(odom_x), 0.1, atol=1e-9)
    last_sources = [[p.position.x, p.position.y, p.position.z] for p in msgs[SOURCES][-1].poses]
    assert last_sources == published["last_sources"]
    original = {t: [bytes(raw) for tp, _, _, raw in read_raw(bag) if tp == t] for t in msgs}
    stamps = [t for _, _, t, _ in read_raw(bag)]

    # --- play at rate 2: a second recorder and this test listen ------------------------------
    clock: list[int] = []
    ros_node.create_subscription(
        Clock, "/clock", lambda m: clock.append(m.clock.sec * 10**9 + m.clock.nanosec), 10
    )
    play_args = ["play", bag, "--rate", "2", "--delay", "2", "--linger", "60"]
    # the second recorder must get every message: play once it has subscribed
    play_args += ["--wait-for-subscribers", EVENTS, ODOM, "--wait-timeout", "120"]
    with ConsoleProcess("gamma-loc", ["record", replayed]) as rec2:
        with ConsoleProcess("gamma-loc", play_args) as play:
            assert spin_until(ros_node, lambda: "end of bag" in play.output(), 60), play.output()
            spin_until(ros_node, lambda: False, timeout=1.0)
            echo = run_cli(["echo", SOURCES, "--once", "--json", "--timeout", "20"], timeout=40)
            assert echo.returncode == 0, echo.stderr
            assert play.alive(), play.output()
        assert rec2.stop() == 0, rec2.output()

    # echo saw the original run's last sources (latched, from the player)
    got = json.loads(echo.stdout)
    assert [[p["position"][k] for k in "xyz"] for p in got["poses"]] == published["last_sources"]
    assert got["header"]["frame_id"] == "map"

    # the replay carried the same bytes, in order, at about twice the speed
    again = {t: [bytes(raw) for tp, _, _, raw in read_raw(replayed) if tp == t] for t in msgs}
    assert again[EVENTS] == original[EVENTS]
    assert again[ODOM] == original[ODOM]
    assert again[SOURCES][-1] == original[SOURCES][-1]
    replay_stamps = [t for tp, _, t, _ in read_raw(replayed) if tp in (EVENTS, ODOM)]
    span = (max(stamps) - min(stamps)) / 1e9
    replay_span = (max(replay_stamps) - min(replay_stamps)) / 1e9
    assert 0.3 < replay_span / span < 0.8, (span, replay_span)
    # /clock ran on the bag's time line
    assert clock, "no /clock received"
    assert all(b >= a for a, b in itertools.pairwise(clock))
    assert min(stamps) <= clock[0] and clock[-1] <= max(stamps)
    assert clock[-1] >= max(stamps) - 10**8


def test_bad_bags_and_missing_topics_are_one_line(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "garbage.mcap").write_bytes(b"not an mcap file at all")
    for bag in ("missing", "empty", "garbage.mcap"):
        res = run_cli(["play", tmp_path / bag], timeout=60)
        assert res.returncode == 2, (bag, res.stderr)
        line = res.stderr.strip()
        assert "\n" not in line and bag in line, line
    res = run_cli(["record", tmp_path / "empty", "--duration", "1"], timeout=60)
    assert res.returncode == 2 and "already exists" in res.stderr, res.stderr
    res = run_cli(["echo", "/nobody/publishes/this", "--timeout", "1.5"], timeout=60)
    assert res.returncode == 1, res.stderr
    assert "/nobody/publishes/this" in res.stderr and "\n" not in res.stderr.strip()
