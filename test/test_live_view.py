"""``gamma-loc view``: a voxel cloud on DDS reaches a Foxglove WebSocket client byte-identical.

The client is independent of foxglove-sdk: plain ``websockets`` speaking the published Foxglove
WebSocket protocol (JSON ``serverInfo``/``advertise``/``subscribe``, binary message data: opcode
0x01, u32 subscription id, u64 log time, payload). foxglove-sdk 0.30 negotiates it under the
subprotocol name ``foxglove.sdk.v1`` (the successor of ``foxglove.websocket.v1``, same frames).
"""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import time

import numpy as np
from ros_harness import ConsoleProcess, spin_until

VOXELS = "/radiation_map/voxels"
SUBPROTOCOL = "foxglove.sdk.v1"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _voxel_cloud():
    from gamma_loc.mapping.protocol import voxel_array
    from msg_adapters.pointcloud import array_to_pointcloud2

    rng = np.random.default_rng(7)
    centres = rng.uniform(0.0, 5.0, size=(300, 3))
    probability = rng.uniform(0.5, 1.0, size=300)
    return array_to_pointcloud2(voxel_array(centres, probability), frame_id="map")


async def _receive_topic(url: str, topic: str, deadline: float) -> tuple[dict, bytes]:
    import websockets

    async with websockets.connect(url, subprotocols=[SUBPROTOCOL]) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        channel = None
        while time.monotonic() < deadline:
            raw = await asyncio.wait_for(ws.recv(), timeout=max(0.1, deadline - time.monotonic()))
            if isinstance(raw, bytes):
                if channel is not None and raw[0] == 0x01:
                    (sub_id,) = struct.unpack_from("<I", raw, 1)
                    assert sub_id == 1
                    return channel, raw[1 + 4 + 8 :]
                continue
            op = json.loads(raw)
            if op["op"] == "advertise" and channel is None:
                for ch in op["channels"]:
                    if ch["topic"] == topic:
                        channel = ch
                        wanted = [{"id": 1, "channelId": ch["id"]}]
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": wanted}))
    raise AssertionError(f"no {topic} message before the deadline (channel: {channel})")


def test_voxel_cloud_arrives_byte_identical(ros_node):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import PointCloud2

    from msg_adapters.qos import latched_qos

    cloud = _voxel_cloud()
    pub = ros_node.create_publisher(PointCloud2, VOXELS, latched_qos(1))
    pub.publish(cloud)
    carried: list[bytes] = []  # the CDR that DDS carries, as any subscriber receives it
    ros_node.create_subscription(
        PointCloud2, VOXELS, lambda raw: carried.append(bytes(raw)), latched_qos(1), raw=True
    )
    port = _free_port()
    with ConsoleProcess("gamma-loc", ["view", "--port", str(port)]) as view:
        # keep our publisher discoverable while the bridge starts and subscribes
        assert spin_until(
            ros_node, lambda: pub.get_subscription_count() > 1 or not view.alive(), 90
        ), view.output()[-3000:]
        assert view.alive(), view.output()[-3000:]
        assert spin_until(ros_node, lambda: "serving ws://" in view.output(), 60), view.output()
        deadline = time.monotonic() + 60
        channel, payload = asyncio.run(_receive_topic(f"ws://127.0.0.1:{port}", VOXELS, deadline))
        out = view.output()
    assert channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg", channel
    assert channel["schemaName"] == "sensor_msgs/msg/PointCloud2", channel
    assert "sensor_msgs/PointField[] fields" in channel["schema"], channel["schema"][:300]
    assert spin_until(ros_node, lambda: bool(carried), 30)
    # rclpy's serializer leaves alignment padding uninitialised, so compare with the bytes a
    # DDS subscriber got. Ours is in the publisher's process (no wire): between processes the
    # RTPS payload is padded with zeros to a multiple of 4, after the identical CDR stream.
    pad = len(payload) - len(carried[0])
    assert payload[: len(carried[0])] == carried[0], out[-2000:]
    assert 0 <= pad < 4 and payload[len(carried[0]) :] == b"\0" * pad, pad
    decoded = deserialize_message(payload, PointCloud2)
    assert bytes(decoded.data) == bytes(cloud.data) and decoded.width == 300
    assert [f.name for f in decoded.fields] == [f.name for f in cloud.fields]


def test_view_binds_loopback_by_default():
    port = _free_port()
    with ConsoleProcess("gamma-loc", ["view", "--port", str(port)]) as view:
        assert view.wait_for_output("serving ws://", 90), view.output()[-3000:]
        listening = _listening_addresses(port)
    assert listening and all(a.startswith("127.") for a in listening), listening


def _listening_addresses(port: int) -> list[str]:
    import psutil

    return [
        c.laddr.ip
        for c in psutil.net_connections(kind="tcp")
        if c.laddr and c.laddr.port == port and c.status == psutil.CONN_LISTEN
    ]
