"""``up --replay BAG``: node parameters from the bag's own config (``msg_adapters.bag_config``),
so that a replay images, maps and plans in the recorded run's mount, bounds, voxel size and
isotopes with no flag given. A ``--params`` file still overrides them."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from gamma_loc.cli.errors import InputError

# bag config key -> (node, parameter) pairs it sets
TARGETS: dict[str, list[tuple[str, str]]] = {
    "camera_mount": [
        ("mlem_imager", "camera_mount"),
        ("radiation_mapper", "mlem3d_camera_mount"),
        ("fim_planner", "camera_mount"),
    ],
    "bounds": [("radiation_mapper", "bounds"), ("fim_planner", "bounds")],
    "voxel_size": [("radiation_mapper", "voxel_size")],
    "isotopes": [("mlem_imager", "isotopes"), ("radiation_mapper", "mlem3d_isotopes")],
}
REPLAY_DEFAULTS = {k: "the nodes' shipped parameters (config/*.yaml)" for k in TARGETS}


def replay_parameters(bag: Path) -> dict[str, dict[str, Any]]:
    """Per-node parameters from the bag's config; prints what it used and what it did not."""
    from msg_adapters.bag import BagError
    from msg_adapters.bag_config import describe, read_bag_config

    try:
        cfg, problems = read_bag_config(bag)
    except BagError as err:
        raise InputError(bag, str(err).removeprefix(f"{bag}: ")) from err
    for line in problems + describe(cfg, REPLAY_DEFAULTS):
        print(f"up: {bag}: {line}", file=sys.stderr, flush=True)
    per_node: dict[str, dict[str, Any]] = {}
    for key, targets in TARGETS.items():
        if key in cfg.values:
            value = cfg.values[key]
            value = float(value) if key == "voxel_size" else value
            for node, param in targets:
                per_node.setdefault(node, {})[param] = value
    return per_node
