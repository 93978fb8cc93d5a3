"""Simulated time for ``gamma-loc up --sim --time-scale X``: ``/clock`` running X times faster
than the wall clock, from the same start (10 s) and at the same rate as ``demo``'s clock.

The simulated camera serves the events of each elapsed clock interval; on a loaded machine it
can fall behind a fast clock, and events stamped long ago miss the dwell they belong to. So the
clock holds while the newest ``/gamma_camera/events`` stamp lags it by more than ``--max-lead``
simulated seconds -- for at most ``--max-hold`` wall seconds at a time, so a silent camera
cannot stop time.

``python -m gamma_loc.tooling.sim_clock --scale X`` publishes until SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import time

SIM_T0_S = 10.0  # as demo: simulated time starts here (0 reads as "no time yet")
PERIOD_S = 0.01  # wall seconds between /clock messages
EVENTS_TOPIC = "/gamma_camera/events"


class GatedClock:
    """Simulated seconds advanced by wall time x scale, held while the events lag."""

    def __init__(self, scale: float, max_lead: float, max_hold: float) -> None:
        self.scale, self.max_lead, self.max_hold = scale, max_lead, max_hold
        self.seconds = SIM_T0_S
        self.latest_event: float | None = None
        self._held_since: float | None = None

    def advance(self, wall_dt: float, wall_now: float) -> None:
        latest = self.latest_event
        if latest is not None and self.seconds - latest > self.max_lead:
            self._held_since = wall_now if self._held_since is None else self._held_since
            if wall_now - self._held_since < self.max_hold:
                return
            self.latest_event = None  # no events for a while: run free until the next one
        self._held_since = None
        self.seconds += wall_dt * self.scale


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sim_clock", description=__doc__.splitlines()[0])
    parser.add_argument("--scale", type=float, required=True, help="simulated s per wall s")
    parser.add_argument("--max-lead", type=float, default=3.0, help="simulated s (default 3)")
    parser.add_argument("--max-hold", type=float, default=5.0, help="wall s (default 5)")
    args = parser.parse_args(argv)
    if not args.scale > 0:
        parser.error(f"--scale must be > 0, got {args.scale}")

    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import PointCloud2

    from gamma_loc.tooling.ros_context import ros_session
    from msg_adapters.qos import reliable_qos

    clock = GatedClock(args.scale, args.max_lead, args.max_hold)

    def on_events(msg: PointCloud2) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        clock.latest_event = max(stamp, clock.latest_event or stamp)

    with ros_session("gamma_loc_clock") as session:
        pub = session.node.create_publisher(Clock, "/clock", 10)
        session.node.create_subscription(PointCloud2, EVENTS_TOPIC, on_events, reliable_qos(100))
        last = time.monotonic()
        while not session.stop.is_set():
            now = time.monotonic()
            clock.advance(now - last, now)
            last = now
            sec, nanosec = divmod(int(clock.seconds * 1e9), 1_000_000_000)
            pub.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
            session.spin_for(PERIOD_S, step=PERIOD_S)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
