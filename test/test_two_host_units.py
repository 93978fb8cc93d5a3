"""The pieces of the two-host deployment that need no rig (the rig itself: test_two_host.py):
``gamma-loc up --only / --except`` and the mapper's voxel throttle."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from ros_harness import run_cli

from gamma_loc.cli import up
from gamma_loc.cli.errors import CliError
from msg_adapters.map_policy import VoxelThrottle


def _plan(tmp_path, *argv: str) -> list[str]:
    parser = argparse.ArgumentParser()
    up.add_arguments(parser)
    return [s.name for s in up.plan(parser.parse_args(list(argv)), tmp_path)]


def test_only_and_except_split_the_graph_between_robot_and_base(tmp_path):
    robot = _plan(tmp_path, "--sim", "--only", "camera,driver,imager,robot")
    base = _plan(tmp_path, "--sim", "--except", "camera,driver,imager,robot")
    everything = _plan(tmp_path, "--sim")
    assert sorted(robot) == ["camera_driver", "mlem_imager", "sim_camera", "sim_robot"]
    assert sorted(base) == ["fim_planner", "radiation_mapper"]
    assert sorted(robot + base) == sorted(everything)
    # full names work as well as the short ones
    assert _plan(tmp_path, "--udp", "5000", "--only", "camera_driver,imager") == [
        "camera_driver", "mlem_imager",
    ]  # fmt: skip


def test_a_selection_that_cannot_work_is_refused(tmp_path):
    with pytest.raises(CliError, match="one host"):
        _plan(tmp_path, "--sim", "--only", "driver")  # the camera serves it on loopback
    with pytest.raises(CliError, match="no process"):
        _plan(tmp_path, "--udp", "5000", "--only", "robot")  # no sim_robot without --sim


def test_unknown_names_and_both_options_are_one_line_errors():
    res = run_cli(["up", "--sim", "--only", "driver,nosuch"], timeout=60)
    assert res.returncode == 2
    assert "'driver,nosuch': expected names from" in res.stderr.strip().splitlines()[-1]
    res = run_cli(["up", "--sim", "--only", "driver", "--except", "imager"], timeout=60)
    assert res.returncode == 2 and "not allowed with" in res.stderr


def _cloud(n: int, value: float = 0.5) -> np.ndarray:
    return np.column_stack([np.arange(n), np.zeros(n), np.zeros(n), np.full(n, value)]).astype(
        np.float32
    )


def test_throttle_sends_the_first_at_once_and_the_newest_when_the_period_ends():
    t = VoxelThrottle(min_period_s=2.0)
    assert t.offer(_cloud(3), "s0", now=10.0) is not None
    assert t.offer(_cloud(4), "s1", now=10.5) is None  # inside the period: deferred
    assert t.offer(_cloud(5), "s2", now=11.0) is None  # replaces the deferred one
    assert t.due(11.9) is None and t.pending
    points, stamp = t.due(12.0)
    assert len(points) == 5 and stamp == "s2"  # the newest, with its own stamp
    assert not t.pending and t.sent == 2 and t.superseded == 1
    assert t.due(20.0) is None  # nothing left


def test_throttle_does_not_resend_an_unchanged_cloud():
    t = VoxelThrottle(min_period_s=0.0, change_only=True)
    assert t.offer(_cloud(3), "a", now=1.0) is not None
    assert t.offer(_cloud(3), "b", now=5.0) is None and t.skipped_unchanged == 1
    assert t.offer(_cloud(3, 0.6), "c", now=6.0) is not None  # an intensity changed
    assert t.offer(_cloud(0), "d", now=7.0) is not None  # a reset: the empty cloud goes out
    every = VoxelThrottle(min_period_s=0.0, change_only=False)
    assert every.offer(_cloud(3), "a", 1.0) is not None and every.offer(_cloud(3), "b", 1.0)


def test_throttle_bound_and_a_clock_that_goes_back():
    t = VoxelThrottle(min_period_s=5.0)
    assert t.budget_bytes_per_s(20_000) == 20_000 * 16 / 5.0
    assert VoxelThrottle(0.0).budget_bytes_per_s(10) == float("inf")
    assert t.offer(_cloud(1), "a", now=100.0) is not None
    assert t.offer(_cloud(2), "b", now=3.0) is not None  # a replay restarted the clock
