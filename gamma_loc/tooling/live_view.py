"""The graph's live topics over the Foxglove WebSocket protocol (subprotocol
``foxglove.sdk.v1``, the successor of ``foxglove.websocket.v1``).

Pip installs have no RViz: ``gamma-loc view`` bridges DDS to the Foxglove app instead. Every
topic is forwarded as the CDR bytes that DDS carried (raw subscription, nothing decoded), on a
channel whose schema is the type's ``ros2msg`` definition (from rosbags' Jazzy typestore, the
same text an MCAP recording carries) -- so Foxglove decodes PointCloud2, MarkerArray, Image,
PoseArray, Odometry natively, as it does ``run.mcap``.

Latched topics (transient local: the map, the source table, goals): the bridge keeps the last
message of each and sends it again when a client subscribes, as a late DDS subscriber would get
it. New topics are picked up while running.
"""

from __future__ import annotations

import queue
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from foxglove.websocket import ServerListener

from gamma_loc.tooling import graph, qos, types
from gamma_loc.tooling.ros_context import RosSession

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
DISCOVERY_PERIOD_S = 1.0


def log(message: str) -> None:
    print(f"[view] {message}", file=sys.stderr, flush=True)


def ros2msg_schema(type_name: str) -> bytes:
    """The ``ros2msg`` schema text of a type: its definition, then each dependency's after a
    ``MSG: pkg/Name`` separator (what Foxglove and MCAP's ros2 profile expect)."""
    from msg_adapters.bag import typestore

    text, _md5 = typestore().generate_msgdef(type_name, ros_version=2)
    return text.encode()


class _Listener(ServerListener):
    """Foxglove server callbacks (server thread): queue the subscribed channels' topics."""

    def __init__(self) -> None:
        self.subscribed: queue.SimpleQueue[str] = queue.SimpleQueue()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.subscribed.put(channel.topic)


@dataclass
class LiveView:
    session: RosSession
    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    topics: list[str] | None = None  # None: every topic on the graph
    channels: dict[str, Any] = field(default_factory=dict)
    latched_last: dict[str, bytes] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        import foxglove

        self.context = foxglove.Context()
        self.listener = _Listener()
        self.server = foxglove.start_server(
            name="gamma_loc",
            host=self.host,
            port=self.port,
            context=self.context,
            server_listener=self.listener,
        )
        self.port = self.server.port
        self._skipped: set[str] = set()

    def _wanted(self, name: str) -> bool:
        if self.topics is not None:
            return name in self.topics
        return name not in graph.INFRASTRUCTURE_TOPICS

    def discover(self) -> None:
        """Open a channel and a raw subscription for each new topic with a publisher."""
        for name, type_names in graph.topic_types(self.session.node).items():
            if name in self.channels or name in self._skipped or not self._wanted(name):
                continue
            offers = graph.publisher_offers(self.session.node, name)
            if not offers:
                continue
            self._open(name, type_names[0], offers)

    def _open(self, name: str, type_name: str, offers: list[Any]) -> None:
        import foxglove

        try:
            msg_cls = types.message_class(type_name)
            schema = ros2msg_schema(type_name)
        except (types.UnknownTypeError, KeyError, LookupError) as err:
            log(f"skipping {name}: {err}")
            self._skipped.add(name)
            return
        channel = foxglove.Channel(
            name,
            schema=foxglove.Schema(name=type_name, encoding="ros2msg", data=schema),
            message_encoding="cdr",
            context=self.context,
        )
        profile = qos.subscription_qos(offers, depth=100)
        latched = int(profile.durability) == 1  # TRANSIENT_LOCAL

        def forward(raw: bytes, name: str = name) -> None:
            data = bytes(raw)
            if latched:
                self.latched_last[name] = data
            channel.log(data, log_time=time.time_ns())
            self.counts[name] = self.counts.get(name, 0) + 1

        self.session.node.create_subscription(msg_cls, name, forward, profile, raw=True)
        self.channels[name] = channel
        self.counts.setdefault(name, 0)
        log(f"{name} [{type_name}] ({qos.describe(profile)})")

    def resend_latched(self) -> None:
        """A client subscribed: give it the latched topics' last message now."""
        while True:
            try:
                name = self.listener.subscribed.get_nowait()
            except queue.Empty:
                return
            last = self.latched_last.get(name)
            if last is not None and name in self.channels:
                self.channels[name].log(last, log_time=time.time_ns())

    def run(self, duration: float | None = None) -> None:
        """Spin until stopped (or ``duration`` s): discovery, forwarding, latched re-sends."""
        end = None if duration is None else time.monotonic() + duration
        next_discovery = 0.0
        while not self.session.stop.is_set():
            now = time.monotonic()
            if end is not None and now >= end:
                return
            if now >= next_discovery:
                self.discover()
                next_discovery = now + DISCOVERY_PERIOD_S
            self.resend_latched()
            self.session.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        for channel in self.channels.values():
            channel.close()
        self.server.stop()


def normalise(topics: Iterable[str] | None) -> list[str] | None:
    return None if not topics else [t if t.startswith("/") else f"/{t}" for t in topics]
