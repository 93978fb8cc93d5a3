"""The ``gamma-loc`` command: one module per subcommand under ``gamma_loc.cli``.

Each subcommand module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``. Subcommand modules are imported only when chosen, so ``gamma-loc --help``
stays fast and a missing heavy dependency of one command cannot break the others.

Errors: raise :class:`CliError` for bad usage or input (exit 2) or failures (exit 1); the
message is printed as one line on stderr, never as a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from typing import NoReturn

from gamma_loc.cli.errors import CliError

# name -> (module, one-line help). Order is the order of `gamma-loc --help`.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("gamma_loc.cli.demo", "closed-loop active mission in simulation, nodes over DDS"),
    "up": ("gamma_loc.cli.up", "start the node graph as separate processes until Ctrl-C"),
    "image": ("gamma_loc.cli.image", "offline MLEM image of a stationary recording or bag"),
    "map": ("gamma_loc.cli.map", "offline passive mapping of a bag with events and odometry"),
    "eval": ("gamma_loc.cli.eval", "Table II (active) / Table I (passive) campaigns"),
    "bench": ("gamma_loc.cli.bench", "performance benchmarks beside plain-numpy references"),
    "record": ("gamma_loc.cli.record", "record topics to a rosbag2 MCAP file"),
    "play": ("gamma_loc.cli.play", "replay a rosbag2 file with its timing and /clock"),
    "echo": ("gamma_loc.cli.echo", "print messages of a topic"),
    "topics": ("gamma_loc.cli.topics", "list topics and types on the graph"),
    "hz": ("gamma_loc.cli.hz", "message rate of a topic"),
    "bag": ("gamma_loc.cli.bag", "bag info BAG: topics, types, counts, QoS, time span"),
    "param": ("gamma_loc.cli.param", "list / get / set a running node's parameters"),
    "service": ("gamma_loc.cli.service", "call a node's Trigger service (save, reset, ...)"),
    "view": ("gamma_loc.cli.view", "serve the live topics to the Foxglove app (WebSocket)"),
    "sim-camera": (
        "gamma_loc.cli.sim_camera",
        "simulated Polaris camera serving the wire protocol",
    ),
    "simulate": ("gamma_loc.cli.simulate", "write a Monte Carlo list-mode recording (.plm[.gz])"),
    "beyond": ("gamma_loc.cli.beyond", "beyond the paper: free-moving, 3D MLEM, fits, sources"),
    "calibrate": ("gamma_loc.cli.calibrate", "calibrate the camera's response per isotope (MC)"),
}


class OneLineParser(argparse.ArgumentParser):
    """argparse with README's error contract: one line on stderr, exit 2 (not the usage block)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _top_parser() -> argparse.ArgumentParser:
    lines = []
    for name, (module, help_text) in COMMANDS.items():
        built = importlib.util.find_spec(module) is not None
        lines.append(f"  {name:<11} {help_text}{'' if built else '  [not built yet]'}")
    parser = OneLineParser(
        prog="gamma-loc",
        description="gamma_loc: 3D radioactive source localization with a Compton gamma camera.",
        epilog="commands:\n" + "\n".join(lines) + "\n\n'gamma-loc COMMAND --help' for details.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("command", nargs="?", help="one of the commands below")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    top = _top_parser()
    if not argv or argv[0] in ("-h", "--help"):
        top.print_help()
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name in ("-V", "--version"):
        from gamma_loc import __version__

        print(__version__)
        return 0
    if name not in COMMANDS:
        print(
            f"gamma-loc: error: unknown command {name!r} (see gamma-loc --help)", file=sys.stderr
        )
        return 2
    module_name, help_text = COMMANDS[name]
    if importlib.util.find_spec(module_name) is None:
        print(f"gamma-loc {name}: not built yet", file=sys.stderr)
        return 1
    module = importlib.import_module(module_name)
    parser = OneLineParser(prog=f"gamma-loc {name}", description=help_text)
    module.add_arguments(parser)
    args = parser.parse_args(rest)
    try:
        return int(module.run(args) or 0)
    except CliError as err:
        print(f"gamma-loc {name}: error: {err}", file=sys.stderr)
        return err.code
    except KeyboardInterrupt:
        print(f"gamma-loc {name}: interrupted", file=sys.stderr)
        return 130
    except Exception as err:
        print(f"gamma-loc {name}: failed: {type(err).__name__}: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
