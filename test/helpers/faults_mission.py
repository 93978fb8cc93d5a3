"""A closed-loop mission as separate processes on the wall clock, whose nodes a test can kill.

``gamma-loc demo`` runs the same graph but supervises it (a dead node ends the demo) and drives
simulated time; a fault test needs to kill one node with SIGKILL and start it again while the
others go on. :class:`Mission` starts ``gamma-loc sim-camera`` (following ``/odom``),
``camera_driver``, ``mlem_imager``, ``radiation_mapper``, ``fim_planner`` and ``sim_robot``, each
a :class:`ros_harness.ConsoleProcess` with the shipped parameter file plus this mission's, and
watches ``/mission/state``, ``/radiation_map/sources``, ``/goal_pose`` and the dwell records.
A strong source and a fast robot keep a mission short on the wall clock.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from ros_harness import ConsoleProcess, spin_until

SOURCE = [4.0, 2.6, 1.4]
SCENARIO = {
    "name": "fault_mission",
    "bounds": [[0.0, 0.0, 0.0], [6.0, 5.0, 3.0]],
    "sources": [{"isotope": "Cs-137", "activity_uCi": 10000.0, "position": SOURCE}],
    "background_cps": 5.0,
    "robot": {"start": [0.8, 0.8, 0.8], "speed": 1.0, "planar": False},
    "camera_mount": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
}
NODE_PARAMS = {
    "mlem_imager": {"min_cones": 150, "max_dwell": 20.0, "settle_time": 0.5},
    "fim_planner": {
        "step_mode": "adaptive",
        "standoff": 1.5,
        "stop_spread": 0.15,
        "time_limit": 900.0,
        "map_wait": 10.0,
        "state_period": 0.5,
    },
    "radiation_mapper": {},
    "camera_driver": {"reconnect_max_s": 0.5},
    "sim_robot": {},
}
NODES = ("camera_driver", "mlem_imager", "radiation_mapper", "fim_planner", "sim_robot")


@dataclass
class Watch:
    states: list[dict[str, str]] = field(default_factory=list)
    sources: list = field(default_factory=list)  # PoseArray messages
    goals: list = field(default_factory=list)  # (wall time, PoseStamped)
    records: list[tuple[float, dict[str, str]]] = field(default_factory=list)
    odom: list = field(default_factory=list)  # last Odometry only
    still_since: float | None = None  # wall (monotonic) time the robot last stopped

    @property
    def state(self) -> dict[str, str]:
        return self.states[-1] if self.states else {}

    def estimate(self) -> np.ndarray | None:
        if not self.sources or not self.sources[-1].poses:
            return None
        p = self.sources[-1].poses[0].position
        return np.array([p.x, p.y, p.z])

    def position(self) -> np.ndarray | None:
        if not self.odom:
            return None
        p = self.odom[-1].pose.pose.position
        return np.array([p.x, p.y, p.z])


class Mission:
    def __init__(
        self,
        ros_node,
        workdir: Path,
        proxy: bool = False,
        scenario: dict | None = None,
        node_params: dict[str, dict] | None = None,
    ) -> None:
        """``proxy``: the driver reads the camera through a :class:`faults_net.TcpFaultProxy`
        (``self.proxy``), so that a test can reset the link. ``scenario`` replaces
        :data:`SCENARIO`; ``node_params`` are merged over :data:`NODE_PARAMS` per node."""
        from gamma_loc.sim.camera import CameraSimulator
        from gamma_loc.sim.scenario import parse_scenario
        from gamma_loc.tooling import node_graph as ng

        self.node = ros_node
        self.workdir = Path(workdir)
        scenario = SCENARIO if scenario is None else scenario
        self.truth = np.array(scenario["sources"][0]["position"])
        scenario_file = self.workdir / "scenario.yaml"
        scenario_file.write_text(yaml.safe_dump(scenario))
        sc = parse_scenario(scenario, scenario_file)
        per_node = ng.scenario_parameters(sc)
        for n in NODES:
            per_node.setdefault(n, {}).update(NODE_PARAMS.get(n, {}))
            per_node[n].update((node_params or {}).get(n, {}))
        state = self.workdir / "state"
        state.mkdir(exist_ok=True)
        self.snapshot = state / "radiation_map.npz"
        self.planner_state = state / "fim_planner_state.json"
        per_node["radiation_mapper"]["snapshot_path"] = str(self.snapshot)
        per_node["fim_planner"]["state_file"] = str(self.planner_state)
        per_node["fim_planner"]["q0"] = float(CameraSimulator(sc.world(), seed_or_rng=0).q0(0))
        from helpers.faults_ros import free_port

        port, control = free_port(), free_port()
        self.proxy = None
        driver_port = port
        if proxy:
            from helpers.faults_net import TcpFaultProxy

            self.proxy = TcpFaultProxy(("127.0.0.1", port))
            driver_port = self.proxy.port
        per_node["camera_driver"].update(
            transport="tcp", host="127.0.0.1", port=driver_port, control_port=control
        )
        params = ng.write_params_file(self.workdir / "params.yaml", per_node)
        self.args: dict[str, list[str]] = {}
        for n in NODES:
            files = [f for f in (ng.default_params_file(n), params) if f is not None]
            self.args[n] = ["--ros-args", *[a for f in files for a in ("--params-file", str(f))]]
        self.camera_args = [
            "sim-camera", "--scenario", str(scenario_file), "--tcp", str(port),
            "--control-port", str(control), "--seed", "3",
        ]  # fmt: skip
        self.procs: dict[str, ConsoleProcess] = {}
        self.old_logs: list[str] = []
        self.watch = Watch()
        self._subscribe()

    # -- graph ---------------------------------------------------------------------------------
    def _subscribe(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray, PoseStamped
        from nav_msgs.msg import Odometry

        from gamma_loc.nodes.common import latched_qos
        from gamma_loc.nodes.fim_planner import STATE_STATUS_NAME
        from msg_adapters.dwell import dwell_statuses

        w = self.watch

        def on_state(msg) -> None:
            for s in msg.status:
                if s.name == STATE_STATUS_NAME:
                    w.states.append({kv.key: kv.value for kv in s.values})

        def on_record(msg) -> None:
            for s in dwell_statuses(msg):
                w.records.append((time.monotonic(), {kv.key: kv.value for kv in s.values}))

        def on_odom(msg) -> None:
            v = msg.twist.twist.linear
            if abs(v.x) + abs(v.y) + abs(v.z) > 0:
                w.still_since = None
            elif w.still_since is None:
                w.still_since = time.monotonic()
            w.odom[:] = [msg]

        latched = latched_qos(1)
        self.node.create_subscription(DiagnosticArray, "/mission/state", on_state, latched)
        self.node.create_subscription(
            PoseArray, "/radiation_map/sources", w.sources.append, latched
        )
        self.node.create_subscription(
            PoseStamped, "/goal_pose", lambda m: w.goals.append((time.monotonic(), m)), latched
        )
        self.node.create_subscription(DiagnosticArray, "/gamma_camera/dwell", on_record, latched)
        self.node.create_subscription(Odometry, "/odom", on_odom, 10)

    def start(self, name: str) -> ConsoleProcess:
        if name == "sim_camera":
            proc = ConsoleProcess("gamma-loc", self.camera_args)
        else:
            proc = ConsoleProcess(name, self.args[name])
        self.procs[name] = proc
        return proc

    def start_all(self) -> None:
        self.start("sim_camera")
        for n in NODES:
            self.start(n)

    def kill(self, name: str) -> None:
        """SIGKILL: a crash, no shutdown hook runs."""
        proc = self.procs[name]
        proc.kill()
        self.old_logs.append(f"==== {name} (killed) ====\n{proc.output()}")
        proc.stop()

    def restart(self, name: str) -> ConsoleProcess:
        self.kill(name)
        return self.start(name)

    def stop(self) -> None:
        for proc in self.procs.values():
            proc.stop()
        if self.proxy is not None:
            self.proxy.close()

    def logs(self) -> str:
        tail = [f"==== {n} ====\n{p.output()[-3000:]}" for n, p in self.procs.items()]
        return "\n".join([*(log[-3000:] for log in self.old_logs), *tail])

    def dead(self) -> list[str]:
        return [n for n, p in self.procs.items() if not p.alive()]

    # -- waiting ---------------------------------------------------------------------------------
    def spin(self, cond, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if cond():
                return True
            if self.dead():
                return False
            spin_until(self.node, lambda: False, 0.1)
        return cond()

    def idle(self, seconds: float) -> None:
        """Spin (take in what arrives) for a while, whatever the processes do."""
        spin_until(self.node, lambda: False, seconds)

    def wait_ready(self, timeout: float = 120.0) -> bool:
        """Every node on the graph and the planner talking."""
        wanted = {"sim_camera", *NODES}
        return self.spin(
            lambda: wanted <= set(self.node.get_node_names()) and bool(self.watch.states), timeout
        )

    def waypoints(self) -> int:
        return int(self.watch.state.get("waypoints", "0"))

    def wait_waypoints(self, n: int, timeout: float = 120.0) -> bool:
        return self.spin(lambda: self.waypoints() >= n, timeout)

    def wait_done(self, timeout: float = 300.0) -> bool:
        return self.spin(lambda: self.watch.state.get("phase") == "stopped", timeout)

    def standing_since(self) -> float | None:
        """Wall time since which /odom has reported no motion (None while moving)."""
        return self.watch.still_since

    def error_m(self) -> float:
        est = self.watch.estimate()
        return float("inf") if est is None else float(np.linalg.norm(est - self.truth))
