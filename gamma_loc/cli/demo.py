"""``gamma-loc demo [--out DIR] [--scenario F] [--seed N]``: a closed-loop mission over DDS.

Starts the simulated camera (``gamma-loc sim-camera`` following ``/odom``), ``camera_driver``,
``mlem_imager``, ``radiation_mapper``, ``fim_planner`` and ``sim_robot`` as separate processes on
simulated time: this process publishes ``/clock`` ``--speed`` times faster than the wall clock and
every node runs with ``use_sim_time``. While the planner digests a dwell (from the dwell record to
its next goal) the clock holds, so processing latency does not pass as mission time. Everything on
the graph is recorded to ``run.mcap`` (log times on the simulated clock), and, as ``gamma-loc
record`` does, the nodes' mount, bounds, voxel size and isotopes on ``/gamma_loc/config``
(``gamma_loc.tooling.config_store``), so ``gamma-loc map run.mcap`` and ``up --replay`` need no
flag. At the end it writes

- ``summary.json``: success (the mission converged and the estimate is within 10 cm of a true
  source), stop reason, error_m, waypoints, dwell_s, distance_m, sources, and run facts;
- ``map.ply``: the mapper's final voxels (m_p >= 0.5), ``mission.png``: top and side views;
- ``scenario.yaml`` (the scenario with the start used), ``params.yaml``, ``nodes.log``, ``state/``.

The default scenario is the paper's Table II setting
(``config/scenarios/table2_cs137_500uci.yaml``); the start is drawn from ``--seed`` unless
``--start`` is given. A scenario's ``extra.demo`` block
may set ``speed``, ``start_margin`` and per-node parameters (``nodes: {node: {param: value}}``).
"""

from __future__ import annotations

import argparse
import fcntl
import json
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gamma_loc.cli.errors import CliError, InputError

HELP = "closed-loop active mission in simulation, nodes over DDS"
DEFAULT_SCENARIO = "table2_cs137_500uci"
SUCCESS_ERROR_M = 0.10
SIM_T0 = 10.0  # s: simulated time starts here (0 reads as "no time yet" to some code)
CLOCK_PERIOD_S = 0.01  # wall seconds between /clock messages
GATE_TIMEOUT_S = 20.0  # wall: the clock never holds longer than this for the planner
# sim s the simulated camera may fall behind the clock: it waits for the odometry of an interval,
# and the driver re-anchors its tick -> ROS offset on a stream later than its resync threshold
# (2 s), which would misdate events by the lag. Below the imager's settle_time (1 s).
CAMERA_LAG_S = 0.5
NODES = ("camera_driver", "mlem_imager", "radiation_mapper", "fim_planner", "sim_robot")
OUTPUTS = ("run.mcap", "summary.json", "map.ply", "mission.png", "nodes.log", "params.yaml")


def _xyz(text: str) -> np.ndarray:
    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r}: expected x,y,z") from err
    if v.shape != (3,) or not np.isfinite(v).all():
        raise argparse.ArgumentTypeError(f"{text!r}: expected x,y,z")
    return v


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number > 0")
    return v


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("demo_out"), help="output directory")
    parser.add_argument(
        "--scenario", default=DEFAULT_SCENARIO, help="scenario YAML or bundled name"
    )
    parser.add_argument("--seed", type=int, default=0, help="start position and Monte Carlo seed")
    parser.add_argument("--start", type=_xyz, help="start x,y,z instead of a random one")
    parser.add_argument("--step", help="'adaptive' or a fixed step in metres (default: scenario)")
    parser.add_argument("--speed", type=_positive, help="simulated seconds per wall second")
    parser.add_argument(
        "--timeout", type=_positive, default=900.0, help="wall seconds before giving up"
    )


# --- set-up -------------------------------------------------------------------------------------


@dataclass
class DemoSetup:
    scenario: Any
    scenario_path: Path
    raw: dict
    start: np.ndarray
    q0: float
    speed: float
    node_params: dict[str, dict[str, Any]]
    truths: np.ndarray


def _load_scenario(name: str):
    import yaml

    from gamma_loc.sim.scenario import find_scenario, load_scenario

    try:
        path = find_scenario(name)
        scenario = load_scenario(path)
    except ValueError as err:  # ScenarioError: "<file>: <key>: <reason>"
        raise CliError(str(err)) from None
    except OSError as err:
        raise InputError(name, str(err)) from None
    raw = yaml.safe_load(Path(path).read_text())
    return path, scenario, raw


