"""The closed-loop mission with a node crashing (SIGKILL) or the camera link reset mid-mission.

Each test runs the whole graph as separate processes on the wall clock (``helpers.faults_mission``:
simulated camera following /odom, driver, imager, mapper, planner, robot), injects one fault
and requires that the mission still converges on the source (spread below ``stop_spread``,
estimate within 15 cm) and that the fault was really survived the way it should be:

- mapper killed: the restarted mapper restores every dwell of its snapshot, and at the end the
  map holds every dwell the imager made, those made while it was down included (the imager
  keeps the last 16 dwells latched);
- planner killed: the restarted planner restores its waypoints and decides its next goal from
  the mapper's latest estimate and the robot's current pose;
- imager killed mid-dwell: the dwell is redone from events after the restart (ids from 0
  again), and the planner takes it as the next waypoint;
- camera TCP link reset mid-dwell: the driver reconnects and that dwell completes.

These take about a minute each: ``-m long``. One pure-core test runs in the suite.
"""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
from helpers.faults_mission import Mission

from gamma_loc.imaging.dwells import DwellConfig, DwellTracker
from gamma_loc.listmode import HIT_DTYPE

MAX_ERROR_M = 0.15


def test_a_dwell_that_fills_faster_than_min_duration_is_kept():
    """Found by the mission tests: near a strong source 150 cones came in under min_duration,
    every dwell was discarded as too short, and the mission stalled."""
    tracker = DwellTracker(DwellConfig(settle_time=0.5, min_cones=10, min_duration=1.0))
    dwells = []
    for k in range(40):
        t = 0.1 * k
        dwells += tracker.add_odometry(t, np.eye(4))
        hits = np.zeros(40, HIT_DTYPE)
        hits["event"] = np.arange(40) // 2
        hits["t"] = t + np.repeat(np.linspace(0.0, 0.099, 20), 2)
        hits["energy"] = np.tile([200.0, 461.66], 20)  # Compton pairs summing to 661.66 keV
        hits["x"] = np.tile([0.001, -0.004], 20)
        dwells += tracker.add_events(hits)
    assert len(dwells) > 20 and tracker.discarded == 0
    assert all(d.reason == "min_cones" and d.duration < 1.0 for d in dwells)


def mapper_dwells(log: str) -> int:
    """The mapper's last 'published: N dwells' figure in a log."""
    found = re.findall(r"published: (\d+) dwells", log)
    return int(found[-1]) if found else 0


def distinct_records(mission: Mission) -> set[tuple[str, str, str]]:
    return {(r["dwell_id"], r["start"], r["end"]) for _, r in mission.watch.records}


def finish(mission: Mission, timeout: float = 300.0) -> None:
    """The mission converges, close to the source, with every process alive."""
    ok = mission.wait_done(timeout)
    st = mission.watch.state
    assert ok and st.get("stop_reason") == "converged", (st, mission.dead(), mission.logs())
    assert mission.error_m() < MAX_ERROR_M, (mission.watch.estimate(), mission.logs())
    assert not mission.dead(), mission.logs()
    spread = float(st["spread_m"])
    print(
        f"\nmission: converged after {st['waypoints']} waypoints, spread {spread:.3f} m, "
        f"error {mission.error_m() * 100:.1f} cm, {len(distinct_records(mission))} dwells"
    )


@pytest.fixture
def mission(ros_node, tmp_path):
    m = Mission(ros_node, tmp_path)
    try:
        yield m
    finally:
        m.stop()


@pytest.mark.long
@pytest.mark.timeout(900)
def test_mapper_killed_mid_mission_restores_its_snapshot_and_the_mission_succeeds(mission):
    mission.start_all()
    assert mission.wait_ready(), mission.logs()
    assert mission.wait_waypoints(4), mission.logs()
    before = mapper_dwells(mission.procs["radiation_mapper"].output())
    assert before >= 3
    t_kill = time.monotonic()
    mission.kill("radiation_mapper")
    # The mission goes on without a mapper until the imager has made two dwells it never got.
    n_at_kill = len(distinct_records(mission))
    deadline = time.monotonic() + 90.0
    while len(distinct_records(mission)) < n_at_kill + 2 and time.monotonic() < deadline:
        mission.idle(0.5)
    mapper = mission.start("radiation_mapper")
    assert mapper.wait_for_output("ready:", 60), mapper.output()
    t_ready = time.monotonic()
    restored = int(re.search(r"(\d+) dwell\(s\) restored", mapper.output()).group(1))
    assert restored >= before, (restored, before)
    finish(mission)
    made = len(distinct_records(mission))
    in_map = mapper_dwells(mapper.output())
    down = len(
        {(r["dwell_id"], r["start"]) for t, r in mission.watch.records if t_kill < t < t_ready}
    )
    # The imager keeps the last 16 dwells latched: those made while the mapper was down reach
    # the restarted mapper too.
    print(f"\nmapper down {t_ready - t_kill:.1f} s: {down} dwell(s) made meanwhile")
    assert down >= 2, (down, mission.logs())
    assert in_map >= made, (made, in_map, down)


