"""``gamma-loc up [--sim | --tcp H:P | --udp P | --serial DEV | --replay BAG] [--params F]``.

Starts the node graph as separate processes -- the pip-side equivalent of
``ros2 launch gamma_loc gamma_loc.launch.py`` -- forwards their output with ``[node]`` prefixes
and runs until Ctrl-C, or until one of them dies: then it says which and why, stops the others
and exits 1.

    --sim          simulated camera (``gamma-loc sim-camera`` following /odom) and ``sim_robot``
    --tcp H:P      a real Polaris: data port P on host H (control port P-1 unless --control-port)
    --udp P        list-mode datagrams received on 127.0.0.1:P (``--udp-bind`` for a network)
    --serial DEV   a serial line
    --replay BAG   a rosbag2 (``gamma-loc play`` with /clock, nodes on use_sim_time) or a
                   ``.plm[.gz]`` recording (the driver's file transport)

``--only driver,imager`` / ``--except mapper,planner`` start a subset, so that the same command
serves the robot and the base station of a two-host deployment (docs/ros.md, "Two hosts").
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from gamma_loc.cli.errors import CliError, InputError

HELP = "start the node graph as separate processes until Ctrl-C"

DEFAULT_SCENARIO = "cs137_room.yaml"


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port:
        raise argparse.ArgumentTypeError(f"{text!r}: expected HOST:PORT, e.g. 192.168.1.20:9000")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r}: the port must be in 1..65535, got {port!r}")
    return host, int(port)


def _port(text: str) -> int:
    if not text.isdigit() or not 0 < int(text) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a port in 1..65535")
    return int(text)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--sim", action="store_true", help="simulated camera and robot")
    source.add_argument("--tcp", type=_host_port, metavar="H:P", help="Polaris TCP data port")
    source.add_argument("--udp", type=_port, metavar="P", help="receive list-mode UDP on port P")
    source.add_argument("--serial", metavar="DEV", help="serial device, e.g. /dev/ttyUSB0")
    source.add_argument(
        "--replay", type=Path, metavar="BAG", help="rosbag2 / .mcap, or a .plm[.gz] recording"
    )
    parser.add_argument(
        "--params",
        type=Path,
        action="append",
        default=[],
        metavar="F",
        help="ROS 2 params file (sections per node name); repeatable, later files win",
    )
    parser.add_argument(
        "--scenario",
        help=f"--sim: scenario YAML or bundled name, e.g. demo_short (default {DEFAULT_SCENARIO})",
    )
    parser.add_argument("--seed", type=int, default=0, help="--sim: Monte Carlo seed")
    parser.add_argument(
        "--time-scale",
        type=float,
        metavar="X",
        help="--sim: run on simulated time, X times faster than the wall clock (/clock)",
    )
    parser.add_argument(
        "--control-port", type=int, metavar="P", help="--tcp: control port (default P-1; 0: none)"
    )
    parser.add_argument("--udp-bind", default="127.0.0.1", help="--udp: address to listen on")
    parser.add_argument("--rate", type=float, default=1.0, help="--replay: speed factor")
    parser.add_argument("--no-planner", action="store_true", help="do not start fim_planner")
    parser.add_argument(
        "--view",
        nargs="?",
        const=8765,
        type=int,
        metavar="PORT",
        help="also serve the live topics to the Foxglove app on 127.0.0.1:PORT (default 8765)",
    )
    parser.add_argument(
        "--state-dir",
        type=Path,
        help="where the mapper snapshot and planner state live (default: the nodes' own, "
        "~/.ros/gamma_loc; with --sim or --replay a fresh temporary directory)",
    )
    parser.add_argument(
        "--fresh", action="store_true", help="do not restore a previous map or mission"
    )
    parser.add_argument(
        "--stop-timeout", type=float, default=10.0, help="seconds each node gets to stop (SIGINT)"
    )
    choice = parser.add_mutually_exclusive_group()
    names = ", ".join(NODE_ALIASES)
    choice.add_argument("--only", type=_names, metavar="A,B", help=f"start only these ({names})")
    choice.add_argument("--except", dest="exclude", type=_names, metavar="A,B",
                        help="start all but these")  # fmt: skip


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _scenario(args: argparse.Namespace) -> Any:
    """(path, Scenario) from --scenario: a file or a bundled name, as ``simulate``/``demo``."""
    from gamma_loc.sim.scenario import find_scenario, load_scenario

    name = args.scenario if args.scenario is not None else DEFAULT_SCENARIO
    try:
        path = find_scenario(name)
        return path, load_scenario(path)
    except ValueError as err:  # ScenarioError names file and key
        raise CliError(str(err)) from None


def _scenario_node_settings(scenario: Any, path: Path) -> dict[str, dict[str, Any]]:
    """The scenario's ``extra.demo.nodes`` (the settings its runs are tuned for), checked
    against the nodes' declared parameters like a params file."""
    from gamma_loc.tooling.node_graph import NODES
    from gamma_loc.tooling.params_check import check_node_values, declared

    nodes = ((scenario.extra or {}).get("demo") or {}).get("nodes") or {}
    if not isinstance(nodes, dict):
        raise InputError(path, "extra.demo.nodes: expected a mapping of node: {param: value}")
    specs = declared(NODES)
    for node, values in nodes.items():
        check_node_values(path, str(node), values or {}, specs, prefix="extra.demo.nodes.")
    return {str(n): dict(v or {}) for n, v in nodes.items()}


