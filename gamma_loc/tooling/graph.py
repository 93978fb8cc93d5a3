"""What the ROS graph offers: topics, their types and their publishers' QoS.

A freshly created node knows nothing of the graph until discovery has run (about a second on
loopback), so listing waits until the topic set stops changing.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from gamma_loc.tooling.ros_context import RosSession

# Infrastructure every rclpy node publishes; recorded or listed only when named explicitly.
INFRASTRUCTURE_TOPICS = frozenset({"/rosout", "/parameter_events"})


@dataclass(frozen=True)
class TopicInfo:
    name: str
    types: tuple[str, ...]
    publishers: int
    subscribers: int

    @property
    def type_name(self) -> str:
        return self.types[0]


def topic_types(node: Any) -> dict[str, tuple[str, ...]]:
    return {name: tuple(types) for name, types in node.get_topic_names_and_types()}


def publisher_offers(node: Any, topic: str) -> list[Any]:
    """The QoS profiles that the topic's publishers (other than ``node``) offer."""
    own = node.get_fully_qualified_name()
    offers = []
    for info in node.get_publishers_info_by_topic(topic):
        name = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
        if name != own:
            offers.append(info.qos_profile)
    return offers


def topic_infos(node: Any, include_infrastructure: bool = False) -> list[TopicInfo]:
    infos = []
    for name, types in sorted(topic_types(node).items()):
        if not include_infrastructure and name in INFRASTRUCTURE_TOPICS:
            continue
        infos.append(
            TopicInfo(
                name=name,
                types=types,
                publishers=node.count_publishers(name),
                subscribers=node.count_subscribers(name),
            )
        )
    return infos


def wait_for_discovery(
    session: RosSession, min_wait: float = 1.0, settle: float = 0.5, max_wait: float = 5.0
) -> dict[str, tuple[str, ...]]:
    """Spin until the topic set has been unchanged for ``settle`` s (after ``min_wait`` s)."""
    start = time.monotonic()
    last = topic_types(session.node)
    changed = start
    while not session.stop.is_set():
        now = time.monotonic()
        if now - start >= max_wait or (now - start >= min_wait and now - changed >= settle):
            break
        session.spin_for(0.1)
        current = topic_types(session.node)
        if current != last:
            last, changed = current, time.monotonic()
    return last


def wait_for_publisher(session: RosSession, topic: str, timeout: float | None) -> str | None:
    """Spin until ``topic`` has a publisher; its type name, or None on timeout/stop."""
    found: list[str] = []

    def check() -> bool:
        types = topic_types(session.node).get(topic)
        if types and publisher_offers(session.node, topic):
            found.append(types[0])
            return True
        return False

    session.spin_until(check, timeout, step=0.1)
    return found[0] if found else None


def absent_topic_warning(session: RosSession, topic: str, timeout: float = 5.0) -> str | None:
    """After up to ``timeout`` s of discovery, a warning if ``topic`` is not on the graph (most
    often a typo), naming the closest topics that are; None once it is there."""
    import difflib

    if session.spin_until(lambda: topic in topic_types(session.node), timeout, step=0.1):
        return None
    if session.stop.is_set():
        return None
    known = topic_types(session.node)
    close = difflib.get_close_matches(topic, sorted(known), n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    return f"warning: {topic} is not on the graph (yet){hint} waiting for it"
