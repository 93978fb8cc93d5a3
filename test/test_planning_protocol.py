"""The mission-core protocol: both strategies behind ``make_mission``, the one history format
(round trip, files of earlier versions), the one stop-reason type, and the planner session that
``fim_planner`` wraps (which dwells are new, waiting for the map of a dwell)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.planning.dwells import DwellObservation, observation_of
from gamma_loc.planning.environment import Environment
from gamma_loc.planning.factory import PlannerSettings, make_mission
from gamma_loc.planning.history import MissionHistory, load_history, save_history
from gamma_loc.planning.mission import Mission, MissionConfig
from gamma_loc.planning.multi.mission import CoverageSettings, MultiMission, MultiMissionConfig
from gamma_loc.planning.multi.planner import EXPLORE, SERVE, MultiSourceConfig
from gamma_loc.planning.protocol import STATE_KEYS, select_isotope
from gamma_loc.planning.session import CURRENT, LATE, PlannerSession
from gamma_loc.planning.steps import FixedStep
from gamma_loc.planning.stop import StopReason
from gamma_loc.system_model.response import ResponseModel

BOUNDS = np.array([[0.0, 0.0, 0.0], [10.0, 10.0, 4.0]])
ENV = Environment.from_bounds(BOUNDS)
SOURCE = np.array([6.0, 5.0, 2.0])
RESPONSE = ResponseModel("Cs-137", (2e-5, 0.0, 0.0, 0.0), 0.0, 662.0)  # isotropic, no air


def _settings(**multi) -> PlannerSettings:
    single = MissionConfig(ENV, step=FixedStep(1.0), q0=626.0)
    planner = MultiSourceConfig(**multi)
    cover = CoverageSettings(cell_m=2.0)
    return PlannerSettings(single, MultiMissionConfig(planner, ENV, BOUNDS, cover))


def _fitted(position, sigma: float, activity: float = 300.0) -> SourceEstimate:
    cov = np.eye(3) * sigma**2
    return SourceEstimate.from_covariance(
        np.asarray(position, float), cov, isotope="Cs-137", activity_uci=activity
    )


def _obs(p, t0: float, dt: float = 30.0, yaw: float = 0.0) -> DwellObservation:
    p = np.asarray(p, float)
    return DwellObservation(p, t0, t0 + dt, 200, SOURCE - p, 80, rpy_to_matrix(0.0, 0.0, yaw))


def _drive(core, sources: list[SourceEstimate], steps: int = 3):
    """add_dwell / set_estimates / decide through the protocol only, as every driver does."""
    p, t = np.array([2.0, 2.0, 1.5]), 0.0
    decisions = []
    for _ in range(steps):
        core.add_dwell(_obs(p, t))
        core.set_estimates(sources)
        t += 30.0
        d = core.decide(core.mission_time(t), p)
        decisions.append(d)
        if d.stop:
            break
        p, t = d.goal, t + 5.0
    return decisions


@pytest.mark.parametrize("strategy", ["single", "multi"])
def test_both_strategies_run_behind_the_one_protocol(strategy):
    core = make_mission(strategy, _settings(), RESPONSE)
    assert core.strategy == strategy and core.ready
    decisions = _drive(core, [_fitted(SOURCE, 0.4)])
    assert all(not d.stop for d in decisions) and len(core.dwells) == 3
    assert all(ENV.inside(d.goal[None])[0] for d in decisions)
    st = core.state
    assert st.waypoints == 3 and st.decisions == 3 and not st.stopped
    assert st.dwell_s == pytest.approx(90.0)
    values = core.state_values()
    assert set(STATE_KEYS) - {"phase", "odom_distance_m"} <= set(values)
    assert values["strategy"] == strategy and values["waypoints"] == "3"
    target = np.array([float(values[f"target_{a}"]) for a in "xyz"])
    assert np.allclose(target, SOURCE)  # both aim at (serve) the imprecise source
    assert float(values["spread_m"]) == pytest.approx(0.4)
    assert values["target_kind"] == ("map" if strategy == "single" else SERVE)
    assert core.summary() and core.describe(decisions[-1])


def test_the_factory_refuses_what_it_cannot_make():
    with pytest.raises(ValueError, match="unknown strategy"):
        make_mission("swarm", _settings())
    with pytest.raises(ValueError, match="multi"):
        make_mission("multi", PlannerSettings(single=_settings().single))
    waiting = make_mission("multi", _settings())  # the response model is still loading
    assert not waiting.ready
    waiting.add_dwell(_obs([2.0, 2.0, 1.5], 0.0))
    with pytest.raises(ValueError, match="response"):
        waiting.decide(30.0, np.array([2.0, 2.0, 1.5]))
    waiting.set_response(RESPONSE)
    assert waiting.ready and not waiting.decide(30.0, np.array([2.0, 2.0, 1.5])).stop


def test_stop_reasons_are_one_string_type():
    assert StopReason.CONVERGED == "converged" and str(StopReason.NO_WAYPOINT) == (
        "no_feasible_waypoint"
    )
    assert json.dumps({"r": StopReason.TIME_LIMIT}) == '{"r": "time_limit"}'
    assert StopReason.parse("") is None and StopReason.parse("max_waypoints") is (
        StopReason.MAX_WAYPOINTS
    )
    with pytest.raises(ValueError, match="unknown stop reason"):
        StopReason.parse("bored")
    # both strategies stop with it, and stay stopped
    for strategy, kw in (("single", {}), ("multi", {"max_waypoints": 1})):
        settings = _settings(**kw)
        if strategy == "single":
            settings = PlannerSettings(MissionConfig(ENV, max_waypoints=1), settings.multi)
        core = make_mission(strategy, settings, RESPONSE)
        [d] = _drive(core, [_fitted(SOURCE, 0.4)], steps=1)
        assert d.stop and d.reason is StopReason.MAX_WAYPOINTS
        assert core.state.stop_reason == "max_waypoints" and core.state.stopped
        assert core.decide(100.0, np.zeros(3)) is d
        assert core.state_values()["stop_reason"] == "max_waypoints"


@pytest.mark.parametrize("strategy", ["single", "multi"])
def test_history_round_trips_through_json_and_a_file(strategy, tmp_path):
    core = make_mission(strategy, _settings(), RESPONSE)
    _drive(core, [_fitted(SOURCE, 0.4)], steps=2)
    core.add_dwell(_obs([3.0, 3.0, 2.0], 200.0, yaw=0.7))  # not decided on yet
    h = core.history()
    h.dwell_ids = {(0, 0.0, 30.0), (1, 65.0, 95.0)}
    h.last_goal, h.last_goal_time = np.array([3.0, 3.0, 2.0]), 96.5
    again = MissionHistory.from_dict(json.loads(json.dumps(h.to_dict())))
    assert again.strategy == strategy and again.decisions == 2 and again.stop_reason is None
    assert again.dwell_ids == h.dwell_ids and again.last_goal_time == 96.5
    for a, b in zip(again.dwells, core.dwells, strict=True):
        assert np.array_equal(a.position, b.position) and (a.start, a.end) == (b.start, b.end)
        assert np.allclose(a.rotation, b.rotation)
        assert np.allclose(a.peak_direction, b.peak_direction)
    save_history(tmp_path / "h.json", h)
    loaded = load_history(tmp_path / "h.json")
    assert load_history(tmp_path / "none.json") is None
    restored = make_mission(strategy, _settings(), RESPONSE)
    restored.restore(loaded)
    assert restored.state.waypoints == 3 and restored.state.decisions == 2
    assert restored.state.distance_m == pytest.approx(core.state.distance_m)
    assert restored.state.elapsed_s == pytest.approx(core.state.elapsed_s)
    # the restored mission decides where the original would
    p = np.array([3.0, 3.0, 2.0])
    for m in (core, restored):
        m.set_estimates([_fitted(SOURCE, 0.4)])
    assert np.allclose(core.decide(230.0, p).goal, restored.decide(230.0, p).goal)
    other = "multi" if strategy == "single" else "single"
    with pytest.raises(ValueError, match="strategy"):
        make_mission(other, _settings(), RESPONSE).restore(loaded)


def test_a_stop_survives_the_history_and_old_files_still_load():
    core = make_mission("single", PlannerSettings(MissionConfig(ENV, max_waypoints=1)))
    _drive(core, [], steps=1)
    h = MissionHistory.from_dict(core.history().to_dict())
    restored = Mission(MissionConfig(ENV))
    restored.restore(h)
    assert restored.state.stop_reason is StopReason.MAX_WAYPOINTS
    assert restored.decide(99.0, np.zeros(3)).stop
    # a single-source file of the previous version (no strategy key)
    old_single = {"start_time": 0.0, "dwells": [
        {"position": [1, 1, 1], "start": 0, "end": 30, "counts": 5, "peak": None}
    ], "decisions": 1, "stop_reason": ""}  # fmt: skip
    h = MissionHistory.from_dict(old_single)
    assert h.strategy == "single" and h.dwells[0].rotation is None and h.decisions == 1
    # the multi-source layout of the previous version
    pose = make_pose([2.0, 2.0, 1.0], rpy_to_matrix(0.0, 0.0, 0.5))
    old_multi = {"strategy": "multi", "poses": [pose.tolist()], "starts": [0.0], "ends": [10.0],
                 "decisions": 0, "stop_reason": "", "dwell_ids": [[0, 0.0, 10.0]]}  # fmt: skip
    h = MissionHistory.from_dict(old_multi)
    assert np.allclose(h.dwells[0].pose, pose) and h.dwell_ids == {(0, 0.0, 10.0)}
    with pytest.raises(ValueError):
        MissionHistory.from_dict({**old_single, "stop_reason": "bored"})


def test_multi_leaves_out_sources_on_the_bounds_and_rows_without_activity():
    core = make_mission("multi", _settings(), RESPONSE)
    assert isinstance(core, MultiMission)
    wall = _fitted([0.0, 5.0, 2.0], 0.9)  # pinned to x = 0: a fit artifact
    occupancy = SourceEstimate(np.array([4.0, 4.0, 2.0]), 0.8, "Cs-137")  # no activity
    [d] = _drive(core, [_fitted(SOURCE, 0.4), wall, occupancy], steps=1)
    assert d.reason == SERVE and np.allclose(d.target, SOURCE)
    assert core.state.sources == 1 and core.state.on_bounds == 1
    # every source precise: explore what is unobserved
    core.add_dwell(_obs(d.goal, 40.0))
    core.set_estimates([_fitted(SOURCE, 0.01)])
    assert core.decide(70.0, d.goal).reason == EXPLORE


def test_select_isotope_keeps_unnamed_windows_and_the_order():
    rows = [
        SourceEstimate(np.zeros(3), 0.1, "Co-60"),
        SourceEstimate(np.ones(3), 0.2, ""),
        SourceEstimate(np.ones(3) * 2, 0.3, "Cs-137"),
    ]
    assert [r.spread_m for r in select_isotope(rows, "Cs-137")] == [0.2, 0.3]
    assert select_isotope(rows, "") == rows


def _image(n: int, start: float, end: float, position=(2.0, 2.0, 1.5), iso="Cs-137"):
    pose = make_pose(np.asarray(position, float))
    image = np.zeros((60, 120), np.float32)
    extra = {"peak_azimuth_deg": 30.0, "peak_elevation_deg": 10.0}
    return DwellImage(n, iso, start, end, pose, 400, 150, image, extra=extra)


def test_observation_of_a_dwell_image_carries_the_refined_peak_in_map():
    d = _image(0, 0.0, 30.0)
    obs = observation_of(d)
    az, el = math.radians(30.0), math.radians(10.0)
    want = [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
    assert np.allclose(obs.peak_direction, want) and obs.imaged_events == 150
    assert np.allclose(obs.pose, d.camera_pose)


@pytest.mark.parametrize("strategy", ["single", "multi"])
def test_session_takes_new_dwells_waits_for_their_map_and_restores(strategy, tmp_path):
    s = PlannerSession(strategy, _settings(), "Cs-137", map_wait_s=5.0, response=RESPONSE)
    s.set_table([_fitted(SOURCE, 0.4)], stamp=29.0, wall=99.0)  # the map before the dwell
    assert s.add_dwell(_image(0, 0.0, 30.0, iso="Co-60"), 100.0) is None  # another isotope
    assert "dwell 0" in s.add_dwell(_image(0, 0.0, 30.0), 100.0)
    assert s.add_dwell(_image(0, 0.0, 30.0), 100.5) is None  # seen already
    assert s.due(101.0) is None and s.due(105.1) == LATE  # waiting for the map of the dwell
    s.set_table([_fitted(SOURCE, 0.4)], stamp=30.5, wall=101.0)
    assert s.due(101.0) == CURRENT
    d = s.decide(31.0, s.camera_position())
    assert not d.stop and s.pending is None and s.due(102.0) is None
    s.goal_sent(d.goal, 31.0)
    # a dwell begun before the goal went out: data (multi) or dropped (single)
    said = s.add_dwell(_image(1, 20.0, 35.0), 102.0)
    assert ("data only" in said) if strategy == "multi" else ("not a new waypoint" in said)
    assert s.core.state.waypoints == (2 if strategy == "multi" else 1)
    assert s.pending is None  # no decision on it either way
    assert s.add_dwell(_image(2, 40.0, 70.0, d.goal), 103.0).startswith("dwell 2")
    assert s.state_values(1.5)["phase"] == "planning"
    # a crash here: the new session restores and decides on the dwell once its map is in
    assert s.save(tmp_path / "state.json") == ""
    again = PlannerSession(strategy, _settings(), "Cs-137", 5.0, RESPONSE)
    assert again.load(tmp_path / "state.json", 200.0) == ""
    assert again.core.state.waypoints == s.core.state.waypoints and again.seen == s.seen
    assert again.last_goal_time == 31.0 and np.allclose(again.last_goal, d.goal)
    assert again.pending is not None and again.due(201.0) is None and again.due(205.5) == LATE
    assert again.state_values()["phase"] == "planning"
    # a reset forgets the mission, not the dwells already seen
    again.reset()
    assert again.core.state.waypoints == 0 and again.add_dwell(_image(2, 40.0, 70.0), 1.0) is None
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert "ignoring mission state" in again.load(bad, 0.0)