def _sim_parameters(
    args: argparse.Namespace, scenario: Any, path: Path, mode_params: dict[str, dict]
) -> dict[str, dict[str, Any]]:
    """--sim: what the world implies, then the scenario's own node settings (users' --params
    still win); with --time-scale every node on /clock."""
    from gamma_loc.tooling import node_graph as ng

    per_node = ng.scenario_parameters(scenario)
    for node, values in _scenario_node_settings(scenario, path).items():
        per_node.setdefault(node, {}).update(values)
    if args.time_scale is not None:
        if not 0 < args.time_scale <= 1000:
            raise CliError(f"--time-scale must be in (0, 1000], got {args.time_scale:g}")
        for node in ng.NODES:
            mode_params[node]["use_sim_time"] = True
    return per_node


def _view_spec(args: argparse.Namespace, gamma_loc: str) -> Any:
    """--view: ``gamma-loc view`` beside the nodes (the live map without RViz)."""
    from gamma_loc.tooling.supervisor import ProcessSpec

    if not 0 < args.view < 65536:
        raise CliError(f"--view: the port must be in 1..65535, got {args.view}")
    argv = [gamma_loc, "view", "--port", str(args.view)]
    if args.time_scale is not None or args.replay is not None:
        argv.append("--use-sim-time")
    return ProcessSpec("view", argv, description=f"Foxglove: ws://127.0.0.1:{args.view}")


def _sim_clock_spec(args: argparse.Namespace) -> Any:
    """--time-scale: a /clock publisher running simulated time that fast (as ``demo`` does)."""
    import sys

    from gamma_loc.tooling.supervisor import ProcessSpec

    argv = [sys.executable, "-m", "gamma_loc.tooling.sim_clock", "--scale", f"{args.time_scale:g}"]
    return ProcessSpec("clock", argv, description=f"/clock at {args.time_scale:g}x wall time")


def _check_recording(path: Path) -> None:
    """Refuse a file that is no recording now: the driver would retry opening it forever."""
    from gamma_loc.polaris.recording import load_hits

    load_hits(path)  # RecordingError (an InputError) names the file and the problem


def _check_params_file(path: Path) -> None:
    """Every section a gamma_loc node, every key one of its declared parameters, every value of
    the declared type and range: rcl would otherwise ignore a typo and run on the defaults."""
    from gamma_loc.tooling.params_check import check_params_file

    check_params_file(path)  # InputError: file, key and the closest valid name


def _bag_topics(path: Path) -> list[str]:
    from msg_adapters.bag import BagError, bag_topics

    try:
        return [t.name for t in bag_topics(path)]
    except BagError as err:
        raise CliError(str(err)) from None


# Short names for --only / --except (the full process names work as well).
NODE_ALIASES = {
    "camera": "sim_camera", "driver": "camera_driver", "imager": "mlem_imager",
    "mapper": "radiation_mapper", "planner": "fim_planner", "robot": "sim_robot",
}  # fmt: skip


def _names(text: str) -> list[str]:
    known = {*NODE_ALIASES.values(), "play"}
    names = [NODE_ALIASES.get(n.strip(), n.strip()) for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in known]
    if not names or bad:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected names from {', '.join([*NODE_ALIASES, *sorted(known)])}"
        )
    return names


def select_processes(specs: list[Any], args: argparse.Namespace) -> list[Any]:
    """The processes ``--only`` / ``--except`` keep. The simulated camera serves the driver on
    this host's loopback: with --sim the two go together."""
    only, exclude = getattr(args, "only", None), getattr(args, "exclude", None)
    if not only and not exclude:
        return specs
    if only:
        kept = [s for s in specs if s.name in only]
    else:
        kept = [s for s in specs if s.name not in exclude]
    names = {s.name for s in kept}
    if args.sim and len(names & {"sim_camera", "camera_driver"}) == 1:
        raise CliError("--sim: sim_camera (camera) and camera_driver (driver) run on one host")
    if not kept:
        raise CliError("--only / --except leave no process to start")
    return kept


