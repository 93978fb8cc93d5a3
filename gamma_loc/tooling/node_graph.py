"""The gamma_loc node graph as processes: which console scripts, with which parameters.

``gamma-loc up`` (pip installs) and ``launch/gamma_loc.launch.py`` (apt installs) start the same
graph from the same parameter files. Parameters reach each node as ROS params files, applied in
this order (later wins):

1. ``config/<node>.yaml`` -- the shipped defaults,
2. values derived from the ``--sim`` scenario (bounds, robot start, camera mount, isotopes),
3. the user's ``--params`` files,
4. what the chosen transport flags say (``--tcp H:P`` really means that host and port),
   plus ``use_sim_time`` when replaying a bag.

This module knows the nodes by name only: it imports no node module (their parameter tables are
read by :mod:`gamma_loc.tooling.docs` and the tests, which check that every parameter written
here is one its node declares).
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

NODES = ("camera_driver", "mlem_imager", "radiation_mapper", "fim_planner", "sim_robot")
PACKAGE = "gamma_loc"


def find_executable(name: str) -> str:
    """A console script: beside this Python (venv), on PATH, or in lib/gamma_loc (colcon)."""
    candidates = [Path(sys.executable).parent / name]
    found = shutil.which(name)
    if found:
        candidates.append(Path(found))
    candidates.append(Path(sys.prefix) / "lib" / PACKAGE / name)
    for path in candidates:
        if path.is_file():
            return str(path)
    raise FileNotFoundError(f"console script {name!r} not found (is gamma_loc installed?)")


def config_dir() -> Path | None:
    """Shipped parameter files: the checkout's config/, else <prefix>/share/gamma_loc/config."""
    checkout = Path(__file__).resolve().parents[2] / "config"
    candidates = [checkout, Path(sys.prefix) / "share" / PACKAGE / "config"]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE)) / "config")
    except Exception:  # no ament index (pip installs) or not installed with colcon
        pass
    return next((c for c in candidates if c.is_dir()), None)


def default_params_file(node: str) -> Path | None:
    directory = config_dir()
    path = directory / f"{node}.yaml" if directory is not None else None
    return path if path is not None and path.is_file() else None


def shipped_parameters(node: str) -> dict[str, Any]:
    """The values in ``config/<node>.yaml``, the first file every node loads ({} if none)."""
    path = default_params_file(node)
    data = yaml.safe_load(path.read_text()) if path is not None else None
    section = (data or {}).get(node) or {}
    return dict(section.get("ros__parameters") or {})


def _flat(values: Any) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=float).ravel()]


def scenario_parameters(scenario: Any) -> dict[str, dict[str, Any]]:
    """Node parameters that must agree with a simulated world."""
    bounds = _flat(scenario.bounds)
    mount = np.asarray(scenario.camera_mount, dtype=float)
    if mount.shape == (4, 4):
        from gamma_loc.geometry import matrix_to_rpy

        mount = np.concatenate([mount[:3, 3], matrix_to_rpy(mount[:3, :3])])
    isotopes = sorted({getattr(s.isotope, "name", str(s.isotope)) for s in scenario.sources})
    per_node: dict[str, dict[str, Any]] = {
        "mlem_imager": {"camera_mount": _flat(mount)},
        # the mlem3d mode poses events itself: it needs the mount too
        "radiation_mapper": {"bounds": bounds, "mlem3d_camera_mount": _flat(mount)},
        "fim_planner": {"bounds": bounds, "camera_mount": _flat(mount)},
        "sim_robot": {},
    }
    if isotopes:
        per_node["mlem_imager"]["isotopes"] = isotopes
        per_node["radiation_mapper"]["mlem3d_isotopes"] = isotopes
    if scenario.obstacles:
        per_node["fim_planner"]["obstacles"] = [
            v for box in scenario.obstacles for v in _flat(box.min) + _flat(box.max)
        ]
    robot = scenario.robot
    if robot is not None:
        per_node["sim_robot"].update(
            start=_flat(robot.start)[:3], speed=float(robot.speed), planar=bool(robot.planar)
        )
        per_node["fim_planner"]["planar"] = bool(robot.planar)
    return per_node


class _NoAliasDumper(yaml.SafeDumper):
    """rcl's params parser refuses YAML anchors/aliases (shared lists would get them)."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def write_params_file(path: Path, per_node: Mapping[str, Mapping[str, Any]]) -> Path | None:
    """A ROS 2 params file with one section per node; None if there is nothing to say."""
    body = {node: {"ros__parameters": dict(params)} for node, params in per_node.items() if params}
    if not body:
        return None
    path.write_text(yaml.dump(body, Dumper=_NoAliasDumper, sort_keys=False))
    return path


def node_command(node: str, params_files: list[Path]) -> list[str]:
    argv = [find_executable(node), "--ros-args", "-r", f"__node:={node}"]
    for f in params_files:
        argv += ["--params-file", str(f)]
    return argv
