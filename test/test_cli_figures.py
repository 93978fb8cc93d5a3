"""Figures people read (issue 17): map.png inside the mapped box with the truth, map.ply with
the probability as a scalar property, image's truth direction, sorted peaks, labels inside the
plot, and a warning when ``image`` is handed a moving recording. The commands run for real."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import yaml
from ros_harness import run_cli
from test_mapper_cli import MOUNT_Z, TRUTH, write_sim_bag

BOUNDS = [[0.0, 0.0, 0.0], [5.0, 4.0, 3.0]]
# the simulated bag and a full offline map: minutes on a loaded 2-core machine
pytestmark = pytest.mark.timeout(1200)


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    """A run directory as demo leaves it: run.mcap and the scenario.yaml beside it."""
    out = tmp_path_factory.mktemp("run")
    write_sim_bag(out / "run.mcap")
    scenario = {
        "name": "figures",
        "bounds": BOUNDS,
        "sources": [
            {"isotope": iso, "activity_uCi": 100.0, "position": [float(v) for v in pos]}
            for iso, pos in TRUTH.items()
        ],
        "background_cps": 5.0,
        "camera_mount": [0.0, 0.0, MOUNT_Z, 0.0, 0.0, 0.0],
    }
    (out / "scenario.yaml").write_text(yaml.safe_dump(scenario))
    return out


def test_map_box_truth_and_ply_probability(demo_dir, tmp_path):
    out = tmp_path / "out"
    res = run_cli(
        ["map", demo_dir / "run.mcap", "--json", "--out", out,
         "--camera-mount", f"0,0,{MOUNT_Z},0,0,0"],
        timeout=300,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["bounds"][0] == pytest.approx(BOUNDS[0])  # the scenario's box, not -2.7 m
    assert {t["isotope"] for t in summary["truth"]} == set(TRUTH)
    import open3d as o3d

    cloud = o3d.t.io.read_point_cloud(str(out / "map.ply"))
    probability = cloud.point.probability.numpy().ravel()
    assert probability.size == summary["ply_voxels"] > 0
    assert probability.min() >= 0.5 and probability.max() <= 1.0
    header = (out / "map.ply").read_bytes().split(b"end_header")[0].decode()
    assert "property float probability" in header and "property uchar red" in header
    assert o3d.io.read_point_cloud(str(out / "map.ply")).has_colors()  # legacy readers too


def test_default_box_starts_at_the_floor():
    from gamma_loc.cli.map import _box

    args = argparse.Namespace(bounds=None, margin=3.0, voxel=0.1, floor=0.0)
    positions = np.array([[1.0, 0.8, 0.5], [4.0, 0.8, 0.5]])
    lo, hi = _box(args, positions, None)
    assert lo[2] == 0.0 and lo[0] == pytest.approx(-2.0) and hi[2] == pytest.approx(3.5)


def test_image_warns_on_a_moving_bag_sorts_peaks_and_knows_the_truth(demo_dir, tmp_path):
    png = tmp_path / "sky.png"
    res = run_cli(
        ["image", demo_dir / "run.mcap", "--isotope", "Cs-137", "--json", "--png", png],
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    warning = [line for line in res.stderr.splitlines() if "warning" in line]
    assert warning and "moved 3.00 m" in warning[0], res.stderr
    out = json.loads(res.stdout)
    fractions = [p["fraction"] for p in out["peaks"]]
    assert fractions == sorted(fractions, reverse=True) and fractions
    truth = {t["isotope"]: t for t in out["truth"]}
    # the first pose: base_link at (1.0, 0.8, 0.2), camera 0.3 m above it, axes of map
    d = TRUTH["Cs-137"] - np.array([1.0, 0.8, 0.2 + MOUNT_Z])
    assert truth["Cs-137"]["azimuth_deg"] == pytest.approx(np.degrees(np.arctan2(d[1], d[0])))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_peak_labels_face_the_middle():
    from gamma_loc.cli.image import _label_offset

    (dx, dy), ha, va = _label_offset(175.0, 85.0)
    assert dx < 0 and ha == "right" and dy < 0 and va == "top"
    (dx, dy), ha, va = _label_offset(-175.0, -85.0)
    assert dx > 0 and ha == "left" and dy > 0 and va == "bottom"


def test_empty_map_still_writes_a_ply(tmp_path):
    """A map with no voxel above the threshold (a mission stopped early): open3d refuses to
    write an empty cloud, which made ``demo`` fail at its very end; the file must still exist
    and read back as zero points with the same properties."""
    import open3d as o3d

    from gamma_loc.mapping.export import write_ply
    from gamma_loc.mapping.occupancy.radiation_map import RadiationMap

    rmap = RadiationMap(np.array(BOUNDS), 0.5)
    path = tmp_path / "map.ply"
    assert write_ply(rmap, path, threshold=0.99) == 0
    assert len(o3d.t.io.read_point_cloud(str(path)).point.positions) == 0
    assert b"property float probability" in path.read_bytes()