def plan(args: argparse.Namespace, workdir: Path) -> list[Any]:
    """The processes to start, with their parameter files written into ``workdir``."""
    from gamma_loc.tooling import node_graph as ng
    from gamma_loc.tooling.supervisor import ProcessSpec

    if (args.scenario is not None or args.time_scale is not None) and not args.sim:
        raise CliError("--scenario and --time-scale need --sim")
    if args.control_port is not None and args.tcp is None:
        raise CliError("--control-port needs --tcp")
    for f in args.params:
        if not f.is_file():
            raise InputError(f, "no such params file")
        _check_params_file(f)
    nodes = ["camera_driver", "mlem_imager", "radiation_mapper", "fim_planner"]
    scenario_params: dict[str, dict] = {}
    mode_params: dict[str, dict] = {n: {} for n in ng.NODES}
    extra: list[ProcessSpec] = []
    gamma_loc = ng.find_executable("gamma-loc")
    driver = mode_params["camera_driver"]
    replay_bag = args.replay is not None and not args.replay.name.endswith((".plm", ".plm.gz"))

    if args.sim:
        scenario_path, scenario = _scenario(args)
        scenario_params = _sim_parameters(args, scenario, scenario_path, mode_params)
        port, control = _free_port(), _free_port()
        extra.append(
            ProcessSpec(
                "sim_camera",
                [
                    *(gamma_loc, "sim-camera", "--scenario", str(scenario_path)),
                    *(
                        "--tcp",
                        str(port),
                        "--control-port",
                        str(control),
                        "--seed",
                        str(args.seed),
                    ),
                    *(["--use-sim-time"] if args.time_scale is not None else []),
                ],
                description=f"{scenario_path.name}, serving 127.0.0.1:{port}",
            )
        )
        driver.update(transport="tcp", host="127.0.0.1", port=port, control_port=control)
        nodes.append("sim_robot")
        if args.time_scale is not None:
            extra.insert(0, _sim_clock_spec(args))
        mode_params["mlem_imager"]["publish_mount"] = True  # the scenario's mount: on /tf_static
    elif args.tcp is not None:
        host, port = args.tcp
        control = port - 1 if args.control_port is None else args.control_port
        if control < 1 and args.control_port is None:  # never "none" without saying so
            print(f"up: warning: --tcp port {port} has no port P-1 for the control port: "
                  "none used (give --control-port P)", file=__import__("sys").stderr, flush=True)
        driver.update(transport="tcp", host=host, port=port, control_port=control)
    elif args.udp is not None:
        driver.update(transport="udp", udp_port=args.udp, udp_bind=args.udp_bind)
    elif args.serial is not None:
        driver.update(transport="serial", serial_device=args.serial)
    elif not replay_bag:
        if not args.replay.is_file():
            raise InputError(args.replay, "no such recording")
        _check_recording(args.replay)
        driver.update(transport="file", file=str(args.replay.resolve()), rate=args.rate)
    else:
        if not args.replay.exists():
            raise InputError(args.replay, "no such bag (file or directory)")
        if not args.rate > 0:
            raise CliError(f"--rate must be > 0, got {args.rate}")
        in_bag = _bag_topics(args.replay)
        inputs = [t for t in ("/gamma_camera/events", "/odom") if t in in_bag]
        if not inputs:
            raise InputError(args.replay, "has neither /gamma_camera/events nor /odom")
        inputs += [t for t in ("/tf", "/tf_static") if t in in_bag]  # the poses, the mount
        from gamma_loc.cli.replay_config import replay_parameters

        for node, values in replay_parameters(args.replay).items():
            scenario_params.setdefault(node, {}).update(values)
        nodes.remove("camera_driver")
        if "/gamma_camera/events" not in in_bag:
            nodes.remove("mlem_imager")  # images come from the bag itself
            inputs += [t for t in ("/gamma_camera/image", "/gamma_camera/dwell") if t in in_bag]
        # The graph recomputes the map: only its inputs are replayed.
        extra.append(
            ProcessSpec(
                "play",
                [
                    *(gamma_loc, "play", str(args.replay), "--rate", str(args.rate)),
                    *("--topics", *inputs, "--wait-for-subscribers", *inputs[:1]),
                ],
                may_finish=True,
                description=f"{args.replay} ({', '.join(inputs)})",
            )
        )
        for n in ng.NODES:
            mode_params[n]["use_sim_time"] = True
    if args.no_planner and "fim_planner" in nodes:
        nodes.remove("fim_planner")

    state_dir = args.state_dir
    if state_dir is None and (args.sim or replay_bag):
        state_dir = workdir / "state"  # a simulated or replayed run starts from nothing
    if state_dir is not None:
        state_dir.mkdir(parents=True, exist_ok=True)
        mode_params["radiation_mapper"]["snapshot_path"] = str(state_dir / "radiation_map.npz")
        mode_params["fim_planner"]["state_file"] = str(state_dir / "fim_planner_state.json")
    if args.fresh:
        mode_params["radiation_mapper"]["restore"] = False
        mode_params["fim_planner"]["restore"] = False

    if args.view is not None:
        extra.append(_view_spec(args, gamma_loc))
    scenario_file = ng.write_params_file(workdir / "scenario_params.yaml", scenario_params)
    mode_file = ng.write_params_file(workdir / "mode_params.yaml", mode_params)
    specs = list(extra)
    for node in nodes:
        files = [ng.default_params_file(node), scenario_file, *args.params, mode_file]
        specs.append(ProcessSpec(node, ng.node_command(node, [f for f in files if f is not None])))
    return _gate_clock(select_processes(specs, args))