def random_start(scenario, seed: int, margin: float) -> np.ndarray:
    """A start drawn uniformly inside the bounds less ``margin``, at least 2 m from every source
    and outside every obstacle (the Table II protocol: a random start in the space); a ground
    robot (``robot.planar``) keeps the scenario's start height."""
    rng = np.random.default_rng(seed)
    bounds = np.asarray(scenario.bounds, dtype=float)
    sources = np.array([s.position for s in scenario.sources]).reshape(-1, 3)
    robot = scenario.robot
    planar = robot is not None and robot.planar
    lo, hi = bounds[0] + margin, bounds[1] - margin
    for _ in range(1000):
        p = rng.uniform(lo, hi)
        if planar:
            p[2] = float(robot.start[2])
        if len(sources) and np.min(np.linalg.norm(sources - p, axis=1)) < 2.0:
            continue
        if any(
            np.all(p >= b.min - margin) and np.all(p <= b.max + margin) for b in scenario.obstacles
        ):
            continue
        return p
    raise CliError(f"no start {margin} m inside the bounds, off the obstacles, 2 m from sources")


def plan_setup(args: argparse.Namespace) -> DemoSetup:
    from gamma_loc.sim.camera import CameraSimulator
    from gamma_loc.tooling import node_graph as ng

    path, sc, raw = _load_scenario(args.scenario)
    if not sc.sources:
        raise InputError(path, "sources: the demo needs at least one source")
    demo = dict((sc.extra or {}).get("demo") or {})
    truths = np.array([s.position for s in sc.sources], dtype=float)
    speed = float(args.speed or demo.get("speed", 10.0))
    margin = float(demo.get("start_margin", 1.0))
    if args.start is not None:
        start = args.start
        if not sc.contains(start):
            raise CliError(f"--start {start.tolist()} is outside the bounds {sc.bounds.tolist()}")
    else:
        start = random_start(sc, args.seed, margin)
    # Q0 of the planner's range model: photons/s striking the crystal at 1 m from the strongest
    # source, from the camera model (the paper assumes the source strength known).
    cam = CameraSimulator(sc.world(), seed_or_rng=0)
    q0 = max(cam.q0(i) for i in range(len(sc.sources)))

    per_node = ng.scenario_parameters(sc)
    for node in NODES:
        per_node.setdefault(node, {})["use_sim_time"] = True
    per_node["sim_robot"]["start"] = [float(v) for v in start]
    per_node["fim_planner"]["q0"] = float(q0)
    from gamma_loc.tooling.params_check import check_node_values, declared

    specs = declared(NODES)
    for node, values in (demo.get("nodes") or {}).items():
        check_node_values(path, str(node), values or {}, specs, prefix="extra.demo.nodes.")
        per_node[node].update(values or {})
    if args.step is not None:
        if args.step == "adaptive":
            per_node["fim_planner"]["step_mode"] = "adaptive"
        else:
            try:
                step = float(args.step)
            except ValueError:
                raise CliError(f"--step {args.step!r}: 'adaptive' or metres") from None
            per_node["fim_planner"].update(step_mode="fixed", fixed_step=step)
    raw = dict(raw)
    raw["robot"] = {**(raw.get("robot") or {}), "start": [float(v) for v in start]}
    return DemoSetup(sc, Path(path), raw, start, q0, speed, per_node, truths)


def warm_caches(setup: DemoSetup) -> float:
    """Run the decoder, Monte Carlo, imaging and mapping kernels once here, so that numba's
    on-disk cache holds them before the nodes start: a node compiling for seconds on its first
    dwell would let simulated time run on unattended. Returns the seconds it took."""
    from gamma_loc.geometry import make_pose
    from gamma_loc.imaging.pipeline import image_dwell, to_dwell_image
    from gamma_loc.mapping.occupancy.radiation_map import RadiationMap
    from gamma_loc.polaris.codec import warm_up_decoder
    from gamma_loc.sim.camera import CameraSimulator

    t0 = time.perf_counter()
    warm_up_decoder()
    pose = make_pose(setup.truths[0] + np.array([1.0, 0.0, 0.0]))
    hits, _ = CameraSimulator(setup.scenario.world(), seed_or_rng=1).simulate(pose, 1.0)
    isotopes = setup.node_params["mlem_imager"].get("isotopes") or ["Cs-137"]
    result = image_dwell(hits, str(isotopes[0]))
    rmap = RadiationMap(setup.scenario.bounds)
    rmap.update(to_dwell_image(result, 0, 0.0, 1.0, pose))
    rmap.sources()
    _warm_fit(setup, str(isotopes[0]))
    return time.perf_counter() - t0


