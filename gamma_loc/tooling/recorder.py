"""Record topics from DDS into a rosbag2 MCAP, bytes untouched.

Each topic gets a *raw* subscription (rclpy hands over the serialized CDR, so nothing is
decoded or re-encoded) with a QoS adapted to what its publishers offer; their offered QoS go
into the bag so that ``ros2 bag play`` / ``gamma-loc play`` republish with the same policies.
The graph is polled while recording, so topics that appear later are picked up too.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gamma_loc.tooling import graph, qos, types
from gamma_loc.tooling.ros_context import RosSession
from msg_adapters.bag import BagWriter

GRAPH_POLL_S = 0.5


def log(message: str) -> None:
    print(f"[record] {message}", file=sys.stderr, flush=True)


@dataclass
class RecordedTopic:
    name: str
    type_name: str
    subscription: Any
    count: int = 0
    size: int = 0


@dataclass
class Recorder:
    session: RosSession
    path: Path
    topics: list[str] | None = None  # None: every topic except ROS infrastructure
    exclude: frozenset[str] = frozenset()  # never these (the demo's own /clock)
    clock: Callable[[], int] = time.time_ns  # log time of a message, ns (the demo: sim time)
    verbose: bool = True  # log each topic as it is picked up
    recorded: dict[str, RecordedTopic] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)  # topic -> why (reported once)

    def __post_init__(self) -> None:
        self.writer = BagWriter(self.path)  # BagError if it exists: before any subscription

    def wanted(self, topic: str) -> bool:
        if topic in self.exclude:
            return False
        if self.topics is not None:
            return topic in self.topics
        return topic not in graph.INFRASTRUCTURE_TOPICS

    def discover(self) -> None:
        """Subscribe to wanted topics that now have a publisher."""
        node = self.session.node
        for name, type_names in graph.topic_types(node).items():
            if name in self.recorded or name in self.skipped or not self.wanted(name):
                continue
            offers = graph.publisher_offers(node, name)
            if not offers:
                continue  # only subscribers so far: no offer to adapt to yet
            self._subscribe(name, type_names, offers)

    def _subscribe(self, name: str, type_names: Iterable[str], offers: list[Any]) -> None:
        type_names = list(type_names)
        type_name = type_names[0]
        if len(type_names) > 1 and self.verbose:
            log(f"{name} has several types {type_names}; recording {type_name}")
        try:
            msg_cls = types.message_class(type_name)
            types.ensure_in_typestore(type_name)
        except types.UnknownTypeError as err:
            self.skipped[name] = str(err)
            log(f"skipping {name}: {err}")
            return
        self.writer.add_topic(name, type_name, offers)
        entry = RecordedTopic(name, type_name, None)

        def on_message(raw: bytes) -> None:
            self.writer.write_raw(name, self.clock(), raw)
            entry.count += 1
            entry.size += len(raw)

        entry.subscription = self.session.node.create_subscription(
            msg_cls, name, on_message, qos.subscription_qos(offers), raw=True
        )
        self.recorded[name] = entry
        if self.verbose:
            log(f"recording {name} [{type_name}] ({qos.describe(offers[0])})")

    def run(self, duration: float | None = None) -> None:
        """Record until ``duration`` seconds have passed or the session is stopped."""
        start = time.monotonic()
        next_poll = start
        while not self.session.stop.is_set():
            now = time.monotonic()
            if duration is not None and now - start >= duration:
                break
            if now >= next_poll:
                self.discover()
                next_poll = now + GRAPH_POLL_S
            step = 0.05 if duration is None else max(0.0, min(0.05, start + duration - now))
            self.session.executor.spin_once(timeout_sec=step)

    def close(self) -> None:
        for entry in self.recorded.values():
            if entry.subscription is not None:
                self.session.node.destroy_subscription(entry.subscription)
                entry.subscription = None
        self.writer.close()

    def summary(self) -> dict[str, Any]:
        return {
            "bag": str(self.path),
            "topics": {
                t.name: {"type": t.type_name, "messages": t.count, "bytes": t.size}
                for t in self.recorded.values()
            },
            "skipped": dict(self.skipped),
        }