def _gate_clock(specs: list[Any]) -> list[Any]:
    """--time-scale: the clock creeps until the camera's first events arrive and this host's
    imager and robot are up (sim_clock's doc: at 10x a clock running while the graph starts
    spends the first dwells before the camera serves); without the camera here it runs from the
    start."""
    names = {s.name for s in specs}
    clock = next((s for s in specs if s.name == "clock"), None)
    if clock is not None and "camera_driver" in names:
        clock.argv.append("--start-on-events")
        for node in ("mlem_imager", "sim_robot"):
            clock.argv += ["--wait-for", node] if node in names else []
    return specs


def run(args: argparse.Namespace) -> int:
    from gamma_loc.tooling.supervisor import Supervisor

    if args.stop_timeout <= 0:
        raise CliError(f"--stop-timeout must be > 0, got {args.stop_timeout}")
    with tempfile.TemporaryDirectory(prefix="gamma-loc-up-") as tmp:
        try:
            specs = plan(args, Path(tmp))
        except FileNotFoundError as err:
            raise CliError(str(err), code=1) from None
        env = dict(os.environ)
        env.update(
            PYTHONUNBUFFERED="1", RCUTILS_LOGGING_BUFFERED_STREAM="0", RCUTILS_COLORIZED_OUTPUT="0"
        )
        supervisor = Supervisor(specs, env=env)
        stop = threading.Event()
        previous = {
            sig: signal.signal(sig, lambda *_: stop.set())
            for sig in (signal.SIGINT, signal.SIGTERM)
        }
        try:
            try:
                supervisor.start()
            except RuntimeError as err:
                raise CliError(str(err), code=1) from None
            for child in supervisor.children:
                spec = child.spec
                detail = f", {spec.description}" if spec.description else ""
                supervisor.log("up", f"started {spec.name} (pid {child.proc.pid}{detail})")
            supervisor.log("up", f"{len(specs)} processes running; Ctrl-C to stop")
            failure = _watch(supervisor, stop)
        finally:
            killed = supervisor.stop(args.stop_timeout) if supervisor.children else []
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        if killed:
            supervisor.log("up", "had to kill (no clean stop): " + ", ".join(killed))
        if failure is not None:
            raise CliError(failure, code=1)
        unclean = {n: c for n, c in supervisor.exit_codes().items() if c not in (0, None)}
        if killed or unclean:
            detail = ", ".join(f"{n} ({c})" for n, c in unclean.items())
            raise CliError(f"stopped, but not cleanly: {detail or ', '.join(killed)}", code=1)
        supervisor.log("up", "all stopped cleanly")
    return 0


def _watch(supervisor: Any, stop: threading.Event) -> str | None:
    """Wait for Ctrl-C (None) or the first unexpected exit (its description)."""
    while not stop.wait(0.1):
        for child in supervisor.poll():
            if child.spec.may_finish and child.proc.returncode == 0:
                supervisor.log("up", f"{child.name} finished; the others keep running")
                continue
            time.sleep(0.2)  # a Ctrl-C reaching a child first is not a failure
            if stop.is_set():
                return None
            return f"{child.name} {supervisor.why(child)}; stopped the others"
    return None
