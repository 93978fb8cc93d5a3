"""The run's configuration in the bag (msg_adapters.bag_config): ``gamma-loc map`` uses the mount
from /tf_static and the bounds, voxel size and isotopes from /gamma_loc/config with no flag
given, and says which defaults it used for a bag without them."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ros_harness import run_cli
from test_mapper_cli import MOUNT_Z, T0, TRUTH, write_sim_bag

from gamma_loc.geometry import make_pose
from gamma_loc.listmode import HIT_DTYPE
from msg_adapters.bag import BagWriter
from msg_adapters.bag_config import CONFIG_TOPIC, config_message, parse_config, read_bag_config
from msg_adapters.events import hits_to_pointcloud2
from msg_adapters.stamps import from_sec
from msg_adapters.tf import matrix_to_transform_stamped, tf_message
from msg_adapters.transforms import matrix_to_odometry

BOUNDS = [0.0, 0.0, 0.0, 5.0, 4.0, 2.5]


def _config(bag) -> None:
    mount = matrix_to_transform_stamped(
        make_pose([0.0, 0.0, MOUNT_Z]), "base_link", "gamma_camera", from_sec(0.0)
    )
    bag.write("/tf_static", tf_message([mount]), int(T0 * 1e9))
    # 0.15 m: not the default 0.1 m, so the test sees the config used; at 0.2 m the four 60 s
    # dwells' Cs-137 component stayed below the 0.5 source threshold (measured on this tree)
    values = {"bounds": BOUNDS, "voxel_size": 0.15, "isotopes": ["Cs-137", "Co-60"],
              "camera_mount": [0.0, 0.0, 9.0, 0.0, 0.0, 0.0]}  # fmt: skip
    bag.write(CONFIG_TOPIC, config_message(values, {"bounds": "/radiation_mapper bounds"}),
              int(T0 * 1e9))  # fmt: skip


def test_parse_config_keeps_good_keys_and_names_bad_ones():
    values, origin, problems = parse_config(
        json.dumps(
            {"bounds": [0, 0, 0, 1, 1], "voxel_size": 0.1, "isotopes": ["Cs-137"],
             "from": {"voxel_size": "/radiation_mapper voxel_size"}}
        )
    )  # fmt: skip
    assert values == {"voxel_size": 0.1, "isotopes": ["Cs-137"]}
    assert origin == {"voxel_size": "/radiation_mapper voxel_size"}
    assert problems == [f"{CONFIG_TOPIC}: bad bounds [0, 0, 0, 1, 1] ignored"]
    assert parse_config("{not json")[2][0].startswith(f"{CONFIG_TOPIC}: not JSON")


@pytest.mark.timeout(900)  # a Monte Carlo run on a cold numba cache, loaded machine
def test_map_uses_the_bags_config_with_no_flag(tmp_path):
    bag = tmp_path / "with_config.mcap"
    write_sim_bag(bag, extra=_config)
    cfg, problems = read_bag_config(bag)
    assert not problems and not cfg.missing()
    assert cfg.values["camera_mount"] == pytest.approx([0, 0, MOUNT_Z, 0, 0, 0])  # TF wins
    assert cfg.origin["camera_mount"] == "/tf_static base_link -> gamma_camera"
    # cold numba caches: ~100 s quiet, 276 s seen at load 8; the test's own limit is 900 s
    res = run_cli(["map", bag, "--json", "--out", tmp_path / "out"], timeout=840)
    assert res.returncode == 0, res.stderr
    assert "bag config: bounds" in res.stderr and "defaults used" not in res.stderr
    summary = json.loads(res.stdout)
    assert np.ravel(summary["bounds"]).tolist() == pytest.approx(BOUNDS, abs=1e-9)
    assert summary["voxel"] == pytest.approx(0.15)
    assert summary["isotopes"] == ["Cs-137", "Co-60"]
    for d in summary["dwell_list"]:
        assert d["z"] == pytest.approx(0.2 + MOUNT_Z, abs=1e-6)  # the mount, not z 0.2
    for iso, pos in TRUTH.items():
        mine = [s for s in summary["sources"] if s["isotope"] == iso]
        assert mine and np.linalg.norm([mine[0][k] for k in "xyz"] - pos) < 0.4, mine


def test_a_bag_without_config_says_which_defaults_it_used(tmp_path):
    bag = tmp_path / "old.mcap"
    with BagWriter(bag) as w:
        for k in range(20):  # moving all the time: no dwell
            t = T0 + 0.1 * k
            w.write("/odom", matrix_to_odometry(make_pose([0.1 * k, 0, 0]), stamp=from_sec(t)),
                    int(t * 1e9))  # fmt: skip
        cloud = hits_to_pointcloud2(np.zeros(0, dtype=HIT_DTYPE), stamp_sec=T0)
        w.write("/gamma_camera/events", cloud, int(T0 * 1e9))
    res = run_cli(["map", bag, "--out", tmp_path / "out"], timeout=600)
    assert res.returncode == 2
    line = next(ln for ln in res.stderr.splitlines() if "defaults used" in ln)
    for text in ("camera_mount = identity", "bounds = the dwells +/- --margin",
                 "voxel_size = 0.10 m", "isotopes = auto"):  # fmt: skip
        assert text in line, line
