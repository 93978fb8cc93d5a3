"""Test-run set-up: one ROS domain per run, isolated rclpy contexts, loud failure on CI skips."""

from __future__ import annotations

import fcntl
import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
_LOCKS = []


def _claim_domain_id() -> int:
    """A ROS_DOMAIN_ID no other concurrent test run on this machine holds (flock per id)."""
    start = os.getpid() % 90
    for i in range(90):
        dom = 10 + (start + i) % 90
        f = open(f"/tmp/gamma_loc_ros_domain_{dom}.lock", "w")  # noqa: SIM115 - held for the run
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _LOCKS.append(f)
        return dom
    raise RuntimeError("no free ROS_DOMAIN_ID in 10..99")


# Set before anything imports rclpy, so every node and subprocess of this run shares it.
os.environ["ROS_DOMAIN_ID"] = str(_claim_domain_id())
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_PYTHON_CHECK_FIELDS"] = "1"
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture
def ros_context():
    """An rclpy context of its own on this run's domain; shut down after the test."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    try:
        yield ctx
    finally:
        ctx.try_shutdown()


@pytest.fixture
def ros_node(ros_context):
    """A throwaway node in the isolated context (for subscribing and publishing in tests)."""
    import rclpy

    node = rclpy.create_node(f"test_node_{os.getpid()}", context=ros_context)
    try:
        yield node
    finally:
        node.destroy_node()


@pytest.fixture(scope="module")
def private_calibration_cache(tmp_path_factory):
    """The module's calibrations in a cache of its own (``GAMMA_LOC_CACHE_DIR``): computed from
    the current code, never read from another run's files."""
    mp = pytest.MonkeyPatch()
    mp.setenv("GAMMA_LOC_CACHE_DIR", str(tmp_path_factory.mktemp("calib")))
    yield
    mp.undo()


def pytest_report_header(config):
    return f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} (localhost discovery)"


def pytest_sessionfinish(session, exitstatus):
    # A skipped test in CI is a failure to investigate, not a pass.
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    skipped = len(reporter.stats.get("skipped", [])) if reporter else 0
    if os.environ.get("CI") and skipped and session.exitstatus == 0:
        reporter.write_line(f"FAILED: {skipped} test(s) skipped in CI", red=True)
        session.exitstatus = 1
