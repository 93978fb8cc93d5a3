"""``camera_driver``: the Polaris list-mode stream in, ``/gamma_camera/events`` out.

A thin shell around :mod:`gamma_loc.polaris`: the transport's reader thread connects, reads and
decodes; this node drains its bounded queue every ``publish_period``, maps camera ticks to ROS
time (:class:`gamma_loc.polaris.timebase.TimeMapper`, on the node clock, so ``use_sim_time``
works), and publishes one events cloud per period plus ``/diagnostics`` once a second.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from gamma_loc.nodes.common import (
    ParamSpec,
    TopicSpec,
    declare_parameters,
    parameter_rejected,
    reliable_qos,
    run_node,
)
from gamma_loc.polaris.link_log import LinkLog
from gamma_loc.polaris.timebase import TimeMapper
from gamma_loc.polaris.transport import TransportStatus
from msg_adapters.events import hits_to_pointcloud2

TRANSPORTS = ("tcp", "udp", "serial", "file")


def _nonzero(v: float) -> str | None:
    return None if v != 0 else "must be non-zero (negative flips the axis)"


def _energy_range(v: list) -> str | None:
    return None if v[0] < v[1] else f"low end {v[0]} must be below high end {v[1]}"


def _commands(v: list) -> str | None:
    from gamma_loc.polaris.transport import CONTROL_REPLIES

    bad = [c for c in v if c not in CONTROL_REPLIES]
    return f"unknown command(s) {bad}; known: {', '.join(CONTROL_REPLIES)}" if bad else None


PARAMETERS = [
    ParamSpec("transport", "tcp", "where the stream comes from", choices=TRANSPORTS),
    ParamSpec("host", "127.0.0.1", "camera address (tcp)"),
    ParamSpec("port", 11503, "camera data port (tcp)", (1, 65535)),
    ParamSpec("control_port", 11502, "camera control port (tcp); 0 = do not use it", (0, 65535)),
    ParamSpec(
        "control_commands",
        ["Start"],
        "control-port commands sent after each connect (Start, Stop, ResetIndex); 'Stop' is "
        "sent on the way out after 'Start'",
        check=_commands,
    ),
    ParamSpec("udp_bind", "127.0.0.1", "address to receive datagrams on (udp); 0.0.0.0 = all"),
    ParamSpec("udp_port", 11503, "port to receive datagrams on (udp)", (1, 65535)),
    ParamSpec("serial_device", "/dev/ttyUSB0", "serial device (serial)"),
    ParamSpec("baudrate", 921600, "serial line speed (serial)", (300, 12_000_000)),
    ParamSpec("file", "", "recording to replay, .plm or .plm.gz (file)"),
    ParamSpec("rate", 1.0, "replay speed (file); 0 = as fast as possible", (0.0, 1000.0)),
    ParamSpec("loop", False, "restart the recording at its end (file)"),
    ParamSpec("frame_id", "gamma_camera", "frame of the events cloud"),
    ParamSpec("publish_period", 0.1, "seconds between event batches", (0.001, 10.0)),
    ParamSpec(
        "z_unit",
        1e-6,
        "metres per raw z count (1e-9 for nm; negative flips)",
        (-1.0, 1.0),
        check=_nonzero,
    ),
    ParamSpec(
        "origin_offset",
        [0.0, 0.0, 0.0],
        "added to raw positions (m) so that the origin is the crystal centre",
        (-1.0, 1.0),
        length=3,
    ),
    ParamSpec(
        "energy_range_kev",
        [1.0, 4000.0],
        "hits outside are rejected",
        (0.0, 100000.0),
        length=2,
        check=_energy_range,
    ),
    ParamSpec("position_margin", 0.001, "tolerance outside the crystal (m)", (0.0, 0.1)),
    ParamSpec("queue_size", 512, "batches the reader thread may queue", (1, 100000)),
    ParamSpec("reconnect_max_s", 5.0, "cap of the reconnect backoff (s)", (0.05, 300.0)),
    ParamSpec(
        "resync_threshold",
        2.0,
        "re-anchor the tick->ROS time offset when a record maps further off than this (s)",
        (0.01, 3600.0),
    ),
    ParamSpec("diagnostics_period", 1.0, "seconds between /diagnostics", (0.05, 60.0)),
]

TOPICS = [
    TopicSpec(
        "/gamma_camera/events",
        "sensor_msgs/msg/PointCloud2",
        "pub",
        "one point per interaction: x y z (m) energy (keV) event t (s after header.stamp)",
        "reliable, depth 100",
    ),
    TopicSpec(
        "/diagnostics",
        "diagnostic_msgs/msg/DiagnosticArray",
        "pub",
        "connection state, rates, decoder counters, queue depth",
    ),
]


def build_transport(p: dict, clock):
    """Transport from the node's parameter values (kept separate so tests can call it)."""
    from gamma_loc.polaris.codec import DecoderConfig
    from gamma_loc.polaris.transport import Backoff, make_transport

    ox, oy, oz = p["origin_offset"]
    cfg = DecoderConfig(
        z_unit=p["z_unit"],
        offset_x=ox,
        offset_y=oy,
        offset_z=oz,
        margin=p["position_margin"],
        energy_min_kev=p["energy_range_kev"][0],
        energy_max_kev=p["energy_range_kev"][1],
    )
    return make_transport(
        p["transport"],
        host=p["host"],
        port=p["port"],
        control_port=p["control_port"],
        control_commands=list(p["control_commands"]),
        udp_bind=p["udp_bind"],
        udp_port=p["udp_port"],
        serial_device=p["serial_device"],
        baudrate=p["baudrate"],
        file=p["file"],
        rate=p["rate"],
        loop=p["loop"],
        decoder_config=cfg,
        queue_size=p["queue_size"],
        backoff=Backoff(cap_s=p["reconnect_max_s"]),
        clock=clock,
    )


