"""Table II campaign: seeding, a short full-physics mission, summaries in the paper's layout."""

from __future__ import annotations

import numpy as np
import pytest

from gamma_loc.eval import active
from gamma_loc.eval.campaign import run_tasks

SOURCE = np.array([7.5, 7.5, 7.5])
TIMING = ("wall_s", "cpu_s")


def _strip(record: dict) -> dict:
    return {k: v for k, v in record.items() if k not in TIMING}


def test_parse_modes():
    assert active.parse_modes("1,2,4,adaptive") == ["1", "2", "4", "adaptive"]
    assert active.parse_modes("0.5m, a, 0.5") == ["0.5", "adaptive"]
    for bad in ("", "fast", "-1", "100"):
        with pytest.raises(ValueError):
            active.parse_modes(bad)


def test_starts_are_random_inside_and_shared_by_the_modes():
    s = active.ActiveSettings()
    sc = active.load_active_scenario(s.scenario)
    starts = np.array([active.random_start(s, sc, i) for i in range(50)])
    assert np.all(starts >= 0.5) and np.all(starts <= 14.5)
    assert np.all(np.linalg.norm(starts - SOURCE, axis=1) >= s.min_start_distance_m)
    assert len({tuple(p) for p in starts.round(6)}) == 50
    assert np.array_equal(active.random_start(s, sc, 7), starts[7])
    other = active.random_start(s.with_(seed=1), sc, 7)
    assert not np.allclose(other, starts[7])


def test_full_physics_missions_localize_the_source():
    s = active.ActiveSettings()
    tasks = [active.TrialTask(s, "4", i) for i in range(2)]
    records, timing = run_tasks(active.run_trial, tasks, jobs=1, progress=False)
    assert timing.cpu_s > 0
    for r in records:
        assert r["stop_reason"] == "converged", r
        assert r["error_cm"] < 30.0, r
        traj = np.array(r["trajectory"])
        assert len(traj) == r["waypoints"] == len(r["dwell_s"])
        path = np.linalg.norm(np.diff(traj, axis=0), axis=1).sum()
        assert r["distance_m"] == pytest.approx(path, rel=1e-6)
        assert r["dwell_min"] == pytest.approx(sum(r["dwell_s"]) / 60.0, rel=1e-6)
        assert np.allclose(traj[0], r["start"], atol=1e-3) and r["spreads"][-1] < 0.15
        # fixed 4 m steps (the planner may halve a step that has no feasible heading)
        steps = np.linalg.norm(np.diff(traj, axis=0), axis=1)
        assert np.all(steps <= 4.0 + 1e-6) and np.median(steps) == pytest.approx(4.0, rel=1e-3)
        # the paper's convention: (waypoints - 1) x step / 2
        assert r["paper_distance_m"] == pytest.approx((len(traj) - 1) * 2.0)
        assert r["start_distance_m"] == pytest.approx(np.linalg.norm(traj[0] - SOURCE), abs=2e-3)
    summary = active.summarize(records, ["4"])["modes"]["4"]
    for key in ("trials", "success_rate", "waypoints_mean", "waypoints_std", "error_cm_mean",
                "error_cm_std", "dwell_min_mean", "dwell_min_std", "distance_m_mean",
                "distance_m_std"):  # fmt: skip
        assert key in summary
    assert summary["success_rate"] == 1.0
    assert summary["waypoints_mean"] == pytest.approx(np.mean([r["waypoints"] for r in records]))
    table = active.markdown_table({"modes": {"4": summary}})
    assert "| Rate of success | 100% / 90% |" in table
    assert table.count("\n") == 9
    paper_row = next(line for line in table.splitlines() if "paper's convention" in line)
    mean, std = summary["paper_distance_m_mean"], summary["paper_distance_m_std"]
    assert paper_row.endswith(f"{mean:.2f} ({std:.2f}) / 18.58 (3.42) |")


def test_paper_distance_convention_reproduces_the_papers_fixed_columns():
    # The evidence for the convention: the paper's printed distances from its waypoints.
    for mode in ("1", "2", "4"):
        p = active.PAPER_TABLE2[mode]
        got = active.paper_distance(mode, p["waypoints"][0], [])
        assert got == pytest.approx(p["distance_m"][0], abs=0.006)
    assert active.paper_distance("adaptive", 3, [2.0, 1.0, 5.0]) == pytest.approx(1.5)


def test_a_trial_is_reproducible_and_independent_of_the_pool():
    s = active.ActiveSettings(time_limit_s=1.0)  # one dwell each: cheap
    tasks = [active.TrialTask(s, m, i) for i in range(2) for m in ("2", "adaptive")]
    serial, _ = run_tasks(active.run_trial, tasks, jobs=1, progress=False)
    seen: dict[int, dict] = {}
    pooled, t = run_tasks(
        active.run_trial, tasks, jobs=2, progress=False, on_result=seen.__setitem__
    )
    assert t.jobs == 2
    assert [_strip(r) for r in serial] == [_strip(r) for r in pooled]
    assert sorted(seen) == [0, 1, 2, 3] and [seen[i] for i in range(4)] == pooled
    # same start for both modes of a trial, different photons
    assert serial[0]["start"] == serial[1]["start"] != serial[2]["start"]
    assert serial[0]["cones"] != serial[1]["cones"] or serial[0]["dwell_s"] != serial[1]["dwell_s"]


def test_the_stand_off_follows_the_estimator_unless_given():
    from gamma_loc.mapping.estimate import EstimatorSettings
    from gamma_loc.planning.mission import STANDOFF_FIT_M, STANDOFF_MAP_M

    s = active.ActiveSettings()
    sc = active.load_active_scenario(s.scenario)
    assert s.estimator.fits and STANDOFF_FIT_M < STANDOFF_MAP_M and s.stop_sigma_m < 0.02
    assert active.mission_config(s, sc, "adaptive").standoff_m == STANDOFF_FIT_M
    on_map = s.with_(estimator=EstimatorSettings(estimator="map"))
    assert active.mission_config(on_map, sc, "2").standoff_m == STANDOFF_MAP_M
    assert active.mission_config(s.with_(standoff_m=1.7), sc, "4").standoff_m == 1.7


def test_the_adaptive_mission_flies_its_approach_straight_to_the_stand_off():
    # Trial 1 starts 6.9 m out. The rule's steps alone shrink to ~1 m from ~4 m in (a dwell
    # every metre: legs 4.1, 1.4, 1.0, 0.9 m); once the fit is sure, one straight leg ends two
    # spreads outside the stand-off sphere, and the mission circles from there.
    s = active.ActiveSettings()
    assert s.adaptive.approach_ratio > 0
    (r,), _ = run_tasks(active.run_trial, [active.TrialTask(s, "adaptive", 1)], 1, progress=False)
    assert r["stop_reason"] == "converged" and r["error_cm"] < 5.0, r
    traj = np.array(r["trajectory"])
    legs = np.linalg.norm(np.diff(traj, axis=0), axis=1)
    to_source = np.linalg.norm(traj[1:] - SOURCE, axis=1)
    long_and_in = (legs > 2.0) & (to_source < 2.5)
    assert long_and_in.any(), (legs, to_source)
    first = int(np.argmax(long_and_in))
    assert np.all(legs[first + 1 :] < 1.5), legs