def _warm_fit(setup: DemoSetup, isotope: str) -> None:
    """The list-mode fit's kernels (the mapper's ``estimator: fit``): compiled cold, its first
    fit took 65 s in the graph, a minute of simulated time with no map."""
    from gamma_loc.geometry import make_pose
    from gamma_loc.imaging.pipeline import image_dwell
    from gamma_loc.mapping.estimate import DwellCones, SourceFitter
    from gamma_loc.sim.camera import CameraSimulator

    cam = CameraSimulator(setup.scenario.world(), seed_or_rng=2)
    store = None
    for dx in np.eye(3):
        pose = make_pose(setup.truths[0] + dx)
        result = image_dwell(cam.simulate(pose, 2.0)[0], isotope)
        store = store or DwellCones(result.window.label)
        store.add(result.cone_set, pose, 2.0)
    if store is not None and store.n:
        SourceFitter(setup.scenario.bounds).fit(store.data(), setup.truths[:1], store.label)


def _imager_value(setup: DemoSetup, name: str) -> float:
    """An mlem_imager parameter as the node will see it: the demo's value, else the one in its
    shipped parameter file (``config/mlem_imager.yaml`` lists every parameter)."""
    from gamma_loc.tooling.node_graph import shipped_parameters

    values = {**shipped_parameters("mlem_imager"), **setup.node_params["mlem_imager"]}
    if name not in values:
        raise CliError(f"mlem_imager.{name}: not in config/mlem_imager.yaml", code=1)
    return float(values[name])


def _claim_domain_id() -> tuple[int, Any]:
    """The caller's ROS_DOMAIN_ID if set, else a free one in 100..199 (held by a lock file) so
    that two demos on one machine do not see each other."""
    if os.environ.get("ROS_DOMAIN_ID"):
        return int(os.environ["ROS_DOMAIN_ID"]), None
    start = os.getpid() % 100
    for i in range(100):
        dom = 100 + (start + i) % 100
        f = open(f"/tmp/gamma_loc_ros_domain_{dom}.lock", "w")  # noqa: SIM115 - held for the run
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        return dom, f
    raise CliError("no free ROS_DOMAIN_ID in 100..199", code=1)


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def process_specs(setup: DemoSetup, out: Path, seed: int) -> list[Any]:
    import yaml

    from gamma_loc.tooling import node_graph as ng
    from gamma_loc.tooling.supervisor import ProcessSpec

    state = out / "state"
    state.mkdir(parents=True, exist_ok=True)
    params = setup.node_params
    params["radiation_mapper"].update(
        snapshot_path=str(state / "radiation_map.npz"), restore=False
    )
    params["fim_planner"].update(state_file=str(state / "fim_planner_state.json"), restore=False)
    port, control = _free_port(), _free_port()
    params["camera_driver"].update(
        transport="tcp", host="127.0.0.1", port=port, control_port=control
    )
    scenario_file = out / "scenario.yaml"
    scenario_file.write_text(yaml.safe_dump(setup.raw, sort_keys=False))
    params_file = ng.write_params_file(out / "params.yaml", params)
    camera = [
        ng.find_executable("gamma-loc"),
        *("sim-camera", "--scenario", str(scenario_file), "--use-sim-time"),
        *("--tcp", str(port), "--control-port", str(control), "--seed", str(seed)),
    ]
    specs = [ProcessSpec("sim_camera", camera)]
    for node in NODES:
        files = [ng.default_params_file(node), params_file]
        specs.append(ProcessSpec(node, ng.node_command(node, [f for f in files if f is not None])))
    return specs


# --- the run ------------------------------------------------------------------------------------