@pytest.mark.long
@pytest.mark.timeout(900)
def test_planner_killed_mid_mission_resumes_from_the_latest_map_and_pose(mission):
    mission.start_all()
    assert mission.wait_ready(), mission.logs()
    assert mission.wait_waypoints(4), mission.logs()
    w = mission.watch
    waypoints = mission.waypoints()
    mission.kill("fim_planner")
    mission.idle(1.0)  # what the old planner sent is in before we count
    n_goals, n_states = len(w.goals), len(w.states)
    mission.start("fim_planner")
    assert mission.spin(lambda: len(w.states) > n_states, 60), mission.logs()
    assert int(w.states[-1]["waypoints"]) >= waypoints, w.states[-1]  # restored, not reset
    # Its next goal: aimed at the mapper's latest estimate, one step from where the robot
    # stood for its last dwell.
    assert mission.spin(lambda: len(w.goals) > n_goals, 60), mission.logs()
    t_goal, goal = w.goals[n_goals]
    g = np.array([goal.pose.position.x, goal.pose.position.y, goal.pose.position.z])

    def decision():
        for st in w.states[n_states:]:
            xyz = np.array([float(st[k]) for k in ("goal_x", "goal_y", "goal_z")])
            if np.all(np.isfinite(xyz)) and np.linalg.norm(xyz - g) < 1e-6:
                return st
        return None

    assert mission.spin(lambda: decision() is not None, 60), (g, w.states[n_states:])
    st = decision()
    assert st["target_kind"] == "map", st
    target = np.array([float(st[k]) for k in ("target_x", "target_y", "target_z")])
    estimates = [
        np.array([m.poses[0].position.x, m.poses[0].position.y, m.poses[0].position.z])
        for m in w.sources[-5:]
        if m.poses
    ]
    assert any(np.linalg.norm(target - e) < 1e-3 for e in estimates), (target, estimates)
    stood = [r for t, r in w.records if t <= t_goal][-1]
    here = np.array([float(stood[k]) for k in ("px", "py", "pz")])
    assert np.linalg.norm(g - here) == pytest.approx(float(st["step_m"]), abs=0.05), (g, here, st)
    finish(mission)


@pytest.mark.long
@pytest.mark.timeout(900)
def test_imager_killed_mid_dwell_redoes_the_dwell_and_the_mission_succeeds(mission):
    mission.start_all()
    assert mission.wait_ready(), mission.logs()
    assert mission.wait_waypoints(3), mission.logs()
    w = mission.watch
    n_goals = len(w.goals)
    # The robot reaches its next waypoint and has stood long enough to be dwelling.
    assert mission.spin(lambda: len(w.goals) > n_goals, 60), mission.logs()
    assert mission.spin(
        lambda: w.still_since is not None and time.monotonic() - w.still_since > 0.8, 30
    )
    waypoints = mission.waypoints()
    n_records = len(w.records)
    t_kill = time.time()
    mission.kill("mlem_imager")
    mission.idle(1.0)
    mission.start("mlem_imager")
    assert mission.spin(lambda: len(w.records) > n_records, 60), mission.logs()
    _, rec = w.records[n_records]
    assert float(rec["start"]) > t_kill, rec  # redone from new events only
    assert rec["dwell_id"] == "0"
    assert mission.spin(lambda: mission.waypoints() > waypoints, 30), mission.logs()
    finish(mission)


@pytest.mark.long
@pytest.mark.timeout(900)
def test_camera_link_reset_mid_dwell_reconnects_and_the_dwell_completes(ros_node, tmp_path):
    mission = Mission(ros_node, tmp_path, proxy=True)
    try:
        mission.start_all()
        assert mission.wait_ready(), mission.logs()
        assert mission.wait_waypoints(3), mission.logs()
        w = mission.watch
        n_goals = len(w.goals)
        assert mission.spin(lambda: len(w.goals) > n_goals, 60), mission.logs()
        assert mission.spin(
            lambda: w.still_since is not None and time.monotonic() - w.still_since > 0.8, 30
        )
        n_records = len(w.records)
        t_drop = time.time()
        assert mission.proxy.drop()
        assert mission.spin(lambda: len(w.records) > n_records, 60), mission.logs()
        _, rec = w.records[n_records]
        assert float(rec["start"]) < t_drop < float(rec["end"]), (rec, t_drop)
        assert int(rec["imaged_events"]) >= 150
        assert len(mission.proxy.connections) == 2  # the driver came back
        finish(mission)
    finally:
        mission.stop()
