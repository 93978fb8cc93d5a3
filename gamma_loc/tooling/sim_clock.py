"""Simulated time for ``gamma-loc up --sim --time-scale X``: ``/clock`` running X times faster
than the wall clock, from the same start (10 s) and at the same rate as ``demo``'s clock.

Start-up (``--start-on-events``): the node graph takes seconds to start on a loaded machine (the
simulated camera alone loads its Monte Carlo kernels for 5-60 s), and at 10x a free-running
clock spends the robot's first dwells before the camera serves anything: every dwell imaged 0
cones. So the clock creeps (``--creep`` times the wall clock; the camera serves events only for
elapsed clock time) until the first ``/gamma_camera/events`` have arrived and every node named by
``--wait-for`` is on the events or odometry topic (the imager, the robot), and only then runs
at X (at most ``--start-timeout`` wall seconds of creeping, then it runs anyway and says so).

Running: the simulated camera serves the events of each elapsed clock interval; on a loaded
machine it can fall behind a fast clock, and events stamped long ago miss the dwell they belong
to. So while the newest event time on ``/gamma_camera/events`` (the batch's last hit, not its
header stamp, which is its first) lags the clock by more than ``--max-lead`` simulated seconds,
the clock slows to real time -- for at most ``--max-hold`` wall seconds at a time, so a silent
camera cannot slow time for good. It slows, not stops: the nodes' timers run on this clock (the
driver publishes its events from one), so a stopped clock would hold back the very events it
waits for; at 10x on 2 loaded cores every such stop lasted the whole ``--max-hold``.

``python -m gamma_loc.tooling.sim_clock --scale X`` publishes until SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import time

SIM_T0_S = 10.0  # as demo: simulated time starts here (0 reads as "no time yet")
PERIOD_S = 0.01  # wall seconds between /clock messages
EVENTS_TOPIC = "/gamma_camera/events"
ODOM_TOPIC = "/odom"


class GatedClock:
    """Simulated seconds advanced by wall time x scale, x 1 (real time) while the events lag;
    with ``creep`` set, ``creep`` x wall time until :meth:`start`."""

    def __init__(
        self, scale: float, max_lead: float, max_hold: float, creep: float | None = None
    ) -> None:
        self.scale, self.max_lead, self.max_hold = scale, max_lead, max_hold
        self.creep = creep
        self.started = creep is None
        self.seconds = SIM_T0_S
        self.latest_event: float | None = None
        self._held_since: float | None = None

    def start(self) -> None:
        self.started = True

    def advance(self, wall_dt: float, wall_now: float) -> None:
        if not self.started:
            self.seconds += wall_dt * min(self.creep or 0.0, self.scale)
            return
        latest = self.latest_event
        if latest is not None and self.seconds - latest > self.max_lead:
            self._held_since = wall_now if self._held_since is None else self._held_since
            if wall_now - self._held_since < self.max_hold:
                self.seconds += wall_dt * min(1.0, self.scale)
                return
            self.latest_event = None  # no events for a while: run free until the next one
        self._held_since = None
        self.seconds += wall_dt * self.scale


def missing_nodes(node, wanted: list[str]) -> list[str]:
    """The names in ``wanted`` with no endpoint on the events or odometry topic yet (the imager
    subscribes to both, the simulated robot publishes odometry)."""
    have = {
        info.node_name
        for topic in (EVENTS_TOPIC, ODOM_TOPIC)
        for info in (
            *node.get_subscriptions_info_by_topic(topic),
            *node.get_publishers_info_by_topic(topic),
        )
    }
    return [name for name in wanted if name not in have]


def _log(line: str) -> None:
    print(line, flush=True)  # up prefixes "[clock] "


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sim_clock", description=__doc__.splitlines()[0])
    parser.add_argument("--scale", type=float, required=True, help="simulated s per wall s")
    parser.add_argument("--max-lead", type=float, default=3.0, help="simulated s (default 3)")
    parser.add_argument("--max-hold", type=float, default=5.0, help="wall s (default 5)")
    parser.add_argument(
        "--start-on-events",
        action="store_true",
        help="creep until the first events arrive (and --wait-for subscribes), then run at X",
    )
    parser.add_argument(
        "--wait-for",
        action="append",
        default=[],
        metavar="NODE",
        help=f"with --start-on-events: a node that must be on {EVENTS_TOPIC} or {ODOM_TOPIC}",
    )
    parser.add_argument("--creep", type=float, default=0.05, help="x wall time until started")
    parser.add_argument(
        "--start-timeout", type=float, default=300.0, help="wall s of creeping at most"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    for name in ("scale", "creep", "start_timeout"):
        if not getattr(args, name) > 0:
            parser.error(f"--{name.replace('_', '-')} must be > 0, got {getattr(args, name)}")

    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import PointCloud2

    from gamma_loc.tooling.ros_context import ros_session
    from msg_adapters.events import pointcloud2_to_hits
    from msg_adapters.qos import reliable_qos

    clock = GatedClock(
        args.scale, args.max_lead, args.max_hold, args.creep if args.start_on_events else None
    )

    def on_events(msg: PointCloud2) -> None:
        try:
            times = pointcloud2_to_hits(msg)["t"]
        except (ValueError, TypeError):
            return  # not ours to report: the imager counts malformed clouds
        if times.size:
            newest = float(times.max())
            clock.latest_event = max(newest, clock.latest_event or newest)

    with ros_session("gamma_loc_clock") as session:
        pub = session.node.create_publisher(Clock, "/clock", 10)
        session.node.create_subscription(PointCloud2, EVENTS_TOPIC, on_events, reliable_qos(100))
        begin = last = time.monotonic()
        if not clock.started:
            nodes = f" and {', '.join(args.wait_for)} are up" if args.wait_for else ""
            _log(f"creeping at {args.creep:g}x until the first camera events arrive{nodes}")
        while not session.stop.is_set():
            now = time.monotonic()
            if not clock.started:
                _try_start(clock, session.node, args, now - begin)
            clock.advance(now - last, now)
            last = now
            sec, nanosec = divmod(int(clock.seconds * 1e9), 1_000_000_000)
            pub.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
            session.spin_for(PERIOD_S, step=PERIOD_S)
    return 0


def _try_start(clock: GatedClock, node, args: argparse.Namespace, waited: float) -> None:
    missing = missing_nodes(node, args.wait_for)
    if clock.latest_event is not None and not missing:
        clock.start()
        _log(f"running at {args.scale:g}x from {clock.seconds:.2f} s (waited {waited:.1f} s)")
    elif waited > args.start_timeout:
        clock.start()
        what = ", ".join(([] if clock.latest_event is not None else ["no events"]) + missing)
        _log(f"warning: running at {args.scale:g}x after {waited:.0f} s without: {what}")


if __name__ == "__main__":
    raise SystemExit(main())
