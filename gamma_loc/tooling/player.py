"""Replay a rosbag2 (MCAP or sqlite3) onto DDS with its recorded timing and QoS, plus ``/clock``.

Messages go out as the recorded CDR bytes (raw publish: nothing decoded). Time on ``/clock``
is bag time (the recorded receive stamps), advancing at ``rate`` times wall-clock speed, so
nodes started with ``use_sim_time:=true`` see the original run's time line.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gamma_loc.tooling import qos, types
from gamma_loc.tooling.ros_context import RosSession
from msg_adapters.bag import BagTopic, bag_topics, read_raw

CLOCK_TOPIC = "/clock"
CLOCK_HZ = 40.0  # as ros2 bag play --clock's default


def log(message: str) -> None:
    print(f"[play] {message}", file=sys.stderr, flush=True)


def _depth_unknown(topic: BagTopic) -> bool:
    """A latched topic recorded from the graph: its offers carry no history depth."""
    from rosbags.interfaces import QosDurability, QosHistory

    latched = any(q.durability == QosDurability.TRANSIENT_LOCAL for q in topic.offers)
    known = any(q.history == QosHistory.KEEP_LAST and q.depth > 0 for q in topic.offers)
    return latched and not known


@dataclass
class Player:
    session: RosSession
    path: Path
    topics: list[str] | None = None  # None: every topic in the bag
    rate: float = 1.0
    depth_hints: Mapping[str, int] | None = None
    publishers: dict[str, Any] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        self.bag_topics: list[BagTopic] = bag_topics(self.path)  # BagError names the file
        by_name = {t.name: t for t in self.bag_topics}
        if self.topics is not None:
            missing = [t for t in self.topics if t not in by_name]
            if missing:
                raise LookupError(f"not in the bag: {', '.join(missing)}")
        if self.depth_hints is None and any(_depth_unknown(t) for t in self.bag_topics):
            from gamma_loc.tooling.docs import published_depths

            self.depth_hints = published_depths()
        for topic in self.bag_topics:
            if self.topics is not None and topic.name not in self.topics:
                continue
            if topic.name == CLOCK_TOPIC:
                continue  # we publish our own clock from the bag's time line
            try:
                msg_cls = types.message_class(topic.type_name)
            except types.UnknownTypeError as err:
                log(f"skipping {topic.name}: {err}")
                continue
            profile = qos.publisher_qos(topic.offers, topic.name, self.depth_hints)
            self.publishers[topic.name] = self.session.node.create_publisher(
                msg_cls, topic.name, profile
            )
            self.counts[topic.name] = 0
            log(f"{topic.name} [{topic.type_name}] {topic.count} msgs ({qos.describe(profile)})")
        if not self.publishers:
            raise LookupError("no playable topics")
        # Reliable keep-last 1 matches both rclpy's best-effort /clock subscription and others.
        self.clock = self.session.node.create_publisher(
            Clock, CLOCK_TOPIC, QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
        )
        self._last_clock = -1.0

    def _publish_clock(self, bag_ns: int, force: bool = False) -> None:
        from builtin_interfaces.msg import Time
        from rosgraph_msgs.msg import Clock

        now = time.monotonic()
        if not force and now - self._last_clock < 1.0 / CLOCK_HZ:
            return
        sec, nanosec = divmod(int(bag_ns), 1_000_000_000)
        self.clock.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
        self._last_clock = now

    def _wait_until(self, wall_target: float, bag_of_wall: Any) -> bool:
        """Sleep to ``wall_target`` publishing /clock; False if stopped."""
        while not self.session.stop.is_set():
            now = time.monotonic()
            if now >= wall_target:
                return True
            self._publish_clock(bag_of_wall(now))
            time.sleep(min(wall_target - now, 1.0 / CLOCK_HZ))
        return False

    def delay(self, seconds: float) -> None:
        """Give subscribers time to discover our publishers before the first message."""
        end = time.monotonic() + seconds
        while not self.session.stop.is_set() and time.monotonic() < end:
            self.session.executor.spin_once(timeout_sec=0.05)

    def wait_for_subscribers(self, topics: list[str], timeout: float) -> list[str]:
        """Spin until each of ``topics`` has a subscriber; the ones still without."""
        missing = [t for t in topics if t in self.publishers]

        def ready() -> bool:
            missing[:] = [t for t in missing if self.publishers[t].get_subscription_count() == 0]
            return not missing

        self.session.spin_until(ready, timeout)
        return missing

    def play_once(self) -> bool:
        """One pass through the bag; False if stopped early."""
        start_wall = None
        start_bag = 0

        def bag_of_wall(now: float) -> int:
            return start_bag + int((now - start_wall) * self.rate * 1e9)

        for topic, _type_name, t_ns, raw in read_raw(self.path, list(self.publishers)):
            if start_wall is None:
                start_wall, start_bag = time.monotonic(), t_ns
                self._publish_clock(t_ns, force=True)
            target = start_wall + (t_ns - start_bag) / 1e9 / self.rate
            if not self._wait_until(target, bag_of_wall):
                return False
            self._publish_clock(t_ns, force=True)
            self.publishers[topic].publish(bytes(raw))
            self.counts[topic] += 1
        if start_wall is None:
            raise LookupError("no messages on the selected topics")
        log(f"end of bag ({sum(self.counts.values())} messages published so far)")
        return not self.session.stop.is_set()

    def linger(self, seconds: float) -> None:
        """Keep publishers alive after the last message (latched topics stay readable)."""
        end = time.monotonic() + seconds
        while not self.session.stop.is_set() and time.monotonic() < end:
            self.session.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        for pub in self.publishers.values():
            self.session.node.destroy_publisher(pub)
        self.publishers.clear()
