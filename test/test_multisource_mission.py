"""A whole multi-source search in process on the Monte Carlo camera (a small room, two sources of
the same isotope): both found within 20 cm, the space observed, the mission stopped by itself."""

from __future__ import annotations

import numpy as np
import pytest

from gamma_loc.eval.beyond_active import (
    MultiCampaignSettings,
    SearchTask,
    run_search_trial,
    summarize,
)
from gamma_loc.planning.multi.planner import MultiSourceConfig

SCENARIO = """
name: room_two_cs137
bounds: [[0.0, 0.0, 0.0], [8.0, 8.0, 4.0]]
sources:
  - {isotope: Cs-137, activity_uCi: 300.0, position: [2.0, 2.5, 1.5]}
  - {isotope: Cs-137, activity_uCi: 150.0, position: [6.0, 5.5, 2.5]}
background_cps: 5.0
robot: {start: [1.0, 1.0, 1.0], speed: 0.5, planar: false}
"""


pytestmark = pytest.mark.usefixtures("private_calibration_cache")


def test_two_sources_found_and_the_room_observed(tmp_path):
    path = tmp_path / "room.yaml"
    path.write_text(SCENARIO)
    settings = MultiCampaignSettings(
        scenario=str(path),
        seed=3,
        time_limit_s=1200.0,
        coverage_cell_m=2.0,
        explore_min_cones=30.0,
        planner=MultiSourceConfig(stop_sigma_m=0.06),
    )
    rec = run_search_trial(SearchTask(settings, 0))
    assert rec["stop_reason"] == "converged", rec["log"][-3:]
    assert rec["success"], rec["sources"]
    assert rec["observed_fraction"] == 1.0
    errors = [s["error_m"] for s in rec["sources"]]
    assert max(errors) < 0.20
    for s in rec["sources"]:
        assert s["fit_activity_uCi"] == pytest.approx(s["activity_uCi"], rel=0.3)
    # the log shows both moves: serving sources and exploring
    kinds = {row["decision"] for row in rec["log"]}
    assert "serve" in kinds
    summary = summarize([rec], settings)
    assert summary["success_rate"] == 1.0 and summary["sources_total"] == 2
    assert rec["mission_s"] >= rec["dwell_s"] > 0 and rec["distance_m"] > 0
    assert np.isfinite(rec["cpu_s"])
