"""sim-camera process -> camera_driver process -> subscriber, over TCP, UDP and a pty serial line.

Every test starts real processes on loopback and compares what the subscriber received with the
recording of what the simulated camera actually served (``--record-served``).
"""

from __future__ import annotations

import os
import re
import socket
import time

import numpy as np
import pytest
from helpers.sim_scenarios import ROOM_CS137_PLANAR
from ros_harness import ConsoleProcess, spin_until
from test_polaris_codec import make_hits

from gamma_loc.listmode import event_slices
from gamma_loc.polaris.recording import load_hits, write_recording

pytestmark = pytest.mark.ros


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def scenario(tmp_path):
    path = tmp_path / "scenario.yaml"
    path.write_text(ROOM_CS137_PLANAR)
    return path


class Listener:
    """Collects events clouds (as hit arrays) and diagnostics on a test node."""

    def __init__(self, node) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import PointCloud2

        from gamma_loc.nodes.common import reliable_qos

        self.node = node
        self.clouds: list = []
        self.diags: list[tuple[float, int, dict]] = []
        node.create_subscription(
            PointCloud2, "/gamma_camera/events", self._on_cloud, reliable_qos(100)
        )
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)

    def _on_cloud(self, msg) -> None:
        assert msg.header.frame_id == "gamma_camera"
        self.clouds.append((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, msg))

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name.endswith("camera_driver"):
                values = {kv.key: kv.value for kv in st.values}
                level = (
                    st.level if isinstance(st.level, int) else int.from_bytes(st.level, "little")
                )
                self.diags.append((time.monotonic(), level, values))

    def hits(self):
        from gamma_loc.listmode import concat
        from msg_adapters.events import pointcloud2_to_hits

        return concat([pointcloud2_to_hits(m) for _, m in self.clouds])

    def n_hits(self) -> int:
        return sum(m.width * m.height for _, m in self.clouds)

    def spin(self, cond, timeout: float) -> bool:
        return spin_until(self.node, cond, timeout=timeout)

    def wait_for_driver(self, timeout: float = 20.0) -> bool:
        return self.spin(lambda: self.node.count_publishers("/gamma_camera/events") > 0, timeout)


def driver(*params: str) -> ConsoleProcess:
    args = ["--ros-args"]
    for p in params:
        args += ["-p", p]
    return ConsoleProcess("camera_driver", args)


def sim_camera(scenario, *args) -> ConsoleProcess:
    return ConsoleProcess("gamma-loc", ["sim-camera", "--scenario", str(scenario), *args])


def assert_same_hits(received, served, stamp_spread: float = 0.25) -> None:
    """Served hits (wire units: um, eV, 10 ns) arrive in metres/keV, grouped the same, in order."""
    assert received.size == served.size > 0
    for k in ("x", "y", "z"):
        np.testing.assert_allclose(received[k], served[k], atol=2e-9)
    np.testing.assert_allclose(received["energy"], served["energy"], rtol=1e-6, atol=1e-4)
    assert np.all(np.abs(received["x"]) < 0.011) and np.all(np.abs(received["z"]) < 0.0085)
    _, c_recv = event_slices(received)
    _, c_served = event_slices(served)
    assert np.array_equal(c_recv, c_served)
    # ROS stamps = camera time + one offset (up to the transport latency it tracks).
    shift = received["t"] - served["t"]
    assert shift.max() - shift.min() < stamp_spread, (shift.min(), shift.max())


def run_stream(listener, sim, served_path, timeout=120.0):
    # Generous: a cold numba cache makes the Monte Carlo's start-up take tens of seconds.
    """Wait until the sim-camera has finished and all it served has been received."""
    assert listener.spin(lambda: not sim.alive(), timeout), sim.output()
    assert "served" in sim.output(), sim.output()
    served, _ = load_hits(served_path)
    listener.spin(lambda: listener.n_hits() >= served.size, 10.0)
    return served


def test_tcp_sim_camera_to_subscriber(ros_node, scenario, tmp_path):
    port, cport = free_port(), free_port()
    listener = Listener(ros_node)
    served_path = tmp_path / "served.plm"
    with driver(f"port:={port}", f"control_port:={cport}", "reconnect_max_s:=0.3") as drv:
        assert listener.wait_for_driver(), drv.output()
        args = ["--tcp", str(port), "--control-port", str(cport), "--pose", "1,1,0.5"]
        args += ["--duration", "2", "--record-served", str(served_path), "--sync-period", "0.5"]
        with sim_camera(scenario, *args) as sim:
            served = run_stream(listener, sim, served_path)
            assert "control: 'Start'" in sim.output()
        assert_same_hits(listener.hits(), served)
        # Stamps are ROS (wall) time, not camera ticks since start-up.
        assert abs(listener.clouds[-1][0] - time.time()) < 30.0
        assert listener.spin(lambda: any(d[2]["sync_records"] != "0" for d in listener.diags), 60)


