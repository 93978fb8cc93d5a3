"""The multi-source search as the whole node graph: separate processes on the wall clock.

``gamma-loc sim-camera`` (following ``/odom``) -> ``camera_driver`` -> ``mlem_imager`` ->
``radiation_mapper`` in ``mode: mlem3d`` (joint 3D MLEM + point-source fits) ->
``fim_planner`` in ``strategy: multi`` -> ``sim_robot``; two Cs-137 sources of different
strength in a room; stop-and-dwell, and free-moving (the imager in ``motion: free``).
Required: the planner stops by itself (``converged``: every source below ``multi_stop_sigma``
and the room observed), the mapper's sources are both within 10 cm, their activities within
30 %, and every process lives to the end. A few minutes: ``-m long``.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from helpers.faults_mission import Mission

pytestmark = [pytest.mark.ros, pytest.mark.long]

TRUTH = [([2.0, 2.5, 1.5], 2000.0), ([6.0, 5.5, 2.5], 1000.0)]
SCENARIO = {
    "name": "room_two_cs137",
    "bounds": [[0.0, 0.0, 0.0], [8.0, 8.0, 4.0]],
    "sources": [{"isotope": "Cs-137", "activity_uCi": a, "position": p} for p, a in TRUTH],
    "background_cps": 5.0,
    "robot": {"start": [1.0, 1.0, 1.0], "speed": 0.5, "planar": False},
    "camera_mount": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
}
# Issue 15 had this as an xfail: the mlem3d fit grew satellite "sources" beside the 2000 uCi
# one and its updates slowed to 60-130 s at 17k cones, so the planner chased them to the time
# limit. With both cores at work and stored rows (issue 18) it converged in 3 of 3 runs at load
# 13-20 (170-295 s, errors 0.5-9.4 cm, docs/performance.md): not converging now fails.
PARAMS = {
    "radiation_mapper": {"mode": "mlem3d", "mlem3d_update_period": 5.0},
    "fim_planner": {"strategy": "multi", "standoff": 1.0, "map_wait": 30.0, "time_limit": 1800.0},
}
# Free-moving: the imager cuts 10 s slices while the robot drives (each a dwell record the
# planner decides on when it began after the last goal), and the mapper's fit refuses a source
# only where the camera spent 5 s within 0.5 m (a drive-by is data, docs/beyond.md s.4).
FREE_MOVING = {
    "radiation_mapper": {"fit_min_camera_time_s": 5.0},
    "mlem_imager": {"motion": "free", "slice_s": 10.0},
}


def node_params(motion: str) -> dict:
    extra = FREE_MOVING if motion == "free" else {}
    return {n: {**PARAMS.get(n, {}), **extra.get(n, {})} for n in {*PARAMS, *extra}}


UPDATE_LINE = re.compile(r"update (\d+) took ([\d.]+) s(?:, started ([\d.]+) s after)?")


def update_figures(mapper_output: str) -> dict:
    """The mapper's update durations and start-to-start intervals (the runner logs each)."""
    took, apart = [], []
    for m in UPDATE_LINE.finditer(mapper_output):
        took.append(float(m.group(2)))
        if m.group(3):
            apart.append(float(m.group(3)))

    def summary(v: list[float]) -> list[float]:
        return [round(float(np.median(v)), 2), round(max(v), 2)] if v else []

    return {
        "updates": len(took),
        "took_s_median_max": summary(took),
        "last_5_took_s": [round(t, 2) for t in took[-5:]],
        "apart_s_median_max": summary(apart),
        "period_s": PARAMS["radiation_mapper"]["mlem3d_update_period"],
    }


@pytest.mark.timeout(1200)
@pytest.mark.parametrize("motion", ["dwell", "free"])
def test_two_sources_found_by_the_node_graph(ros_node, tmp_path, motion):
    from sensor_msgs.msg import PointCloud2

    from gamma_loc.nodes.common import latched_qos
    from msg_adapters.estimates import estimates_from_message

    tables: list = []  # the mapper's source tables, as the planner reads them
    ros_node.create_subscription(
        PointCloud2,
        "/radiation_map/estimates",
        lambda m: tables.append(estimates_from_message(m)),
        latched_qos(1),
    )
    mission = Mission(ros_node, tmp_path, scenario=SCENARIO, node_params=node_params(motion))
    try:
        mission.start_all()
        ok = mission.wait_done(900.0)
        st = mission.watch.state
        assert st.get("strategy") == "multi", st
        assert not mission.dead(), mission.logs()
        assert int(st.get("decisions", "0")) > 0, (st, mission.logs())
        updates = update_figures(mission.procs["radiation_mapper"].output())
        print(f"\nmapper updates: {json.dumps(updates)}")
        assert updates["updates"] > 0, mission.logs()
        assert ok and st.get("stop_reason") == "converged", (
            f"not converged: {st.get('waypoints')} dwells, {st.get('sources')} sources, "
            f"phase {st.get('phase')}, stop {st.get('stop_reason')}, updates {updates}",
            mission.logs(),
        )
        mission.idle(2.0)
        assert not mission.dead(), mission.logs()
        table = tables[-1]
        found = np.array([e.position for e in table]).reshape(-1, 3)
        errors, ratios = [], []
        for position, activity in TRUTH:
            d = np.linalg.norm(found - np.array(position), axis=1)
            k = int(np.argmin(d))
            errors.append(float(d[k]))
            ratios.append(float(table[k].activity_uci / activity))
        print(
            f"\nmulti-source graph ({motion}): "
            + json.dumps(
                {
                    "waypoints": st["waypoints"],
                    "elapsed_s": round(float(st["elapsed_s"]), 1),
                    "errors_m": [round(e, 3) for e in errors],
                    "activity_ratio": [round(r, 3) for r in ratios],
                    "sources_published": len(table),
                    "mapper_updates": updates,
                }
            )
        )
        assert max(errors) < 0.10, (errors, found)
        assert all(abs(r - 1.0) < 0.30 for r in ratios), ratios
    finally:
        mission.stop()