def link_health(st: TransportStatus) -> tuple[int, str]:
    """(diagnostic level, message) of the camera link."""
    if st.state == "finished":
        return DiagnosticStatus.OK, "replay finished"
    if st.state != "connected":
        return (
            DiagnosticStatus.ERROR,
            f"{st.state} for {st.outage_s:.1f} s: {st.last_error or 'no camera yet'}",
        )
    if st.seconds_since_data is None or st.seconds_since_data > 5.0:
        return DiagnosticStatus.WARN, "connected, no data"
    if st.control.startswith("error"):
        return DiagnosticStatus.WARN, f"streaming; control port {st.control}"
    if st.dropped_hits:
        return DiagnosticStatus.WARN, "streaming; queue overflowed"
    return DiagnosticStatus.OK, "streaming"


def link_values(st: TransportStatus) -> dict[str, object]:
    """The link's counters as diagnostic key/values (the node adds rates and its own)."""
    since = "" if st.seconds_since_data is None else f"{st.seconds_since_data:.3f}"
    return {
        "state": st.state,
        "endpoint": st.endpoint,
        "generation": st.generation,
        "connects": st.connects,
        "disconnects": st.disconnects,
        "connect_failures": st.connect_failures,
        "outage_s": f"{st.outage_s:.3f}",
        "last_error": st.last_error,
        "control": st.control,
        "seconds_since_data": since,
        "bytes_received": st.bytes_received,
    }


class CameraDriver(Node):
    """Drains the transport's queue into events clouds; reports the link on /diagnostics."""

    def __init__(self) -> None:
        super().__init__("camera_driver")
        self.p = declare_parameters(self, PARAMETERS)
        if self.p["transport"] == "file":
            path = Path(self.p["file"])
            if not self.p["file"] or not path.is_file():
                raise parameter_rejected(
                    self,
                    f"camera_driver: invalid parameter file: {self.p['file']!r} is not a "
                    "readable .plm/.plm.gz recording (needed with transport=file)"
                )
        self.pub = self.create_publisher(PointCloud2, "/gamma_camera/events", reliable_qos(100))
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.mapper = TimeMapper(self.p["resync_threshold"])
        self.transport = build_transport(self.p, clock=self._ros_now)
        self.published_msgs = 0
        self.published_hits = 0
        self._rate_ref = (time.monotonic(), 0, 0)
        self.link_log = LinkLog(started=time.monotonic())
        self.transport.start()
        self.create_timer(self.p["publish_period"], self._publish)
        self.create_timer(self.p["diagnostics_period"], self._diagnostics)
        self.get_logger().info(
            f"reading {self.transport.endpoint}, publishing /gamma_camera/events "
            f"every {self.p['publish_period']} s"
        )

    def _ros_now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # -- events ----------------------------------------------------------------------------
    def _publish(self) -> None:
        batches = self.transport.drain()
        if not batches:
            return
        parts = []
        for b in batches:
            offset = self.mapper.update(float(b.hits["t"].max()), b.received, b.generation)
            hits = b.hits.copy()
            hits["t"] += offset
            parts.append(hits)
        hits = np.concatenate(parts) if len(parts) > 1 else parts[0]
        msg = hits_to_pointcloud2(hits, frame_id=self.p["frame_id"])
        self.pub.publish(msg)
        self.published_msgs += 1
        self.published_hits += int(hits.size)

    # -- diagnostics -----------------------------------------------------------------------
    def _rates(self, st: TransportStatus) -> tuple[float, float]:
        """Hits and events per second since the last call."""
        now = time.monotonic()
        t_ref, hits_ref, ev_ref = self._rate_ref
        dt = max(1e-6, now - t_ref)
        self._rate_ref = (now, st.decoder.hits, st.decoder.events)
        return (st.decoder.hits - hits_ref) / dt, (st.decoder.events - ev_ref) / dt

    def _log_link_change(self, st: TransportStatus) -> None:
        for level, line in self.link_log.update(st, time.monotonic()):
            if level == "info":  # two call sites: rclpy refuses two severities from one
                self.get_logger().info(line)
            else:
                self.get_logger().warning(line)

    def _diagnostics(self) -> None:
        st = self.transport.status()
        hits_rate, ev_rate = self._rates(st)
        self._log_link_change(st)
        level, message = link_health(st)
        offset = self.mapper.offset
        values = link_values(st)
        values.update(
            hits_per_s=f"{hits_rate:.1f}",
            events_per_s=f"{ev_rate:.1f}",
            queue_depth=st.queue_depth,
            queue_capacity=st.queue_capacity,
            dropped_hits=st.dropped_hits,
            duplicate_datagrams=st.duplicate_datagrams,
            published_messages=self.published_msgs,
            published_hits=self.published_hits,
            clock_offset_s="" if offset is None else f"{offset:.6f}",
            clock_anchors=self.mapper.anchors,
        )
        values.update(st.decoder.as_dict())
        status = DiagnosticStatus(
            level=level,
            name="gamma_camera: camera_driver",
            message=message,
            hardware_id=st.endpoint,
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
        )
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    def close(self) -> None:
        self.transport.stop()


def main(args: list[str] | None = None) -> int:
    return run_node(CameraDriver, args)


if __name__ == "__main__":
    raise SystemExit(main())
