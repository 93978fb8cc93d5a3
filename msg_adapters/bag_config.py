"""What a replay needs to know about the run that made a bag, stored in the bag itself.

Design: ``gamma-loc record`` asks the live nodes for their parameters when the recording ends
and writes one message on :data:`CONFIG_TOPIC` (std_msgs/String, a JSON object; last one wins):

    {"format": 1, "camera_mount": [x, y, z, roll, pitch, yaw], "bounds": [xmin .. zmax],
     "voxel_size": 0.1, "isotopes": ["Cs-137"], "map_frame": "map",
     "from": {"camera_mount": "/mlem_imager", ...}}

The mount is also in the bag as TF (``/tf_static``, ``base_link -> gamma_camera``) wherever a
node or the robot's URDF latched it; that one wins over the JSON's. ``gamma-loc map`` and
``gamma-loc up --replay`` read :func:`read_bag_config`; a key the bag lacks falls back to
:data:`DEFAULTS`, and both commands print which ones they fell back to.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

CONFIG_TOPIC = "/gamma_loc/config"
CONFIG_TYPE = "std_msgs/msg/String"
FORMAT = 1
KEYS = ("camera_mount", "bounds", "voxel_size", "isotopes")
# (node, parameter) for each key, in order of preference: where `record` reads it
SOURCES: dict[str, list[tuple[str, str]]] = {
    "camera_mount": [("mlem_imager", "camera_mount"), ("radiation_mapper", "mlem3d_camera_mount")],
    "bounds": [("radiation_mapper", "bounds"), ("fim_planner", "bounds")],
    "voxel_size": [("radiation_mapper", "voxel_size")],
    "isotopes": [("mlem_imager", "isotopes"), ("radiation_mapper", "mlem3d_isotopes")],
    "map_frame": [("radiation_mapper", "map_frame"), ("mlem_imager", "map_frame")],
}
DEFAULTS: dict[str, Any] = {
    "camera_mount": [0.0] * 6,  # identity: the camera at base_link
    "bounds": None,  # the consumer's own default (map: the dwells +/- margin)
    "voxel_size": None,  # the consumer's own default
    "isotopes": None,  # the consumer's own default (map: auto)
}


@dataclass
class BagConfig:
    values: dict[str, Any] = field(default_factory=dict)  # only what the bag had
    origin: dict[str, str] = field(default_factory=dict)  # key -> where it came from

    def get(self, key: str) -> Any:
        return self.values.get(key, DEFAULTS.get(key))

    def missing(self) -> list[str]:
        return [k for k in KEYS if k not in self.values]


def config_json(values: dict[str, Any], origin: dict[str, str]) -> str:
    return json.dumps({"format": FORMAT, **values, "from": origin}, sort_keys=True)


def config_message(values: dict[str, Any], origin: dict[str, str]):
    from std_msgs.msg import String

    return String(data=config_json(values, origin))


def _valid(key: str, v: Any) -> bool:
    if key in ("camera_mount", "bounds"):
        return isinstance(v, list) and len(v) == 6 and bool(np.isfinite(v).all())
    if key == "voxel_size":
        return isinstance(v, int | float) and v > 0
    if key == "isotopes":
        return isinstance(v, list) and all(isinstance(s, str) for s in v) and bool(v)
    return isinstance(v, str)


def parse_config(text: str) -> tuple[dict[str, Any], dict[str, str], list[str]]:
    """(values, origin, problems) of one config message; bad keys are left out and named."""
    try:
        doc = json.loads(text)
    except ValueError as err:
        return {}, {}, [f"{CONFIG_TOPIC}: not JSON ({err})"]
    if not isinstance(doc, dict):
        return {}, {}, [f"{CONFIG_TOPIC}: not a JSON object"]
    values, problems = {}, []
    for key in (*KEYS, "map_frame"):
        if key in doc:
            if _valid(key, doc[key]):
                values[key] = doc[key]
            else:
                problems.append(f"{CONFIG_TOPIC}: bad {key} {doc[key]!r} ignored")
    origin = {k: str(v) for k, v in (doc.get("from") or {}).items() if k in values}
    return values, origin, problems


def _mount_from_tf(msg, base: str, camera: str) -> list[float] | None:
    from gamma_loc.geometry import matrix_to_rpy
    from msg_adapters.tf import transform_to_matrix

    for tr in msg.transforms:
        if tr.header.frame_id.lstrip("/") == base and tr.child_frame_id.lstrip("/") == camera:
            try:
                t = transform_to_matrix(tr.transform)
            except ValueError:
                return None
            return [*map(float, t[:3, 3]), *map(float, matrix_to_rpy(t[:3, :3]))]
    return None


def read_bag_config(
    path: str | os.PathLike, base: str = "base_link", camera: str = "gamma_camera"
) -> tuple[BagConfig, list[str]]:
    """The bag's config (the last config message, the mount from /tf_static) and problems."""
    from msg_adapters.bag import bag_topics, read_messages

    have = {t.name: t.type_name for t in bag_topics(path)}
    wanted = ((CONFIG_TOPIC, CONFIG_TYPE), ("/tf_static", "tf2_msgs/msg/TFMessage"))
    topics = [t for t, type_name in wanted if have.get(t) == type_name]
    cfg, problems = BagConfig(), []
    if not topics:
        return cfg, problems
    tf_mount = None
    for topic, msg, _ in read_messages(path, topics):
        if topic == CONFIG_TOPIC:
            values, origin, problems = parse_config(msg.data)
            cfg.values.update(values)
            cfg.origin.update({k: origin.get(k, CONFIG_TOPIC) for k in values})
        else:
            tf_mount = _mount_from_tf(msg, base, camera) or tf_mount
    if tf_mount is not None:  # what the nodes saw wins over what the parameters said
        cfg.values["camera_mount"] = tf_mount
        cfg.origin["camera_mount"] = f"/tf_static {base} -> {camera}"
    return cfg, problems


def describe(cfg: BagConfig, defaults: dict[str, str], skip=()) -> list[str]:
    """Lines for the console: what came from the bag, what fell back to which default (keys in
    ``skip``: given some other way, not mentioned)."""
    lines = [f"bag config: {k} = {cfg.values[k]} (from {cfg.origin.get(k, '?')})"
             for k in KEYS if k in cfg.values]  # fmt: skip
    missing = [k for k in cfg.missing() if k not in skip]
    if missing:
        lines.append(
            "bag has no " + ", ".join(missing) + "; defaults used: "
            + ", ".join(f"{k} = {defaults.get(k, DEFAULTS.get(k))}" for k in missing)
        )
    return lines