def test_udp_sim_camera_to_subscriber(ros_node, scenario, tmp_path):
    port = free_udp_port()
    listener = Listener(ros_node)
    served_path = tmp_path / "served.plm"
    with driver("transport:=udp", f"udp_port:={port}") as drv:
        assert listener.wait_for_driver(), drv.output()
        assert listener.spin(lambda: any(d[2]["state"] == "connected" for d in listener.diags), 60)
        args = ["--udp", f"127.0.0.1:{port}", "--pose", "1,1,0.5", "--duration", "2"]
        with sim_camera(scenario, *args, "--record-served", str(served_path)) as sim:
            served = run_stream(listener, sim, served_path)
        assert_same_hits(listener.hits(), served)


def test_serial_over_pty_to_subscriber(ros_node, scenario, tmp_path):
    listener = Listener(ros_node)
    served_path = tmp_path / "served.plm"
    link = tmp_path / "ttyPOLARIS"  # appears later, like a udev link when the camera is plugged
    with driver(
        "transport:=serial", f"serial_device:={link}", "baudrate:=921600", "reconnect_max_s:=0.3"
    ) as drv:
        assert listener.wait_for_driver(), drv.output()
        assert listener.spin(lambda: any(d[1] == 2 for d in listener.diags), 60), drv.output()
        args = ["--serial", "pty", "--pose", "1,1,0.5", "--duration", "3"]
        with sim_camera(scenario, *args, "--record-served", str(served_path)) as sim:
            assert sim.wait_for_output("serving serial", timeout=120), sim.output()
            pts = re.search(r"serving serial (\S+)", sim.output()).group(1)
            os.symlink(pts, link)
            served = run_stream(listener, sim, served_path)
        assert_same_hits(listener.hits(), served)


def test_tcp_server_killed_and_restarted(ros_node, scenario, tmp_path):
    port, cport = free_port(), free_port()
    listener = Listener(ros_node)
    args = ["--tcp", str(port), "--control-port", str(cport), "--pose", "1,1,0.5"]
    with driver(f"port:={port}", f"control_port:={cport}", "reconnect_max_s:=0.5") as drv:
        assert listener.wait_for_driver(), drv.output()
        sim = sim_camera(scenario, *args)
        try:
            assert listener.spin(lambda: listener.n_hits() > 100, 120), sim.output() + drv.output()
        finally:
            sim.kill()  # SIGKILL: the camera vanishes mid-stream
        t_kill = time.monotonic()
        n_before = len(listener.clouds)
        # /diagnostics reports the outage (ERROR, disconnected).
        assert listener.spin(
            lambda: any(d[0] > t_kill and d[1] == 2 for d in listener.diags), 10
        ), drv.output()
        outage = [d for d in listener.diags if d[0] > t_kill and d[1] == 2][-1][2]
        assert outage["state"] in ("disconnected", "connecting")
        assert outage["disconnects"] == "1"
        with sim_camera(scenario, *args) as sim2:
            assert listener.spin(lambda: len(listener.clouds) > n_before + 5, 120), sim2.output()
            # The new camera's clock restarted at zero; stamps are still ROS time: the driver
            # re-anchors once it publishes the new camera's first batch (batches of the killed
            # camera may still be in its queue when the new link is up: wait for the anchor).
            # The new camera's Monte Carlo may take tens of seconds to start under load, while
            # the old camera's queued batches already satisfy the wait above.
            assert listener.spin(
                lambda: any(
                    d[1] == 0 and d[2]["generation"] == "2" and int(d[2]["clock_anchors"]) >= 2
                    for d in listener.diags
                ),
                120,
            ), drv.output()
        assert abs(listener.clouds[-1][0] - time.time()) < 30.0


