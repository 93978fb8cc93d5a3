"""``gamma-loc view [--host H] [--port P] [--topics ...]``: the live graph in the Foxglove app.

Serves every topic on the graph over the Foxglove WebSocket protocol (``foxglove-sdk``), as the
CDR that DDS carried with its ``ros2msg`` schema, so Foxglove shows PointCloud2 (voxels, source
table), markers, images, poses and odometry natively. Open Foxglove, *Open connection* ->
*Foxglove WebSocket* -> ``ws://localhost:8765``, and load ``config/foxglove_layout.json``.

Bound to 127.0.0.1 unless ``--host`` says otherwise (the stream is unauthenticated).
"""

from __future__ import annotations

import argparse

from gamma_loc.cli.errors import CliError

HELP = "serve the live topics to the Foxglove app (WebSocket, ws://localhost:8765)"


def _port(text: str) -> int:
    if not text.isdigit() or not 0 <= int(text) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r}: the port must be in 0..65535 (0: any free)")
    return int(text)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1; 0.0.0.0: the network, unauthenticated)",
    )
    parser.add_argument("--port", type=_port, default=8765, help="WebSocket port (default 8765)")
    parser.add_argument(
        "--topics", nargs="+", metavar="TOPIC", help="serve only these topics (default: all)"
    )
    parser.add_argument(
        "--use-sim-time", action="store_true", help="follow /clock (a replayed or simulated run)"
    )


def run(args: argparse.Namespace) -> int:
    from gamma_loc.tooling.live_view import LiveView, log, normalise
    from gamma_loc.tooling.ros_context import ros_session

    with ros_session("gamma_loc_view", use_sim_time=args.use_sim_time) as session:
        try:
            view = LiveView(session, args.host, args.port, normalise(args.topics))
        except RuntimeError as err:  # the port is taken, the address not ours
            raise CliError(f"cannot serve {args.host}:{args.port}: {err}", code=1) from None
        log(f"serving ws://{args.host}:{view.port} (Foxglove WebSocket); Ctrl-C to stop")
        try:
            view.run()
        finally:
            view.close()
        total = sum(view.counts.values())
        log(f"forwarded {total} messages on {len(view.counts)} topics")
    return 0