@dataclass
class ClockGate:
    """When simulated time holds: from a dwell record until the planner's next state message,
    while that state says it is planning (waiting for the map, deciding), while a dwell is
    overdue (the imager's first dwell, say, can take seconds of JIT to image), and while the
    simulated camera is more than CAMERA_LAG_S behind (it serves an interval once the robot's
    odometry for it has come). A dwell ends by ``max_dwell`` at the latest, so a stop with no
    record by then is overdue. No hold lasts longer than GATE_TIMEOUT_S of wall time."""

    dwell_limit_s: float  # settle_time + max_dwell (+ margin): the longest a dwell can take
    since: float | None = None  # wall time of a dwell record the planner has not answered yet
    states: int = 0  # planner state messages seen by then
    overdue_since: float | None = None
    camera_since: float | None = None  # wall time the camera fell behind
    camera_holds: int = 0  # times the clock waited for the camera

    def on_dwell_record(self, state_count: int) -> None:
        self.since = time.monotonic()
        self.states = state_count

    def holds(self, now: float, mon: Monitor, sim_s: float) -> bool:
        if self.since is not None and (
            mon.state_count > self.states or now - self.since > GATE_TIMEOUT_S
        ):
            self.since = None
        planning = mon.state.get("phase") == "planning"
        overdue = (
            mon.stand_since is not None
            and mon.records_since_stand == 0
            and sim_s >= mon.stand_since + self.dwell_limit_s
        )
        if not overdue:
            self.overdue_since = None
        elif self.overdue_since is None:
            self.overdue_since = now
        elif now - self.overdue_since > GATE_TIMEOUT_S:
            overdue = False  # the imager is not answering; let time run
        camera = self._camera_behind(now, mon, sim_s)
        return self.since is not None or planning or overdue or camera

    def _camera_behind(self, now: float, mon: Monitor, sim_s: float) -> bool:
        behind = mon.camera_served is not None and sim_s - mon.camera_served > CAMERA_LAG_S
        if not behind:
            self.camera_since = None
        elif self.camera_since is None:
            self.camera_since = now
            self.camera_holds += 1
        elif now - self.camera_since > GATE_TIMEOUT_S:
            return False  # the camera is not answering; let time run
        return behind


@dataclass
class Monitor:
    """What the demo watches on the graph: mission state, odometry, dwell records, goals and
    the source table (``/radiation_map/estimates``)."""

    gate: ClockGate
    state: dict[str, str] = field(default_factory=dict)
    state_count: int = 0
    estimates: list[Any] = field(default_factory=list)  # SourceEstimate, most confident first
    bad_estimates: int = 0  # source tables that could not be read
    dwell_records: int = 0
    goals: int = 0
    stand_since: float | None = None  # sim time the robot last came to a stop
    records_since_stand: int = 0
    camera_served: float | None = None  # sim time the simulated camera has served up to

    def subscribe(self, node) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import PointCloud2

        from gamma_loc.cli.sim_camera import SERVED_TOPIC
        from msg_adapters.qos import latched_qos

        latched = latched_qos(1)
        node.create_subscription(Clock, SERVED_TOPIC, self.on_camera_served, 10)
        node.create_subscription(DiagnosticArray, "/mission/state", self.on_state, latched)
        node.create_subscription(Odometry, "/odom", self.on_odom, 50)
        node.create_subscription(DiagnosticArray, "/gamma_camera/dwell", self.on_dwell, 16)
        node.create_subscription(PoseStamped, "/goal_pose", self.on_goal, latched)
        node.create_subscription(
            PointCloud2, "/radiation_map/estimates", self.on_estimates, latched
        )

    def on_state(self, msg) -> None:
        from msg_adapters.mission import state_from_message

        st = state_from_message(msg)
        if st:
            self.state = st
            self.state_count += 1

    def on_odom(self, msg) -> None:
        from msg_adapters.stamps import to_sec

        v = msg.twist.twist.linear
        standing = abs(v.x) + abs(v.y) + abs(v.z) == 0.0
        if not standing:
            self.stand_since = None
        elif self.stand_since is None:
            self.stand_since = to_sec(msg.header.stamp)
            self.records_since_stand = 0

    def on_camera_served(self, msg) -> None:
        from msg_adapters.stamps import to_sec

        self.camera_served = to_sec(msg.clock)

    def on_dwell(self, _msg) -> None:
        self.dwell_records += 1
        self.records_since_stand += 1
        self.gate.on_dwell_record(self.state_count)

    def on_goal(self, _msg) -> None:
        self.goals += 1

    def on_estimates(self, msg) -> None:
        from msg_adapters.estimates import estimates_from_message
        from msg_adapters.pointcloud import PointCloudError

        try:
            self.estimates = estimates_from_message(msg)
        except PointCloudError:
            self.bad_estimates += 1


