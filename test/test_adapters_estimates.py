"""The source table, goal and mission-state messages round-trip through CDR (no DDS)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message

from gamma_loc.estimation.table import SourceEstimate, spread_of
from gamma_loc.geometry import make_pose, rpy_to_matrix
from msg_adapters.estimates import (
    ISOTOPE_TABLE,
    estimates_from_message,
    estimates_message,
    markers_message,
    poses_message,
)
from msg_adapters.mission import (
    goal_from_message,
    goal_message,
    state_from_message,
    state_message,
)
from msg_adapters.pointcloud import PointCloudError, array_to_pointcloud2

finite = st.floats(-1e3, 1e3, allow_nan=False, width=32)


def _covariance(rng: np.random.Generator) -> np.ndarray:
    a = rng.normal(size=(3, 3)) * 0.1
    return a @ a.T + np.eye(3) * 1e-4


@st.composite
def estimates(draw) -> list[SourceEstimate]:
    n = draw(st.integers(0, 6))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    out = []
    for _ in range(n):
        cov = _covariance(rng)
        out.append(
            SourceEstimate.from_covariance(
                np.array([draw(finite), draw(finite), draw(finite)], dtype=np.float64),
                cov,
                isotope=draw(st.sampled_from((*ISOTOPE_TABLE, ""))),
                confidence=float(np.float32(draw(st.floats(0, 1)))),
                activity_uci=float(np.float32(draw(st.floats(0, 1e4) | st.just(math.nan)))),
                activity_sigma_uci=float(np.float32(draw(st.floats(0, 1e3)))),
                n_events=draw(st.integers(0, 2**32 - 1)),
            )
        )
    return out


def _through_cdr(msg):
    return deserialize_message(serialize_message(msg), type(msg))


@settings(max_examples=60, deadline=None)
@given(estimates())
def test_table_round_trip(table):
    back = estimates_from_message(_through_cdr(estimates_message(table, "map")))
    assert len(back) == len(table)
    for a, b in zip(table, back, strict=True):
        np.testing.assert_array_equal(a.position, b.position)  # FLOAT64: exact
        np.testing.assert_array_equal(a.covariance, b.covariance)
        assert b.spread_m == pytest.approx(a.spread_m, rel=1e-6)  # FLOAT32
        assert b.isotope == a.isotope
        assert b.confidence == a.confidence
        assert b.n_events == a.n_events
        assert (math.isnan(a.activity_uci) and math.isnan(b.activity_uci)) or (
            b.activity_uci == a.activity_uci
        )


def test_table_layout_is_the_documented_one():
    msg = estimates_message([SourceEstimate(np.array([1.0, 2.0, 3.0]), 0.1, "Co-60")], "map")
    names = [f.name for f in msg.fields]
    assert names == [
        "x", "y", "z", "cov_xx", "cov_xy", "cov_xz", "cov_yy", "cov_yz", "cov_zz",
        "spread", "activity", "activity_sigma", "isotope", "confidence", "n_events",
    ]  # fmt: skip
    assert msg.header.frame_id == "map" and msg.height == 1 and not msg.is_bigendian
    (e,) = estimates_from_message(msg)
    assert e.isotope == "Co-60" and e.spread_m == pytest.approx(0.1)
    np.testing.assert_allclose(e.covariance, np.eye(3) * 0.01, rtol=1e-12)
    assert math.isnan(e.activity_uci)


def test_not_a_table_is_refused():
    cloud = array_to_pointcloud2(np.zeros(2, [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]))
    with pytest.raises(PointCloudError, match="not a source table"):
        estimates_from_message(cloud)


def test_rviz_views_follow_the_table():
    cov = np.diag([0.04, 0.01, 0.0025])
    table = [SourceEstimate.from_covariance(np.array([1.0, 2.0, 3.0]), cov, isotope="Cs-137")]
    assert table[0].spread_m == pytest.approx(spread_of(cov)) == pytest.approx(0.2)
    poses = poses_message(table, "map")
    assert poses.poses[0].position.y == 2.0
    markers = markers_message(table, "map").markers
    assert [m.ns for m in markers] == ["", "sources", "labels"]
    assert markers[1].scale.x == pytest.approx(0.4)
    assert markers[2].text.startswith("Cs-137")


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-10, 10), st.floats(-10, 10), st.floats(0, 3), st.floats(-math.pi, math.pi),
    st.floats(-0.5, 0.5), st.floats(0.0, 1.0),
)  # fmt: skip
def test_goal_round_trip(x, y, z, yaw, mx, mz):
    mount = make_pose([mx, 0.0, mz])
    base = make_pose([0.0, 0.0, 0.0], rpy_to_matrix(0.0, 0.0, yaw))
    camera = base @ mount
    goal = np.array([x, y, z])
    back = goal_from_message(_through_cdr(goal_message(goal, camera[:3, 3], base, mount, "map")))
    # the base goal plus the mount, rotated as the robot stands now, is the camera goal
    np.testing.assert_allclose(back[:3, 3] + base[:3, :3] @ mount[:3, 3], goal, atol=1e-9)
    assert abs(np.linalg.det(back[:3, :3]) - 1.0) < 1e-9


def test_state_round_trip_and_levels():
    values = {"phase": "dwelling", "waypoints": "3", "stop_reason": ""}
    msg = _through_cdr(state_message(values, "map"))
    assert state_from_message(msg) == values
    assert msg.status[0].level == b"\x00" and msg.status[0].message == "dwelling"
    stopped = state_message({**values, "stop_reason": "time_limit"}, "map")
    assert stopped.status[0].level == b"\x01"
    assert stopped.status[0].message == "stopped: time_limit"
    failed = state_message(values, "map", error="bad map")
    assert failed.status[0].level == b"\x02"
    assert state_from_message(failed) == values
    failed.status[0].name = "another/status"
    assert state_from_message(failed) == {}


def test_readme_prints_the_isotope_index():
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for n, name in enumerate(ISOTOPE_TABLE):
        assert f"| {n} | {name} |" in readme
