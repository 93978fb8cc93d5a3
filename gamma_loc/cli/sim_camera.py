"""``gamma-loc sim-camera``: a simulated Polaris camera serving the wire protocol.

    gamma-loc sim-camera --scenario F (--tcp PORT | --udp HOST:PORT | --serial DEV|pty)
                         [--pose x,y,z[,roll,pitch,yaw]] [--time-scale X] [--use-sim-time]
                         [--seed N] [--duration S] [--record-served FILE.plm] [--pose-wait S]

Events come from the scenario's Monte Carlo camera (``gamma_loc.sim``). The camera pose is fixed
by ``--pose`` (``T_map_camera``), or follows ``/odom`` composed with the scenario's
``camera_mount`` (until the first odometry arrives: the robot's start). Following odometry, an
interval is served once odometry stamped at or after its end has arrived, so that photons are
simulated where the robot was then, however late ``/odom`` comes; if odometry stops advancing
for ``--pose-wait`` s (wall), the camera serves at the last pose and logs it. With
``--use-sim-time`` the camera clock is the ROS clock on ``/clock``: for each elapsed interval of
it, the events of that interval at the pose of that time are served, and camera ticks are that
clock's time, and the camera time served so far is published on ``/sim_camera/served``
(``rosgraph_msgs/Clock``), so that whoever drives ``/clock`` (``gamma-loc demo``) can wait for it.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

import numpy as np

from gamma_loc.cli.errors import CliError, InputError

HELP = "simulated Polaris camera serving the wire protocol"
SERVED_TOPIC = "/sim_camera/served"  # rosgraph_msgs/Clock: camera time served so far (sim time)


def _pose_arg(text: str) -> np.ndarray:
    from gamma_loc.geometry import pose_from_xyz_rpy

    try:
        values = [float(v) for v in text.split(",")]
        return pose_from_xyz_rpy(values)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"--pose {text!r}: {err}") from err


def _udp_arg(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"--udp {text!r}: expected HOST:PORT")
    return host, int(port)


def _port_arg(text: str) -> int:
    if not text.isdigit() or not 0 <= int(text) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a port in 0..65535 (0 = any free)")
    return int(text)


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number > 0")
    return v


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", required=True, help="scenario YAML (sources, mount, ...)")
    out = parser.add_mutually_exclusive_group(required=True)
    out.add_argument("--tcp", type=_port_arg, metavar="PORT", help="serve the TCP data port")
    out.add_argument("--udp", type=_udp_arg, metavar="HOST:PORT", help="send datagrams there")
    out.add_argument(
        "--serial", metavar="DEV", help="write to a serial device; 'pty' creates a pty pair"
    )
    parser.add_argument("--host", default="127.0.0.1", help="address the TCP ports bind to")
    parser.add_argument(
        "--control-port",
        type=_port_arg,
        help="TCP control port (default: data port - 1; a free one with --tcp 0)",
    )
    parser.add_argument("--pose", type=_pose_arg, help="fixed camera pose x,y,z[,roll,pitch,yaw]")
    parser.add_argument("--odom-topic", default="/odom", help="odometry to follow without --pose")
    parser.add_argument("--time-scale", type=_positive, default=1.0, help="camera clock speed")
    parser.add_argument("--use-sim-time", action="store_true", help="camera clock = /clock")
    parser.add_argument("--seed", type=int, default=0, help="Monte Carlo seed")
    parser.add_argument("--duration", type=_positive, help="stop after S s of camera time")
    parser.add_argument("--record-served", metavar="FILE", help="append served bytes (.plm)")
    parser.add_argument("--period", type=_positive, default=0.05, help="serve every S s (wall)")
    parser.add_argument("--sync-period", type=_positive, default=1.0, help="sync pulse period")
    parser.add_argument(
        "--pose-wait",
        type=_positive,
        default=5.0,
        help="following odometry: wall s to wait for the pose covering an interval",
    )


def _load(path: str):
    """(simulator world, T_base_camera, robot start 4x4) from a scenario file."""
    from gamma_loc.geometry import pose_from_xyz_rpy

    try:
        from gamma_loc.sim.scenario import load_scenario
    except ImportError as err:
        raise CliError(f"scenario loading is not built yet ({err})", code=1) from err
    try:
        sc = load_scenario(path)
    except CliError:
        raise
    except ValueError as err:  # ScenarioError: "<file>: <key>: <reason>"
        raise CliError(str(err), code=2) from err
    except OSError as err:
        raise InputError(path, str(err)) from err
    mount = np.asarray(getattr(sc, "camera_mount", np.zeros(6)), dtype=float)
    t_base_camera = mount if mount.shape == (4, 4) else pose_from_xyz_rpy(mount)
    robot = getattr(sc, "robot", None)
    start = getattr(robot, "start", None) if robot is not None else None
    if start is None and isinstance(robot, dict):
        start = robot.get("start")
    start = np.zeros(3) if start is None else np.asarray(start, dtype=float)
    t_map_base = start if start.shape == (4, 4) else pose_from_xyz_rpy(start[:3])
    world = sc.world() if callable(sc.world) else sc.world
    return world, t_base_camera, t_map_base


def run(args: argparse.Namespace) -> int:
    from gamma_loc.polaris import server as srv
    from gamma_loc.sim.camera import CameraSimulator

    world, t_base_camera, t_map_base0 = _load(args.scenario)
    simulator = CameraSimulator(world, args.seed)
    needs_ros = args.pose is None or args.use_sim_time

    ros = _RosSide(args, t_base_camera, t_map_base0) if needs_ros else None
    try:
        sim_clock = args.use_sim_time
        clock = srv.ExternalClock(ros.now) if sim_clock else srv.WallClock(args.time_scale)
        pose_ready = None
        if args.pose is not None:
            pose = args.pose
        else:
            # Camera time -> ROS time (equal on sim time), then the odometry pose then.
            def pose(t_camera: float) -> np.ndarray:
                return ros.camera_pose(t_camera + ros.now() - (clock.now() or 0.0))

            # The camera rides on the robot: an interval is served once odometry covers it.
            def pose_ready() -> float | None:
                newest = ros.newest_pose()
                return None if newest is None else newest - ros.now() + (clock.now() or 0.0)

        # Warm the Monte Carlo (numba JIT, cache load, background calibration) before the
        # clock matters, so that the first served interval is not seconds late.
        simulator.simulate(pose if args.pose is not None else t_map_base0 @ t_base_camera, 1e-3)
        sink, control = _make_sink(args, srv)
        server = srv.CameraServer(
            srv.events_at_pose(simulator, pose),
            sink,
            clock,
            period_s=args.period,
            served_path=args.record_served,
            sync_period_s=args.sync_period,
            pose_ready=pose_ready,
            pose_wait_s=args.pose_wait,
        )
        if control is not None:
            control.on_command = server.on_command
        _announce(sink, control)
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        server.start()
        try:
            t_begin = None
            while not stop.is_set():
                if ros is not None:
                    ros.spin_once(0.05)
                    ros.publish_served(server.served_until)
                else:
                    stop.wait(0.05)
                if server._thread is not None and not server._thread.is_alive():
                    raise CliError("the simulated camera stopped unexpectedly", code=1)
                now = clock.now()
                if args.duration and now is not None:
                    t_begin = now if t_begin is None else t_begin
                    if now - t_begin >= args.duration:
                        break
        finally:
            server.stop()
            sink.close()
            if control is not None:
                control.close()
        print(
            f"served {server.served_events} events, {server.served_hits} hits "
            f"({server.unserved_events} events not served: nobody listening); "
            f"held for odometry up to {server.held_s:.3f} s, "
            f"{server.beyond_pose_s:.3f} s served past it",
            file=sys.stderr,
            flush=True,
        )
    finally:
        if ros is not None:
            ros.close()
    return 0


def _make_sink(args, srv):
    control = None
    try:
        if args.tcp is not None:
            sink = srv.TcpSink(args.tcp, args.host)
            cport = args.control_port
            if cport is None:
                cport = sink.port - 1 if args.tcp else 0
            control = srv.ControlServer(cport, args.host)
        elif args.udp is not None:
            sink = srv.UdpSink(*args.udp)
        else:
            sink = srv.SerialSink(args.serial)
    except OSError as err:
        target = args.tcp if args.tcp is not None else args.udp or args.serial
        raise CliError(f"cannot serve on {target}: {err.strerror or err}", code=2) from err
    except Exception as err:  # pyserial's SerialException for a bad device
        raise CliError(f"cannot open serial device {args.serial}: {err}", code=2) from err
    return sink, control


def _announce(sink, control) -> None:
    line = f"serving {sink.describe()}"
    if control is not None:
        line += f" control {control.port}"
    print(line, flush=True)


class _RosSide:
    """The rclpy part: /clock (sim time) and /odom following. Imported only when needed."""

    def __init__(self, args, t_base_camera: np.ndarray, t_map_base0: np.ndarray) -> None:
        import rclpy
        from rclpy.parameter import Parameter

        from gamma_loc.polaris.server import PoseHistory
        from msg_adapters.tf import CameraPoseInput

        self._rclpy = rclpy
        rclpy.init(args=None)
        self.node = rclpy.create_node(
            "sim_camera",
            parameter_overrides=[Parameter("use_sim_time", value=bool(args.use_sim_time))],
        )
        self.t_base_camera = t_base_camera
        self.history = PoseHistory()
        self.t_map_base0 = t_map_base0
        self._lock = threading.Lock()
        if args.pose is None:  # /odom in any frame TF links to map (msg_adapters.tf)
            self.poses = CameraPoseInput(self.node, args.odom_topic, self._on_pose, t_base_camera)
        self._served_pub = None
        if args.use_sim_time:  # how far the stream has got, for a clock that waits for it
            from rosgraph_msgs.msg import Clock

            self._served_pub = self.node.create_publisher(Clock, SERVED_TOPIC, 1)

    def _on_pose(self, t: float, t_map_base: np.ndarray) -> None:
        with self._lock:
            self.history.add(t, t_map_base)

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def publish_served(self, t: float | None) -> None:
        """The camera time served so far on ``SERVED_TOPIC`` (sim time only)."""
        if self._served_pub is None or t is None:
            return
        from rosgraph_msgs.msg import Clock

        from msg_adapters.stamps import from_sec

        self._served_pub.publish(Clock(clock=from_sec(t)))

    def newest_pose(self) -> float | None:
        """ROS time of the newest odometry pose (None before the first)."""
        with self._lock:
            return self.history.newest

    def camera_pose(self, t_ros: float) -> np.ndarray:
        with self._lock:
            t_map_base = self.history.pose_at(t_ros)
        if t_map_base is None:
            t_map_base = self.t_map_base0
        return t_map_base @ self.t_base_camera

    def spin_once(self, timeout: float) -> None:
        self._rclpy.spin_once(self.node, timeout_sec=timeout)

    def close(self) -> None:
        self.node.destroy_node()
        self._rclpy.try_shutdown()
