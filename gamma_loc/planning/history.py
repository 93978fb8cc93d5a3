"""The mission history: what ``fim_planner`` saves after every change to restart where it was.

One JSON object for every strategy, written with :mod:`gamma_loc.atomic_write` (a crash leaves
the old file or the new one)::

    {"strategy": "single" | "multi", "start_time": s | null,
     "dwells": [{"position": [x, y, z], "start": s, "end": s, "counts": n, "peak": [3] | null,
                 "imaged_events": n, "rotation": [[3] x 3] (optional)}, ...],
     "decisions": n, "stop_reason": "" | StopReason,
     "dwell_ids": [[id, start, end], ...], "last_goal": [x, y, z] | null,
     "last_goal_time": s | null}

The mission core fills the first five (``MissionCore.history``); the node adds the dwell ids it
has seen and the last goal it sent. Files of earlier versions load too: a single-source history
without ``strategy``, and the multi-source layout with ``poses`` / ``starts`` / ``ends``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gamma_loc.atomic_write import atomic_write_text
from gamma_loc.planning.dwells import DwellObservation
from gamma_loc.planning.stop import StopReason

DwellKey = tuple[int, float, float]  # (dwell id, start, end): an imager restart reuses ids


@dataclass
class MissionHistory:
    strategy: str
    dwells: list[DwellObservation] = field(default_factory=list)
    decisions: int = 0
    stop_reason: StopReason | None = None
    start_time: float | None = None
    dwell_ids: set[DwellKey] = field(default_factory=set)
    last_goal: np.ndarray | None = None
    last_goal_time: float | None = None  # clock seconds when ``last_goal`` went out

    def to_dict(self) -> dict:
        return {
            "strategy": self.strategy,
            "start_time": self.start_time,
            "dwells": [dwell_to_dict(d) for d in self.dwells],
            "decisions": int(self.decisions),
            "stop_reason": str(self.stop_reason or ""),
            "dwell_ids": [list(k) for k in sorted(self.dwell_ids)],
            "last_goal": None if self.last_goal is None else [float(v) for v in self.last_goal],
            "last_goal_time": None if self.last_goal is None else self.last_goal_time,
        }

    @classmethod
    def from_dict(cls, data: dict) -> MissionHistory:
        """ValueError (or KeyError / TypeError) when ``data`` is not a mission history."""
        if not isinstance(data, dict):
            raise ValueError("a mission history is a JSON object")
        if "poses" in data:  # the multi-source layout of earlier versions
            dwells = _legacy_dwells(data)
        else:
            dwells = [dwell_from_dict(v) for v in data["dwells"]]
        goal, t_goal = data.get("last_goal"), data.get("last_goal_time")
        start = data.get("start_time")
        return cls(
            strategy=str(data.get("strategy", "single")),
            dwells=dwells,
            decisions=int(data.get("decisions", 0)),
            stop_reason=StopReason.parse(str(data.get("stop_reason") or "")),
            start_time=None if start is None else float(start),
            dwell_ids={
                (int(k[0]), float(k[1]), float(k[2]))
                for k in data.get("dwell_ids", [])
                if isinstance(k, list) and len(k) == 3
            },
            last_goal=None if goal is None else np.asarray(goal, dtype=float).reshape(3),
            last_goal_time=None if goal is None or t_goal is None else float(t_goal),
        )


def dwell_to_dict(d: DwellObservation) -> dict:
    out = {
        "position": [float(v) for v in d.position],
        "start": float(d.start),
        "end": float(d.end),
        "counts": int(d.counts),
        "peak": None if d.peak_direction is None else [float(v) for v in d.peak_direction],
        "imaged_events": int(d.imaged_events),
    }
    if d.rotation is not None:
        out["rotation"] = np.asarray(d.rotation, dtype=float).tolist()
    return out


def dwell_from_dict(v: dict) -> DwellObservation:
    peak, rotation = v.get("peak"), v.get("rotation")
    return DwellObservation(
        np.asarray(v["position"], dtype=float).reshape(3),
        float(v["start"]),
        float(v["end"]),
        int(v["counts"]),
        None if peak is None else np.asarray(peak, dtype=float).reshape(3),
        int(v.get("imaged_events", 0)),
        None if rotation is None else np.asarray(rotation, dtype=float).reshape(3, 3),
    )


def _legacy_dwells(data: dict) -> list[DwellObservation]:
    poses, starts, ends = data["poses"], data["starts"], data["ends"]
    if not (len(poses) == len(starts) == len(ends)):
        raise ValueError("poses, starts and ends differ in length")
    out = []
    for p, a, b in zip(poses, starts, ends, strict=True):
        pose = np.asarray(p, dtype=float).reshape(4, 4)
        position, rotation = pose[:3, 3].copy(), pose[:3, :3].copy()
        out.append(DwellObservation(position, float(a), float(b), 0, rotation=rotation))
    return out


def save_history(path: str | os.PathLike, history: MissionHistory) -> Path:
    """Write ``history`` atomically (OSError when the file cannot be written)."""
    return atomic_write_text(path, json.dumps(history.to_dict()))


def load_history(path: str | os.PathLike) -> MissionHistory | None:
    """The history saved at ``path``; None when there is none. Raises OSError or ValueError
    (KeyError, TypeError) for a file that is not a readable history."""
    try:
        text = Path(path).expanduser().read_text()
    except FileNotFoundError:
        return None
    return MissionHistory.from_dict(json.loads(text))
