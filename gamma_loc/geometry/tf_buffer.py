"""A small TF buffer: a tree of frames, each edge a time-stamped transform, looked up with time
interpolation (no ROS; the ``/tf`` and ``/tf_static`` adapter is ``msg_adapters.tf``).

Every frame has one parent, as in tf2. A dynamic edge is a :class:`PoseBuffer` of
``T_parent_child`` samples (linear position, slerp rotation between samples); a static edge is
one transform valid at all times. :meth:`TransformBuffer.lookup` composes the edges from one frame
to another through their common ancestor, for whole arrays of times at once, and says for each
time whether every dynamic edge on the way covers it: between two samples always (as tf2),
beyond its newest or oldest one within ``tolerance_s`` (tf2 would refuse to extrapolate at all;
a slow ``map -> odom`` publisher, 1-10 Hz, is held for ``tolerance_s``).

:class:`CameraPoses` turns that into what the imaging and mapping cores consume: a stream of
``(t, T_map_camera)`` samples in time order, at the times of the robot's odometry, each resolved
once every transform it needs has arrived (or dropped after ``max_wait_s``). Without any TF the
odometry is taken to be in the map frame and composed with the configured camera mount, which is
how gamma_loc worked before it read TF.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from gamma_loc.geometry.poses import PoseBuffer


class TransformBuffer:
    """Frames and their transforms; ``tolerance_s``: how far a dynamic edge is held beyond (or
    between) its samples; ``history_s``: how much of each edge is kept."""

    def __init__(self, tolerance_s: float = 0.5, history_s: float = 30.0) -> None:
        self.tolerance_s = float(tolerance_s)
        self.history_s = float(history_s)
        self._parent: dict[str, str] = {}
        self._dynamic: dict[str, PoseBuffer] = {}
        self._static: dict[str, np.ndarray] = {}
        self.rejected = 0  # samples refused: non-finite, out of order, or a second parent

    @property
    def frames(self) -> set[str]:
        return set(self._parent) | set(self._parent.values())

    def add(self, parent: str, child: str, t: float, transform, static: bool = False) -> bool:
        """Add ``T_parent_child`` at time ``t`` (ignored for a static edge). A child that already
        has another parent keeps the first one (tf2 would flip between them)."""
        parent, child = parent.lstrip("/"), child.lstrip("/")
        tr = np.asarray(transform, dtype=np.float64)
        ok = bool(parent) and bool(child) and parent != child
        ok = ok and tr.shape == (4, 4) and bool(np.isfinite(tr).all())
        if not ok or self._parent.get(child, parent) != parent or self._makes_cycle(parent, child):
            self.rejected += 1
            return False
        self._parent[child] = parent
        if static:
            self._static[child] = tr.copy()
            self._dynamic.pop(child, None)
            return True
        self._static.pop(child, None)
        buf = self._dynamic.setdefault(child, PoseBuffer(max_gap_s=self.tolerance_s))
        if not buf.add(float(t), tr):
            self.rejected += 1
            return False
        if np.isfinite(self.history_s):  # inf: keep everything (a whole bag, read offline)
            buf.trim_before(float(t) - self.history_s)
        return True

    def _makes_cycle(self, parent: str, child: str) -> bool:
        return child in self._chain(parent) and self._parent.get(child) != parent

    def _chain(self, frame: str) -> list[str]:
        """frame, its parent, ..., the root."""
        out = [frame]
        while (frame := self._parent.get(frame, "")) and frame not in out:
            out.append(frame)
        return out

    def path(self, target: str, source: str) -> tuple[list[str], list[str]] | None:
        """(frames from source up to the common ancestor, from target up to it), each without
        the ancestor; None when the two frames are not connected."""
        up_s, up_t = self._chain(source.lstrip("/")), self._chain(target.lstrip("/"))
        common = next((f for f in up_s if f in up_t), None)
        if common is None:
            return None
        return up_s[: up_s.index(common)], up_t[: up_t.index(common)]

    def can_transform(self, target: str, source: str) -> bool:
        return self.path(target, source) is not None

    def newest(self, frame: str) -> float:
        """Newest sample time of the edge above ``frame`` (inf if static, nan if none)."""
        if frame in self._static:
            return np.inf
        buf = self._dynamic.get(frame)
        return buf.span[1] if buf is not None and len(buf) else np.nan

    def _edge(self, child: str, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """T_parent_child (n, 4, 4) and validity (n,) at ``times``."""
        n = times.size
        if child in self._static:
            return np.repeat(self._static[child][None], n, axis=0), np.ones(n, dtype=bool)
        buf = self._dynamic[child]
        pos, rot, _ = buf.at(times)
        # as tf2: any time between two samples interpolates, however far apart they are (a
        # loaded subscriber loses TF messages); beyond the ends only within the tolerance
        t0, t1 = buf.span
        ok = (times >= t0 - self.tolerance_s) & (times <= t1 + self.tolerance_s)
        out = np.repeat(np.eye(4)[None], n, axis=0)
        out[:, :3, :3], out[:, :3, 3] = rot, pos
        return out, ok

    def lookup(self, target: str, source: str, times) -> tuple[np.ndarray, np.ndarray]:
        """``T_target_source`` (n, 4, 4) at ``times`` (n,) and whether each one is known (n,)."""
        tq = np.atleast_1d(np.asarray(times, dtype=np.float64))
        n = tq.size
        eye = np.repeat(np.eye(4)[None], n, axis=0)
        legs = self.path(target, source)
        if legs is None:
            return eye, np.zeros(n, dtype=bool)
        ok = np.ones(n, dtype=bool)
        up_source = eye.copy()  # T_common_source
        for frame in legs[0]:
            edge, valid = self._edge(frame, tq)
            up_source = edge @ up_source
            ok &= valid
        up_target = eye.copy()  # T_common_target
        for frame in legs[1]:
            edge, valid = self._edge(frame, tq)
            up_target = edge @ up_target
            ok &= valid
        return _invert_many(up_target) @ up_source, ok


def _invert_many(t: np.ndarray) -> np.ndarray:
    out = np.repeat(np.eye(4)[None], len(t), axis=0)
    rt = np.transpose(t[:, :3, :3], (0, 2, 1))
    out[:, :3, :3] = rt
    out[:, :3, 3] = -np.einsum("nij,nj->ni", rt, t[:, :3, 3])
    return out


@dataclass
class PoseCounters:
    """What :class:`CameraPoses` did with the odometry it was given."""

    from_tf: int = 0  # poses resolved through TF
    from_odometry: int = 0  # poses from the odometry alone (no TF connects it): mount applied
    dropped: int = 0  # odometry times never resolved within max_wait_s
    source: str = "none"  # 'tf', 'odometry' or 'none': how the last pose was made
    notes: list[str] = field(default_factory=list)  # one-time explanations, for the node's log


class CameraPoses:
    """``(t, T_map_camera)`` samples from odometry and TF; see the module docstring.

    ``mount``: ``T_base_camera`` used when TF does not connect ``camera_frame`` (the
    ``camera_mount`` parameter; ``camera_frame`` '': always, whatever TF's mount). Feed
    :meth:`add_transform` and :meth:`add_odometry`, take the resolved samples from :meth:`ready`.
    ``history_s``: how much TF and odometry is kept (inf offline: a whole bag, read up front).
    """

    def __init__(
        self,
        map_frame: str = "map",
        camera_frame: str = "gamma_camera",
        mount: np.ndarray | None = None,
        tolerance_s: float = 0.5,
        max_wait_s: float = 1.0,
        history_s: float = 30.0,
    ) -> None:
        self.map_frame, self.camera_frame = map_frame, camera_frame
        self.mount = np.eye(4) if mount is None else np.asarray(mount, dtype=np.float64)
        self.tf = TransformBuffer(tolerance_s=tolerance_s, history_s=history_s)
        self.max_wait_s = float(max_wait_s)
        self.counters = PoseCounters()
        self._pending: deque[tuple[float, str, str]] = deque()  # (t, odom frame, base frame)
        self._odometry: dict[str, PoseBuffer] = {}  # base frame -> T_odom_base, odometry only
        self._last_t = -np.inf
        self._newest_input = -np.inf
        self._first_odometry = np.inf
        self._noted: set[str] = set()
        self.current_mount = self.mount  # T_base_camera of the last pose: TF's, else ``mount``

    def add_transform(self, parent: str, child: str, t: float, transform, static=False) -> bool:
        ok = self.tf.add(parent, child, t, transform, static)
        if ok and not static:
            self._newest_input = max(self._newest_input, float(t))
        return ok

    def add_odometry(self, frame: str, child: str, t: float, pose) -> None:
        """An odometry message: ``pose`` = ``T_frame_child`` at ``t``. It also counts as the TF
        edge ``frame -> child`` unless TF already gives ``child`` another parent."""
        frame = (frame or self.map_frame).lstrip("/")
        child = (child or "base_link").lstrip("/")
        buf = self._odometry.setdefault(child, PoseBuffer(max_gap_s=self.tf.tolerance_s))
        if not buf.add(float(t), pose):
            return
        if np.isfinite(self.tf.history_s):
            buf.trim_before(float(t) - self.tf.history_s)
        self._first_odometry = min(self._first_odometry, float(t))
        if not self.tf.add(frame, child, t, pose):
            self.tf.rejected -= 1  # the same sample from /tf already, or TF's own parent: fine
        self._newest_input = max(self._newest_input, float(t))
        if float(t) > self._last_t and (not self._pending or float(t) > self._pending[-1][0]):
            self._pending.append((float(t), frame, child))

    def _resolve(self, t: float, frame: str, child: str) -> np.ndarray | None:
        got = self._resolve_many(np.array([float(t)]), frame, child)
        if got is None or not got[1][0]:
            return None
        poses, _, mounts, source = got
        self._count(source, 1)
        self.current_mount = mounts[0]
        return poses[0]

    def _count(self, source: str, n: int) -> None:
        if source == "tf":
            self.counters.from_tf += n
        else:
            self.counters.from_odometry += n
        self.counters.source = source

    def _resolve_many(
        self, times: np.ndarray, frame: str, child: str
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, str] | None:
        """(T_map_camera (n, 4, 4), known (n,), T_base_camera used (n, 4, 4), 'tf' | 'odometry')
        at ``times`` for odometry in ``frame`` of ``child``; None: wait, TF may still come."""
        mount, known = self.tf.lookup(child, self.camera_frame, times)
        mounts = np.where(known[:, None, None], mount, self.mount)
        if self.tf.can_transform(self.map_frame, self.camera_frame):
            self._note(f"camera pose from TF: {self.map_frame} -> ... -> {self.camera_frame}")
            pose, ok = self.tf.lookup(self.map_frame, self.camera_frame, times)
            return pose, ok, mounts, "tf"
        if self.tf.can_transform(self.map_frame, child):
            self._note(f"TF has no {self.camera_frame}: camera pose = {child} x camera_mount")
            pose, ok = self.tf.lookup(self.map_frame, child, times)
            return pose @ self.mount, ok, mounts, "tf"
        if self._newest_input - self._first_odometry < self.max_wait_s:
            return None  # TF may not have been heard yet: wait before assuming there is none
        mount_name = "TF's mount" if known[0] else "camera_mount"
        self._note(
            f"TF does not connect {frame!r} to {self.map_frame!r}: odometry taken as in "
            f"{self.map_frame!r}, camera pose = {child} x {mount_name}"
        )
        pos, rot, _ = self._odometry[child].at(times)
        base = np.repeat(np.eye(4)[None], times.size, axis=0)
        base[:, :3, :3], base[:, :3, 3] = rot, pos
        return base @ mounts, np.ones(times.size, dtype=bool), mounts, "odometry"

    def resolve_all(self) -> list[tuple[float, np.ndarray]]:
        """Offline, once every input has been given: what :meth:`ready` returns, one sample at a
        time, worked out for all pending samples at once (one vectorised lookup per odometry
        frame); what cannot be resolved is dropped (no more input will come)."""
        pending, out = list(self._pending), []
        self._pending.clear()
        last = None
        for key in dict.fromkeys((frame, child) for _, frame, child in pending):
            times = np.array([t for t, *fc in pending if tuple(fc) == key])
            got = self._resolve_many(times, *key)
            if got is None:
                self.counters.dropped += times.size
                continue
            poses, ok, mounts, source = got
            self.counters.dropped += int((~ok).sum())
            self._count(source, int(ok.sum()))
            out += [(float(t), pose) for t, pose in zip(times[ok], poses[ok], strict=True)]
            if ok.any():
                k = int(np.flatnonzero(ok)[-1])
                if last is None or times[k] > last[0]:
                    last = (times[k], mounts[k])
        if last is not None:
            self.current_mount = last[1]
        out.sort(key=lambda sample: sample[0])
        if out:
            self._last_t = out[-1][0]
        return out

    def _note(self, line: str) -> None:
        if line not in self._noted:
            self._noted.add(line)
            self.counters.notes.append(line)

    def ready(self) -> list[tuple[float, np.ndarray]]:
        """Samples resolved since the last call, in time order."""
        out: list[tuple[float, np.ndarray]] = []
        while self._pending:
            t, frame, child = self._pending[0]
            pose = self._resolve(t, frame, child)
            if pose is None and self._newest_input - t <= self.max_wait_s + 1e-9:
                break  # a transform it needs may still come
            self._pending.popleft()
            if pose is None:
                self.counters.dropped += 1
                continue
            out.append((t, pose))
            self._last_t = t
        return out