@dataclass
class SimClock:
    """The simulated time this process publishes on ``/clock``."""

    publisher: Any
    ns: int = int(SIM_T0 * 1e9)

    @property
    def seconds(self) -> float:
        return self.ns * 1e-9

    def advance(self, wall_s: float, speed: float) -> None:
        self.ns += int(wall_s * speed * 1e9)

    def publish(self) -> None:
        from rosgraph_msgs.msg import Clock

        from msg_adapters.stamps import from_ns

        self.publisher.publish(Clock(clock=from_ns(self.ns)))


def _status_line(st: dict[str, str]) -> str:
    return (
        f"waypoint {st.get('waypoints', '0')}, dwell {float(st.get('dwell_s', 0)):.0f} s, "
        f"{float(st.get('distance_m', 0)):.1f} m, spread {float(st.get('spread_m', 'inf')):.3f} m"
        f", target {st.get('target_kind') or '-'}"
    )


def _progress(line: str) -> None:
    print(f"[demo] {line}", flush=True)


def _fresh_out(out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    for name in (*OUTPUTS, "scenario.yaml"):
        (out / name).unlink(missing_ok=True)
    shutil.rmtree(out / "state", ignore_errors=True)
    return out


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(PYTHONUNBUFFERED="1", RCUTILS_LOGGING_BUFFERED_STREAM="0")
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


def run_demo(args: argparse.Namespace) -> dict[str, Any]:
    from gamma_loc.tooling.supervisor import Supervisor

    out = _fresh_out(args.out)
    setup = plan_setup(args)
    domain, lock = _claim_domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    specs = process_specs(setup, out, args.seed)
    _progress(
        f"scenario {setup.scenario_path.name}, seed {args.seed}, start "
        f"{np.round(setup.start, 2).tolist()}, Q0 {setup.q0:.1f} photons/s at 1 m, "
        f"{setup.speed:g}x simulated time, ROS_DOMAIN_ID {domain}; logs in {out / 'nodes.log'}"
    )
    wall0 = time.monotonic()
    _progress(f"kernels warm ({warm_caches(setup):.1f} s)")
    log_file = open(out / "nodes.log", "w")  # noqa: SIM115 - closed in finally
    supervisor = Supervisor(specs, env=_child_env(), out=log_file)
    run = GraphRun(args, setup, supervisor, wall0)
    try:
        run.run()
    finally:
        killed = supervisor.stop(10.0) if supervisor.children else []
        log_file.close()
        if lock is not None:
            lock.close()
    return _finish(args, setup, run, killed, time.monotonic() - wall0)


@dataclass
class GraphRun:
    """One mission over the graph: start the processes, wait for the graph, drive simulated
    time until the planner stops (or something fails), everything recorded to ``run.mcap``."""

    args: argparse.Namespace
    setup: DemoSetup
    supervisor: Any
    wall0: float
    mon: Monitor = field(init=False)
    died: str | None = None  # why the mission did not run to its end
    sim_s: float = 0.0  # simulated seconds of mission (SIM_T0 not counted)
    bag: dict[str, Any] = field(default_factory=dict)  # the recorder's summary
    config_keys: list[str] = field(default_factory=list)  # stored on /gamma_loc/config

    def __post_init__(self) -> None:
        limit = _imager_value(self.setup, "settle_time") + _imager_value(self.setup, "max_dwell")
        self.mon = Monitor(ClockGate(limit + 0.5))

    def run(self) -> None:
        from rosgraph_msgs.msg import Clock

        from gamma_loc.tooling.config_store import store_config
        from gamma_loc.tooling.recorder import Recorder
        from gamma_loc.tooling.ros_context import ros_session

        with ros_session("gamma_loc_demo") as session:
            clock = SimClock(session.node.create_publisher(Clock, "/clock", 10))
            self.mon.subscribe(session.node)
            # every message is logged at the simulated time it arrived
            recorder = Recorder(
                session, self.args.out / "run.mcap", exclude=frozenset({"/clock"}),
                clock=lambda: clock.ns, verbose=False,
            )  # fmt: skip
            try:
                clock.publish()
                try:
                    self.supervisor.start()
                except RuntimeError as err:
                    raise CliError(str(err), code=1) from None
                n = len(self.supervisor.specs)
                _progress(f"started {n} processes; waiting for the graph")
                self.died = self._wait_for_graph(session)
                recorder.discover()
                if self.died is None:
                    wall = time.monotonic() - self.wall0
                    _progress(f"graph up after {wall:.1f} s; mission starts")
                    self.died = self._mission(session, clock, recorder)
                self.sim_s = clock.seconds - SIM_T0
                self.config_keys = store_config(session, recorder)  # as `record` does
            finally:
                recorder.close()
            self.bag = recorder.summary()

    def _wait_for_graph(self, session) -> str | None:
        """None once every node is on the graph, the planner talks and the driver reads the
        camera (the simulated camera logs its data client); else why not."""
        node, supervisor = session.node, self.supervisor
        wanted = {"sim_camera", *NODES}
        camera = next(c for c in supervisor.children if c.name == "sim_camera")

        def ready() -> bool:
            return (
                wanted <= set(node.get_node_names())
                and self.mon.state_count > 0
                and any("data client" in line for line in list(camera.tail))
            )

        died = None
        if not session.spin_until(lambda: ready() or bool(supervisor.poll()), 180.0):
            missing = sorted(wanted - set(node.get_node_names()))
            died = f"graph not ready within 180 s (missing: {', '.join(missing) or '-'})"
        ended = [c for c in supervisor.children if c.proc.poll() is not None]
        if ended:
            died = f"{ended[0].name} {supervisor.why(ended[0])}"
        return died

    def _mission(self, session, clock: SimClock, recorder) -> str | None:
        """Drive simulated time until the planner stops the mission (None) or a failure."""
        mon, last_tick, last_print, next_discover = self.mon, time.monotonic(), "", 0.0
        while not session.stop.is_set():
            now = time.monotonic()
            if now - self.wall0 > self.args.timeout:
                return f"wall timeout ({self.args.timeout:g} s)"
            ended = self.supervisor.poll()
            if ended:
                return f"{ended[0].name} {self.supervisor.why(ended[0])}"
            if not mon.gate.holds(now, mon, clock.seconds):
                clock.advance(now - last_tick, self.setup.speed)
            last_tick = now
            clock.publish()
            if now >= next_discover:
                recorder.discover()
                next_discover = now + 0.5
            session.executor.spin_once(timeout_sec=CLOCK_PERIOD_S)
            line = _status_line(mon.state)
            if line != last_print:
                sim_s = clock.seconds - SIM_T0
                _progress(f"sim {sim_s:7.1f} s | wall {now - self.wall0:5.1f} s | {line}")
                last_print = line
            if mon.state.get("phase") == "stopped":
                _progress(f"mission stopped: {mon.state.get('stop_reason')}")
                session.spin_for(1.0)  # the last map and messages into the bag
                return None
        return None


def camera_path(bag: Path, mount) -> np.ndarray:
    """Camera positions (n, 3) in map from the run's bag: its /odom through its TF, as the nodes
    posed the camera (msg_adapters.tf.bag_camera_poses; without TF, /odom x ``mount``)."""
    from gamma_loc.geometry import pose_from_xyz_rpy
    from msg_adapters.bag import BagError
    from msg_adapters.tf import bag_camera_poses

    m = np.asarray(mount, dtype=float)
    try:
        found = bag_camera_poses(bag, "/odom", m if m.shape == (4, 4) else pose_from_xyz_rpy(m))
    except BagError:
        return np.zeros((0, 3))
    return np.array([found.poses[t][:3, 3] for t in sorted(found.poses)]).reshape(-1, 3)


def _sources_found(estimates: list[Any], truths: np.ndarray) -> list[dict[str, Any]]:
    """The source table as summary rows, each with its distance to the nearest true source."""
    return [
        {
            "x": float(e.position[0]),
            "y": float(e.position[1]),
            "z": float(e.position[2]),
            "isotope": e.isotope,
            "spread_m": float(e.spread_m),
            "error_m": float(np.min(np.linalg.norm(truths - e.position, axis=1))),
        }
        for e in estimates
    ]


def _write_map(out: Path) -> int:
    """``map.ply`` from the mapper's last snapshot; the voxels written (0 without one)."""
    from gamma_loc.mapping.export import write_ply
    from gamma_loc.mapping.occupancy.persistence import load_snapshot

    snapshot = out / "state" / "radiation_map.npz"
    if not snapshot.is_file():
        return 0
    rmap, _ = load_snapshot(snapshot)
    return write_ply(rmap, out / "map.ply")


def _waypoints(out: Path) -> np.ndarray:
    """(n, 3) dwell positions from the planner's state file."""
    planner_state = out / "state" / "fim_planner_state.json"
    if not planner_state.is_file():
        return np.zeros((0, 3))
    data = json.loads(planner_state.read_text())
    return np.array([d["position"] for d in data.get("dwells", [])]).reshape(-1, 3)


def _finish(args, setup: DemoSetup, run: GraphRun, killed: list[str], wall_s: float) -> dict:
    from gamma_loc.atomic_write import atomic_write_text

    out: Path = args.out
    st, died = run.mon.state, run.died
    sources = _sources_found(run.mon.estimates, setup.truths)
    error_m = sources[0]["error_m"] if sources else math.inf
    stop_reason = st.get("stop_reason", "") if died is None else ""
    success = died is None and stop_reason == "converged" and error_m <= SUCCESS_ERROR_M
    spread_m = float(st.get("spread_m", "inf")) if st else None
    summary = {
        "success": bool(success),
        "stop_reason": stop_reason or (died or "not stopped"),
        "error_m": error_m if math.isfinite(error_m) else None,
        "waypoints": int(st.get("waypoints", 0)),
        "dwell_s": float(st.get("dwell_s", 0.0)),
        "distance_m": float(st.get("distance_m", 0.0)),
        "elapsed_s": float(st.get("elapsed_s", 0.0)),
        "spread_m": spread_m if spread_m is not None and math.isfinite(spread_m) else None,
        "sources": sources,
        "truth": [{"x": float(t[0]), "y": float(t[1]), "z": float(t[2])} for t in setup.truths],
        "start": [float(v) for v in setup.start],
        "scenario": str(setup.scenario_path),
        "seed": int(args.seed),
        "step_mode": setup.node_params["fim_planner"].get("step_mode", "adaptive"),
        "q0_photons_per_s": setup.q0,
        "speed": setup.speed,
        "camera_holds": run.mon.gate.camera_holds,  # the clock waited for the simulated camera
        "sim_s": run.sim_s,
        "wall_s": wall_s,
        "failure": died,
        "killed": killed,
        "map_voxels": _write_map(out),
        "bag": run.bag,
        "bag_config": run.config_keys,
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
    _mission_png(out / "mission.png", setup, summary, _waypoints(out))
    return summary


def _mission_png(path: Path, setup: DemoSetup, summary: dict, waypoints) -> None:
    from gamma_loc.eval.mission_figure import mission_figure

    traj = camera_path(path.parent / "run.mcap", setup.scenario.camera_mount)
    best = summary["sources"][:1]
    est = np.array([[s["x"], s["y"], s["z"]] for s in best]).reshape(-1, 3)
    error_m = summary["error_m"] if summary["error_m"] is not None else math.inf
    title = (
        f"{setup.scenario_path.stem}, seed {summary['seed']}: {summary['stop_reason']}, "
        f"error {error_m * 100:.1f} cm, {summary['waypoints']} waypoints, "
        f"{summary['dwell_s'] / 60:.1f} min dwell, {summary['distance_m']:.1f} m"
    )
    boxes = [(b.min, b.max) for b in setup.scenario.obstacles]
    mission_figure(
        path, setup.scenario.bounds, traj, waypoints, est, setup.truths, title, obstacles=boxes
    )


def run(args: argparse.Namespace) -> int:
    summary = run_demo(args)
    err = summary["error_m"]
    _progress(
        f"{'SUCCESS' if summary['success'] else 'FAILED'}: {summary['stop_reason']}, error "
        f"{'-' if err is None else f'{err * 100:.1f} cm'}, {summary['waypoints']} waypoints, "
        f"{summary['dwell_s'] / 60:.1f} min dwelling, {summary['distance_m']:.1f} m travelled, "
        f"{summary['sim_s']:.0f} s simulated in {summary['wall_s']:.0f} s; outputs in {args.out}"
    )
    if summary["failure"]:
        print(f"gamma-loc demo: {summary['failure']}", file=sys.stderr)
    return 0 if summary["success"] else 1
