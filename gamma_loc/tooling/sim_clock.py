"""Simulated time for ``gamma-loc up --sim --time-scale X``: ``/clock`` running X times faster
than the wall clock, from the same start (``SIM_T0``) and at the same rate as ``demo``'s clock.

``python -m gamma_loc.tooling.sim_clock --scale X`` publishes until SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import time

SIM_T0_S = 10.0  # as demo: simulated time starts here (0 reads as "no time yet")
PERIOD_S = 0.01  # wall seconds between /clock messages


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sim_clock", description=__doc__.splitlines()[0])
    parser.add_argument("--scale", type=float, required=True, help="simulated s per wall s")
    args = parser.parse_args(argv)
    if not args.scale > 0:
        parser.error(f"--scale must be > 0, got {args.scale}")

    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    from gamma_loc.tooling.ros_context import ros_session

    with ros_session("gamma_loc_clock") as session:
        pub = session.node.create_publisher(Clock, "/clock", 10)
        start = time.monotonic()
        while not session.stop.is_set():
            sim_ns = int((SIM_T0_S + (time.monotonic() - start) * args.scale) * 1e9)
            sec, nanosec = divmod(sim_ns, 1_000_000_000)
            pub.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
            session.spin_for(PERIOD_S, step=PERIOD_S)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
