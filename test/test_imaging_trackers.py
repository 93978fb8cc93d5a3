"""The imager's tracker stage: one protocol, the variant chosen by ``motion``; the core built from
the node's parameter values; its status and dwell reports (pure core, no ROS)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers.compton_pairs import compton_pairs

from gamma_loc.imaging.dwells import DwellConfig, DwellTracker
from gamma_loc.imaging.imager import ImagerCore, dwell_report, imager_from_parameters
from gamma_loc.imaging.slicer import SliceConfig, SliceTracker
from gamma_loc.imaging.trackers import MOTION_CHOICES, DwellTracking, make_tracker

CONFIG = Path(__file__).resolve().parents[1] / "config" / "mlem_imager.yaml"
# the mlem_imager node's shipped values (as declare_parameters hands them over), camera raised
NODE_DEFAULTS = {
    **yaml.safe_load(CONFIG.read_text())["mlem_imager"]["ros__parameters"],
    "camera_mount": [0.0, 0.0, 0.5, 0.0, 0.0, 0.0],
}


def test_the_factory_picks_the_variant_by_motion_and_refuses_others():
    assert MOTION_CHOICES == ("dwell", "free")
    still = make_tracker("dwell", dwell=DwellConfig(min_cones=7))
    free = make_tracker("free", slices=SliceConfig(slice_s=3.0))
    assert isinstance(still, DwellTracker) and still.config.min_cones == 7
    assert isinstance(free, SliceTracker) and free.config.slice_s == 3.0
    for tracker in (still, free):  # both speak the protocol the imager drives
        for name in ("state", "dwell_start", "pending_events", "imageable_so_far", "describe"):
            assert hasattr(tracker, name), name
        assert isinstance(tracker.describe(), str)
    assert still.describe() == "dwell: settle 1.0 s, 7 cones or 120.0 s"
    assert free.describe() == "free-moving: slices of 3.0 s, events posed per event"
    with pytest.raises(ValueError, match="motion: 'sideways'"):
        make_tracker("sideways")


def test_core_from_node_parameters_follows_motion_and_mount():
    core = imager_from_parameters(NODE_DEFAULTS)
    assert isinstance(core.tracker, DwellTracker)
    assert core.tracker.config.min_cones == 400
    assert np.allclose(core.tracker.camera_mount[:3, 3], [0.0, 0.0, 0.5])
    assert (core.grid.rows, core.grid.cols) == (90, 180)
    assert core.describe() == (
        "imaging Cs-137 on a 90x180 sky; dwell: settle 1.0 s, 400 cones or 120.0 s"
    )
    free = imager_from_parameters({**NODE_DEFAULTS, "motion": "free", "slice_s": 6.0})
    assert isinstance(free.tracker, SliceTracker) and free.tracker.config.slice_s == 6.0
    tracker: DwellTracking = free.tracker
    assert tracker.state == "waiting for odometry"
    # ImagerCore keeps its former reading: slices given and no motion means free-moving
    assert isinstance(ImagerCore(["Cs-137"], slices=SliceConfig()).tracker, SliceTracker)


def test_assume_static_images_without_odometry_and_status_reports_garbage():
    params = {**NODE_DEFAULTS, "assume_static": True, "min_cones": 20, "settle_time": 0.0}
    core = imager_from_parameters(params)
    assert core.describe().endswith("(assume_static: no odometry)")
    dwells = []
    for k in range(10):  # 0.5 s batches of 5 events; each brings an identity pose
        dwells += core.add_events(compton_pairs(100.0 + 0.5 * k + np.linspace(0.0, 0.4, 5)))
    assert [d.reason for d in dwells] == ["min_cones", "min_cones"]
    assert np.allclose(dwells[0].camera_pose[:3, 3], [0.0, 0.0, 0.5])  # origin + mount
    healthy, message, values = core.status()
    assert healthy and message == "dwelling" and values["odometry"] == "10"
    assert values["discarded_dwells"] == "0" and values["state"] == "dwelling"

    garbage = compton_pairs(np.array([106.0]))
    garbage["energy"][0] = -5.0
    core.add_events(garbage)
    healthy, message, values = core.status()
    assert not healthy and "rejected 1 garbage events, 0 malformed clouds" in message
    assert values["garbage.energy_out_of_range"] == "1"

    results = core.image(dwells[0])
    report, line = dwell_report(dwells[0], results, 0.25)
    assert report["id"] == "0" and report["reason"] == "min_cones"
    assert report["images"].startswith("Cs-137: 20 cones") and report["imaging_s"] == "0.250"
    assert line.startswith("dwell 0 (min_cones, ") and line.endswith("[0.25 s]")