def test_file_replay_and_bad_parameters(ros_node, tmp_path):
    hits = make_hits(np.random.default_rng(5), 3000, t0=20.0)
    # 30 s of recording, not 3: in a fresh-clone run the whole replay was over before discovery
    # had matched this subscription (0 hits received)
    hits["t"] = 20.0 + 10.0 * (hits["t"] - 20.0)
    path = tmp_path / "run.plm.gz"
    write_recording(path, hits)
    hits, _ = load_hits(path)  # what the wire carries: 1 um, 1 eV, 10 ns
    listener = Listener(ros_node)
    span = float(hits["t"][-1] - hits["t"][0])
    with driver("transport:=file", f"file:={path}", "rate:=1.0") as drv:
        assert listener.wait_for_driver(), drv.output()
        # Volatile QoS: the batches published before discovery matched are not seen here.
        listener.spin(lambda: listener.n_hits() >= hits.size, span + 10)
    got = listener.hits()
    # How much precedes the match depends on discovery time, which stretches under load: require
    # a real share, and check below that everything after the match arrived in order.
    assert hits.size * 0.1 < got.size <= hits.size
    tail = hits[-got.size :]  # once matched, reliable QoS delivers every later batch
    np.testing.assert_allclose(got["x"], tail["x"], atol=2e-9)
    np.testing.assert_allclose(got["energy"], tail["energy"], rtol=1e-6, atol=1e-4)
    shift = got["t"] - tail["t"]  # recorded timing kept at rate 1
    assert shift.max() - shift.min() < 0.25

    cases = [
        (["transport:=bogus"], "transport"),
        (["port:=70000"], "65535"),
        (["transport:=file", f"file:={tmp_path / 'missing.plm'}"], "missing.plm"),
    ]  # (the other checks of the specs are unit-tested in test_driver_config.py)
    bad = [(driver(*params), needle) for params, needle in cases]  # in parallel: start-up is slow
    for proc, needle in bad:
        with proc:
            proc.proc.wait(timeout=30)
            assert proc.proc.returncode == 2, proc.output()
            assert needle in proc.output(), proc.output()


def test_sim_time_and_odometry(ros_node, scenario, tmp_path):
    """/clock at 5x real time: camera ticks, driver stamps and the served pose follow it."""
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock

    from gamma_loc.geometry import make_pose
    from msg_adapters.stamps import from_sec
    from msg_adapters.transforms import matrix_to_odometry

    port, cport = free_port(), free_port()
    listener = Listener(ros_node)
    served_path = tmp_path / "served.plm"
    clock_pub = ros_node.create_publisher(Clock, "/clock", 10)
    odom_pub = ros_node.create_publisher(Odometry, "/odom", 10)
    sim_t = {"t": 1000.0}
    near, far = make_pose([1.5, 1.0, 0.5]), make_pose([5.5, 5.5, 0.5])
    odom_state = {"pose": near, "switch_at": np.inf}

    def tick():
        sim_t["t"] += 0.05 * 5.0  # 5x real time, /clock at 20 Hz
        clock_pub.publish(Clock(clock=from_sec(sim_t["t"])))
        if sim_t["t"] >= odom_state["switch_at"]:
            odom_state["pose"] = far  # the robot "jumps" far from the source
        odom_pub.publish(matrix_to_odometry(odom_state["pose"], stamp=from_sec(sim_t["t"])))

    ros_node.create_timer(0.05, tick)
    sim_args = ["--tcp", str(port), "--control-port", str(cport), "--use-sim-time"]
    sim_args += ["--duration", "20", "--record-served", str(served_path)]
    params = [f"port:={port}", f"control_port:={cport}", "use_sim_time:=true"]
    with driver(*params, "reconnect_max_s:=0.2") as drv:
        assert listener.wait_for_driver(), drv.output()
        with sim_camera(scenario, *sim_args) as sim:
            # Switch once events flow (not at "serving": a loaded machine may take a while to
            # produce the first), so that there are seconds of them on each side.
            assert listener.spin(lambda: listener.n_hits() > 0, 120), sim.output()
            t_switch = odom_state["switch_at"] = sim_t["t"] + 6.0
            served = run_stream(listener, sim, served_path)
    received = listener.hits()
    # Camera ticks and driver stamps are both /clock time, but each process sees /clock when it
    # is scheduled: at 5x a process that lags 0.5 s of wall time is 2.5 s of sim time behind, so
    # the driver's offset (lowered as smaller latencies show up) moved by 0.74, 1.50 and 2.61 s
    # under load. A wrong time base is off by orders of magnitude more: wall time by ~1.8e9 s,
    # camera ticks since start-up by the ~1000 s the clock starts at.
    slack = 5.0
    assert_same_hits(received, served, stamp_spread=slack)
    assert served["t"].min() >= 1000.0 and served["t"].max() <= sim_t["t"]
    assert np.abs(received["t"] - served["t"]).max() < slack
    # The served events follow /odom: near the source the rate is far above the far rate.
    starts, _ = event_slices(served)
    ev_t = served["t"][starts]
    n_near = np.count_nonzero((ev_t > t_switch - 5) & (ev_t < t_switch - 1))
    n_far = np.count_nonzero((ev_t > t_switch + 1) & (ev_t < t_switch + 5))
    assert n_near > 5 * max(n_far, 1), (n_near, n_far)
