"""The free-moving search's fit after the robot drove past a source: the campaign's sensor
(:class:`gamma_loc.eval.beyond_active.SearchSensor`) records on the move, and its fit (the
bounded update of the node graph) must add a source the camera passed 0.3 m from. With the path
guard on every pose sample (the fit's default, right for dwells) the 0.5 m tube along the driven
path hid it: K = 0, while the coverage rule, which counts the events a source there gives,
declared the place observed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gamma_loc.estimation.apsl import FitConfig, fit_sources
from gamma_loc.estimation.update import fit_update
from gamma_loc.eval.beyond_active import MultiCampaignSettings, SearchSensor, _Recorder
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.robot import StraightLineRobot
from gamma_loc.sim.world import PointSource, World

BOUNDS = np.array([[0.0, 0.0, 0.0], [8.0, 8.0, 4.0]])
SOURCE = np.array([4.0, 4.3, 2.0])  # 0.3 m off the first leg's line


pytestmark = pytest.mark.usefixtures("private_calibration_cache")


def _drive_by(seed: int, settings: MultiCampaignSettings) -> SearchSensor:
    """Drive 7 m past the source (closest 0.3 m), then 3 m away from the line, recording."""
    world = World(sources=[PointSource("Cs-137", 200 * UCI_TO_BQ, SOURCE)], background_cps=5.0)
    recorder = _Recorder(world, ["Cs-137"], settings, np.random.default_rng(seed))
    sensor = SearchSensor(recorder, BOUNDS, ["Cs-137"], np.eye(4), speed=0.5)
    robot = StraightLineRobot(np.array([0.5, 4.0, 2.0]), speed=0.5, planar=False)
    t = 0.0
    for goal in ([7.5, 4.0, 2.0], [7.5, 1.0, 2.0]):
        obs, _ = sensor.travel(robot, np.array(goal), t)
        t = obs.end
    return sensor


@pytest.mark.parametrize("seed", [1, 2])
def test_a_source_the_robot_drove_past_is_fitted(seed):
    settings = MultiCampaignSettings(scenario="", free_moving=True)
    sensor = _drive_by(seed, settings)
    data = sensor.recorder.data("Cs-137")
    nearest = np.min(np.linalg.norm(data.trajectory.positions - SOURCE, axis=1))
    assert 0.25 < nearest < 0.35  # it did drive past, inside the old guard's 0.5 m
    (fit,) = sensor.fits["Cs-137"]
    assert np.linalg.norm(fit.position - SOURCE) < 0.10
    assert fit.activity_uci == pytest.approx(200.0, rel=0.3)
    # the same data with the guard on every pose sample (what the campaign ran before): the
    # source cannot be fitted at all
    old = dataclasses.replace(settings.fit, min_camera_time_s=0.0)
    assert fit_sources(data, BOUNDS, old, isotope="Cs-137").k == 0
    # the bounded update (the campaign's and the node graph's fit) honours the same guard
    update = dataclasses.replace(sensor.update_config, fit=old)
    assert fit_update(data, BOUNDS, config=update, isotope="Cs-137").k == 0


def test_the_mapper_parameter_reaches_both_fits():
    """``radiation_mapper`` ``fit_min_camera_time_s``: the occupancy mode's fit and the mlem3d
    mode's fit both take it (an imager in ``motion: free`` sets 5 s)."""
    from gamma_loc.mapping.mlem3d.online import OnlineSettings
    from gamma_loc.mapping.occupancy.core import OccupancySettings
    from gamma_loc.nodes.radiation_mapper import PARAMETERS

    params = {p.name: p.default for p in PARAMETERS}
    assert params["fit_min_camera_time_s"] == 0.0
    params["fit_min_camera_time_s"] = 5.0
    occ = OccupancySettings.from_params(params)
    assert occ.estimator.update.fit.min_camera_time_s == 5.0
    assert OnlineSettings.from_params(params).fit.min_camera_time_s == 5.0


def test_the_path_guard_still_holds_where_the_camera_stood():
    """A dwell (>= 10 s) 0.3 m from a candidate still refuses it: only drive-bys are let in."""
    world = World(sources=[PointSource("Cs-137", 200 * UCI_TO_BQ, SOURCE)], background_cps=5.0)
    settings = MultiCampaignSettings(scenario="", free_moving=True)
    recorder = _Recorder(world, ["Cs-137"], settings, np.random.default_rng(3))
    pose = np.eye(4)
    for k, p in enumerate(([4.0, 4.0, 2.0], [1.5, 1.5, 1.0], [6.5, 6.5, 3.0])):
        pose[:3, 3] = p
        recorder.dwell(pose.copy(), 60.0 * k)
    data = recorder.data("Cs-137")
    cfg = FitConfig(grid_spacing_m=1.0, min_camera_time_s=settings.free_camera_time_s)
    res = fit_sources(data, BOUNDS, cfg, isotope="Cs-137")
    # the source's counts cannot go to a point within 0.5 m of the 0.3 m dwell
    assert all(np.linalg.norm(s.position - np.array([4.0, 4.0, 2.0])) >= 0.5 for s in res.sources)
