"""The source table ``/radiation_map/estimates`` (DESIGN.md s.4) <-> :class:`SourceEstimate`.

One point per source, most confident first, frame ``map``, little-endian, ``height=1``:

| field | type | meaning |
|---|---|---|
| ``x y z`` | FLOAT64 | position, m |
| ``cov_xx cov_xy cov_xz cov_yy cov_yz cov_zz`` | FLOAT64 | position covariance, m^2 |
| ``spread`` | FLOAT32 | the stop-rule figure, m |
| ``activity`` / ``activity_sigma`` | FLOAT32 | uCi, NaN when unknown |
| ``isotope`` | UINT8 | index into :data:`ISOTOPE_TABLE` (255: another window) |
| ``confidence`` | FLOAT32 | 0-1 |
| ``n_events`` | UINT32 | imaged events used |

The RViz views of the same table (``PoseArray`` ``/radiation_map/sources`` and the
``MarkerArray`` ``/radiation_map/markers``) are derived here too: nothing reads them back.
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point, Pose, PoseArray, Quaternion, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.mapping.export import isotope_colour
from msg_adapters.pointcloud import PointCloudError, array_to_pointcloud2, pointcloud2_to_array

# The isotope index of the table: fixed order, append only (README prints it).
ISOTOPE_TABLE: tuple[str, ...] = ("Cs-137", "Co-60", "Am-241", "Ba-133", "Na-22", "Ir-192")
OTHER_ISOTOPE = 255  # an energy window that is not one of the isotopes above

_COV = ("cov_xx", "cov_xy", "cov_xz", "cov_yy", "cov_yz", "cov_zz")
_COV_INDEX = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))

ESTIMATES_DTYPE = np.dtype(
    [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    + [(name, "<f8") for name in _COV]
    + [
        ("spread", "<f4"),
        ("activity", "<f4"),
        ("activity_sigma", "<f4"),
        ("isotope", "u1"),
        ("confidence", "<f4"),
        ("n_events", "<u4"),
    ]
)

def isotope_index(name: str) -> int:
    return ISOTOPE_TABLE.index(name) if name in ISOTOPE_TABLE else OTHER_ISOTOPE


def isotope_name(index: int) -> str:
    return ISOTOPE_TABLE[index] if index < len(ISOTOPE_TABLE) else ""


def estimates_to_array(estimates: list[SourceEstimate]) -> np.ndarray:
    out = np.zeros(len(estimates), ESTIMATES_DTYPE)
    for n, e in enumerate(estimates):
        out["x"][n], out["y"][n], out["z"][n] = e.position
        for name, (i, j) in zip(_COV, _COV_INDEX, strict=True):
            out[name][n] = e.covariance[i, j]
        out["spread"][n] = e.spread_m
        out["activity"][n] = e.activity_uci
        out["activity_sigma"][n] = e.activity_sigma_uci
        out["isotope"][n] = isotope_index(e.isotope)
        out["confidence"][n] = e.confidence
        out["n_events"][n] = max(0, int(e.n_events))
    return out


def array_to_estimates(points: np.ndarray) -> list[SourceEstimate]:
    missing = [n for n in ESTIMATES_DTYPE.names if n not in (points.dtype.names or ())]
    if missing:
        raise PointCloudError(f"not a source table: fields {', '.join(missing)} missing")
    out = []
    for p in points:
        cov = np.empty((3, 3))
        for name, (i, j) in zip(_COV, _COV_INDEX, strict=True):
            cov[i, j] = cov[j, i] = float(p[name])
        out.append(
            SourceEstimate(
                position=np.array([float(p["x"]), float(p["y"]), float(p["z"])]),
                spread_m=float(p["spread"]),
                isotope=isotope_name(int(p["isotope"])),
                covariance=cov,
                confidence=float(p["confidence"]),
                activity_uci=float(p["activity"]),
                activity_sigma_uci=float(p["activity_sigma"]),
                n_events=int(p["n_events"]),
            )
        )
    return out


def estimates_message(estimates: list[SourceEstimate], frame: str, stamp=None):
    """``sensor_msgs/PointCloud2`` of the source table."""
    return array_to_pointcloud2(estimates_to_array(estimates), frame_id=frame, stamp=stamp)


def estimates_from_message(msg) -> list[SourceEstimate]:
    """The source table of a ``/radiation_map/estimates`` message (raises PointCloudError)."""
    return array_to_estimates(np.asarray(pointcloud2_to_array(msg)).reshape(-1))


def _header(frame: str, stamp) -> Header:
    return Header(frame_id=frame, stamp=stamp) if stamp is not None else Header(frame_id=frame)


def poses_message(estimates: list[SourceEstimate], frame: str, stamp=None) -> PoseArray:
    """``/radiation_map/sources``: the positions for RViz."""
    msg = PoseArray(header=_header(frame, stamp))
    for e in estimates:
        x, y, z = (float(v) for v in e.position)
        msg.poses.append(
            Pose(position=Point(x=x, y=y, z=z), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
        )
    return msg


def _label(e: SourceEstimate) -> str:
    if np.isfinite(e.activity_uci):
        return (
            f"{e.isotope} {e.activity_uci:.1f}+/-{e.activity_sigma_uci:.1f} uCi "
            f"+/-{e.spread_m:.2f} m"
        )
    return f"{e.isotope} p={e.confidence:.2f} +/-{e.spread_m:.2f} m"


def markers_message(estimates: list[SourceEstimate], frame: str, stamp=None) -> MarkerArray:
    """``/radiation_map/markers``: a sphere of diameter 2 x spread and a label per source."""
    header = _header(frame, stamp)
    out = MarkerArray(markers=[Marker(header=header, action=Marker.DELETEALL, ns="", id=0)])
    for n, e in enumerate(estimates):
        r, g, b = isotope_colour(e.isotope)
        x, y, z = (float(v) for v in e.position)
        size = float(2.0 * e.spread_m) if np.isfinite(e.spread_m) else 1.0
        sphere = Marker(
            header=header,
            ns="sources",
            id=n,
            type=Marker.SPHERE,
            action=Marker.ADD,
            pose=Pose(position=Point(x=x, y=y, z=z), orientation=Quaternion(w=1.0)),
            scale=Vector3(x=size, y=size, z=size),
            color=ColorRGBA(r=float(r), g=float(g), b=float(b), a=0.6),
        )
        label = Marker(
            header=header,
            ns="labels",
            id=n,
            type=Marker.TEXT_VIEW_FACING,
            action=Marker.ADD,
            pose=Pose(
                position=Point(x=x, y=y, z=z + size / 2 + 0.15), orientation=Quaternion(w=1.0)
            ),
            scale=Vector3(x=0.0, y=0.0, z=0.15),
            color=ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0),
            text=_label(e),
        )
        out.markers += [sphere, label]
    return out
