"""rosbag2 (MCAP) files and rclpy <-> CDR bridging through rosbags' Jazzy typestore.

rclpy serialises messages to the same CDR bytes (with encapsulation header) that rosbag2 stores, so
recording and replay pass raw bytes through untouched; :func:`deserialize` turns them into rclpy
messages when a command needs to look inside. The typestore is always ``Stores.ROS2_JAZZY``.

A *bag path* is either a rosbag2 directory (``metadata.yaml`` + storage files) or a bare ``.mcap``
file, which ``ros2 bag play`` (Jazzy) and Foxglove open directly.
"""

from __future__ import annotations

import importlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from gamma_loc.atomic_write import atomic_move


class BagError(ValueError):
    """A bag that cannot be opened or read; the message names the file."""


@cache
def typestore():
    return get_typestore(Stores.ROS2_JAZZY)


def msg_class(type_name: str):
    """rclpy message class for 'pkg/msg/Name' (also accepts 'pkg/Name')."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3:
        raise ValueError(f"bad message type name {type_name!r}")
    pkg, kind, name = parts
    try:
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ImportError, AttributeError) as err:
        raise ValueError(f"message type {type_name!r} is not available") from err


def type_name_of(msg_or_cls) -> str:
    """'pkg/msg/Name' of an rclpy message or message class."""
    cls = msg_or_cls if isinstance(msg_or_cls, type) else type(msg_or_cls)
    pkg, kind = cls.__module__.split(".")[:2]
    return f"{pkg}/{kind}/{cls.__name__}"


def serialize(msg) -> bytes:
    from rclpy.serialization import serialize_message

    return serialize_message(msg)


def deserialize(raw: bytes, type_name: str):
    from rclpy.serialization import deserialize_message

    return deserialize_message(bytes(raw), msg_class(type_name))


# --- QoS conversion (rclpy QoSProfile <-> rosbags Qos) ------------------------------------------

_ZERO = QosTime(0, 0)


def qos_to_bag(profile) -> Qos:
    """rosbags Qos for an rclpy QoSProfile (as offered by a publisher)."""

    def dur(d) -> QosTime:
        ns = d.nanoseconds if hasattr(d, "nanoseconds") else 0
        return QosTime(*divmod(int(ns), 1_000_000_000))

    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=dur(profile.deadline),
        lifespan=dur(profile.lifespan),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=dur(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def qos_from_bag(qos: Qos | None, default_depth: int = 10):
    """rclpy QoSProfile for a recorded Qos (reliability and durability kept; depth >= 1)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if qos is None:
        return QoSProfile(depth=default_depth)
    rel = qos.reliability.value
    dur = qos.durability.value
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max(1, qos.depth or default_depth),
        reliability=ReliabilityPolicy(rel if rel in (1, 2) else 1),
        durability=DurabilityPolicy(dur if dur in (1, 2) else 2),
    )


# --- reading ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BagTopic:
    name: str
    type_name: str
    count: int
    qos: Qos | None
    offers: tuple[Qos, ...] = ()  # every recorded publisher's offered QoS


def _open_reader(path: str | os.PathLike) -> Reader:
    p = Path(path)
    if not p.exists():
        raise BagError(f"{p}: no such bag (file or directory)")
    try:
        reader = Reader(p)
        reader.open()
    except Exception as err:
        raise BagError(f"{p}: not a readable rosbag2/MCAP bag ({err})") from err
    return reader


def bag_topics(path: str | os.PathLike) -> list[BagTopic]:
    """Topics of a bag with type, message count and the first offered QoS."""
    reader = _open_reader(path)
    try:
        out = []
        for name, info in reader.topics.items():
            offers = tuple(
                q
                for conn in info.connections
                for q in (getattr(conn.ext, "offered_qos_profiles", None) or [])
            )
            qos = offers[0] if offers else None
            out.append(BagTopic(name, info.msgtype or "", info.msgcount, qos, offers))
        return out
    finally:
        reader.close()


def read_raw(
    path: str | os.PathLike, topics: list[str] | None = None
) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, type name, receive time ns, raw CDR) for each message, in time order."""
    reader = _open_reader(path)
    try:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        try:
            for conn, t_ns, raw in reader.messages(connections=conns):
                yield conn.topic, conn.msgtype, t_ns, raw
        except Exception as err:
            raise BagError(f"{path}: corrupt bag data ({err})") from err
    finally:
        reader.close()


def read_messages(path: str | os.PathLike, topics: list[str] | None = None):
    """(topic, rclpy message, receive time ns) for each message, in time order."""
    for topic, type_name, t_ns, raw in read_raw(path, topics):
        try:
            yield topic, deserialize(raw, type_name), t_ns
        except Exception as err:
            raise BagError(f"{path}: cannot decode a {type_name} on {topic} ({err})") from err


# --- writing ------------------------------------------------------------------------------------


class BagWriter:
    """Write raw CDR or rclpy messages to an MCAP rosbag2.

    ``path`` ending in ``.mcap`` gives a single MCAP file (written in a scratch directory and moved
    into place on close); any other path gives a rosbag2 directory with ``metadata.yaml``.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: already exists")
        self._single = self.path.suffix == ".mcap"
        if self._single:
            self._scratch = Path(tempfile.mkdtemp(prefix=".bag-", dir=self.path.parent or "."))
            self._bagdir = self._scratch / self.path.stem
        else:
            self._scratch = None
            self._bagdir = self.path
        self._writer = Writer(self._bagdir, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._conns: dict[str, object] = {}
        self.count = 0

    def add_topic(self, topic: str, type_name: str, qos=None) -> None:
        """``qos``: None, one profile, or a list of profiles (all publishers' offers); each an
        rclpy QoSProfile or a rosbags Qos."""
        if topic in self._conns:
            return
        listed = qos if isinstance(qos, list | tuple) and not isinstance(qos, Qos) else [qos]
        profiles = [q if isinstance(q, Qos) else qos_to_bag(q) for q in listed if q is not None]
        self._conns[topic] = self._writer.add_connection(
            topic, type_name, typestore=typestore(), offered_qos_profiles=profiles
        )

    def write_raw(self, topic: str, t_ns: int, raw: bytes, type_name: str | None = None) -> None:
        if topic not in self._conns:
            if type_name is None:
                raise ValueError(f"topic {topic} has not been added")
            self.add_topic(topic, type_name)
        self._writer.write(self._conns[topic], int(t_ns), bytes(raw))
        self.count += 1

    def write(self, topic: str, msg, t_ns: int, qos=None) -> None:
        if topic not in self._conns:
            self.add_topic(topic, type_name_of(msg), qos)
        self.write_raw(topic, t_ns, serialize(msg))

    def close(self) -> None:
        if self._writer is None:
            return
        self._writer.close()
        self._writer = None
        if self._single:
            files = sorted(self._bagdir.glob("*.mcap"))
            atomic_move(files[0], self.path)
            shutil.rmtree(self._scratch, ignore_errors=True)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
