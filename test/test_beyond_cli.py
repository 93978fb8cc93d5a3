"""``gamma-loc beyond multisource`` keeps each trial's record in ``_trials.partial.jsonl`` as it
finishes (a campaign cut short on a loaded machine keeps the trials it ran): a short real run."""

from __future__ import annotations

import json

from ros_harness import run_cli

ROOM = """
name: room_one_cs137
bounds: [[0.0, 0.0, 0.0], [6.0, 6.0, 3.0]]
sources:
  - {isotope: Cs-137, activity_uCi: 300.0, position: [2.0, 2.5, 1.5]}
background_cps: 5.0
robot: {start: [1.0, 1.0, 1.0], speed: 0.5, planar: false}
"""


def test_multisource_writes_each_record_as_its_trial_finishes(tmp_path):
    scenario = tmp_path / "room.yaml"
    scenario.write_text(ROOM)
    out = tmp_path / "out"
    args = ["beyond", "multisource", "--scenario", scenario, "--trials", "2", "--jobs", "1"]
    args += ["--time-limit", "30", "--free-moving", "--out", out, "--no-progress"]
    res = run_cli(args, timeout=900, env={"GAMMA_LOC_CACHE_DIR": str(tmp_path / "calib")})
    assert res.returncode == 0, res.stderr
    stem = out / "beyond_multisource_free_trials"
    partial = [json.loads(x) for x in stem.with_suffix(".partial.jsonl").open()]
    final = [json.loads(x) for x in stem.with_suffix(".jsonl").open()]
    assert sorted(r["trial"] for r in partial) == [0, 1]
    assert sorted(partial, key=lambda r: r["trial"]) == final
    assert all(r["free_moving"] and r["waypoints"] >= 1 for r in final)
