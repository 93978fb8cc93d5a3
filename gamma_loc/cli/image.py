"""``gamma-loc image FILE [--isotope NAME | --window LO:HI] [--json] [--png F]``.

Offline MLEM sky image of a stationary camera's events: a Polaris recording (``.plm``,
``.plm.gz``) or a rosbag2 bag (directory or ``.mcap``) holding ``/gamma_camera/events``. Without
``--isotope``/``--window`` the isotope whose energy windows hold the most multi-interaction
events is imaged. ``--json`` prints one object (DESIGN.md section 6): ``events``, ``cones``,
``peaks`` [{azimuth_deg, elevation_deg, fraction}] strongest first, plus bookkeeping.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from gamma_loc.cli.errors import CliError, InputError

HELP = "offline MLEM image of a stationary recording or bag"
EVENTS_TOPIC = "/gamma_camera/events"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="recording (.plm, .plm.gz) or rosbag2 bag (dir or .mcap)")
    sel = parser.add_mutually_exclusive_group()
    sel.add_argument("--isotope", help="isotope to image (its lines' energy windows)")
    sel.add_argument("--window", metavar="LO:HI", help="energy window in keV, e.g. 640:680")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--png", metavar="F", help="draw the sky image with its peaks to F")
    parser.add_argument("--resolution", default="2.0", help="sky grid step, deg (default 2)")
    parser.add_argument("--iterations", default="30", help="MLEM iterations (default 30)")
    parser.add_argument("--topic", default=EVENTS_TOPIC, help="events topic in a bag")
    parser.add_argument(
        "--scenario",
        help="scenario YAML or bundled name: draw each source's true direction (default: "
        "scenario.yaml beside a bag, as demo writes it); needs the pose: /odom or --pose",
    )
    parser.add_argument(
        "--pose", help="camera pose in the scenario's map for a recording: x,y,z[,roll,pitch,yaw]"
    )
    parser.add_argument("--odom-topic", default="/odom", help="odometry topic in a bag")


def _number(text: str, option: str, lo: float, hi: float, integer: bool = False) -> float:
    try:
        x = int(text) if integer else float(text)
    except ValueError:
        kind = "an integer" if integer else "a number"
        raise CliError(f"{option}: expected {kind}, got {text!r}") from None
    if not (math.isfinite(x) and lo <= x <= hi):
        raise CliError(f"{option}: must be in [{lo:g}, {hi:g}], got {text!r}")
    return x


def load_events(path: Path, topic: str = EVENTS_TOPIC) -> tuple[np.ndarray, dict]:
    """Hits of a recording or bag and a dict describing the source (decoder counters etc.)."""
    if not path.exists():
        raise InputError(path, "no such file or directory")
    name = path.name
    if path.is_file() and (name.endswith(".plm") or name.endswith(".plm.gz")):
        from gamma_loc.polaris.recording import load_hits

        hits, stats = load_hits(path)
        return hits, {"format": "plm", **{f"decoder.{k}": v for k, v in stats.as_dict().items()}}
    if path.is_dir() or name.endswith(".mcap"):
        return _bag_events(path, topic)
    raise InputError(path, "expected a .plm, .plm.gz recording or a rosbag2 bag (.mcap or dir)")


def _bag_events(path: Path, topic: str) -> tuple[np.ndarray, dict]:
    from gamma_loc.listmode import concat
    from msg_adapters.bag import BagError, bag_topics, read_messages
    from msg_adapters.events import pointcloud2_to_hits

    try:
        topics = {t.name: t for t in bag_topics(path)}
        if topic not in topics:
            have = ", ".join(sorted(topics)) or "none"
            raise InputError(path, f"no {topic} topic in the bag (topics: {have})")
        parts, malformed, offset = [], 0, 0
        for _, msg, _ in read_messages(path, [topic]):
            try:
                hits = pointcloud2_to_hits(msg)
            except (ValueError, TypeError):
                malformed += 1
                continue
            # ids wrap on the wire and restart with the driver: keep events apart
            from gamma_loc.listmode import event_slices

            starts, counts = event_slices(hits)
            hits["event"] = offset + np.repeat(np.arange(starts.size), counts)
            offset += int(starts.size)
            parts.append(hits)
    except BagError as err:
        raise InputError(path, str(err).removeprefix(f"{path}: ")) from None
    return concat(parts), {"format": "bag", "topic": topic, "malformed_messages": malformed}


def _auto_isotope(hits: np.ndarray, config) -> str:
    """The known isotope whose windows hold the most events with >= 2 interactions."""
    from gamma_loc.imaging.selection import valid_events, window_for_isotope
    from gamma_loc.listmode import event_slices
    from gamma_loc.physics.isotopes import ISOTOPES

    starts, counts = event_slices(hits)
    if starts.size == 0:
        return "Cs-137"
    ok, _ = valid_events(hits, config)
    e = np.add.reduceat(hits["energy"], starts)
    multi = ok & (counts >= 2)
    best, best_n = "Cs-137", -1
    for name in ISOTOPES:
        n = int(np.count_nonzero(multi & window_for_isotope(name, config).contains(e)))
        if n > best_n:
            best, best_n = name, n
    return best


MOVING_M = 0.05  # more than this of camera travel is no stationary dwell
MOVING_DEG = 2.0


def bag_poses(path: Path, topic: str) -> np.ndarray | None:
    """(n, 4, 4) base_link poses of the bag's odometry, None without any."""
    from msg_adapters.bag import BagError, bag_topics, read_messages
    from msg_adapters.transforms import odometry_to_matrix

    if not (path.is_dir() or path.name.endswith(".mcap")):
        return None
    try:
        if topic not in {t.name for t in bag_topics(path)}:
            return None
        poses = [odometry_to_matrix(msg) for _, msg, _ in read_messages(path, [topic])]
    except BagError as err:
        raise InputError(path, str(err).removeprefix(f"{path}: ")) from None
    return np.array(poses) if poses else None


def motion(poses: np.ndarray) -> tuple[float, float]:
    """Largest distance (m) and rotation (deg) of any pose from the first."""
    travel = float(np.linalg.norm(poses[:, :3, 3] - poses[0, :3, 3], axis=1).max())
    rel = np.einsum("ji,njk->nik", poses[0, :3, :3], poses[:, :3, :3])
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return travel, float(np.degrees(np.arccos(cos)).max())


def truth_directions(args, path: Path, poses: np.ndarray | None) -> list[tuple[str, float, float]]:
    """(isotope, azimuth deg, elevation deg) of each scenario source in the camera frame."""
    from gamma_loc.geometry import pose_from_xyz_rpy
    from gamma_loc.sim.scenario import find_scenario, load_scenario

    name = args.scenario
    beside = (path if path.is_dir() else path.resolve().parent) / "scenario.yaml"
    if name is None and beside.is_file():
        name = beside
    if name is None:
        return []
    try:
        scenario = load_scenario(find_scenario(name))
    except ValueError as err:
        raise CliError(str(err)) from None
    mount = np.asarray(scenario.camera_mount, dtype=float)
    mount = mount if mount.shape == (4, 4) else pose_from_xyz_rpy(mount.ravel())
    if args.pose:
        values = [float(v) for v in args.pose.split(",")]
        if len(values) not in (3, 6):
            raise CliError(f"--pose: expected x,y,z[,roll,pitch,yaw], got {args.pose!r}")
        camera = pose_from_xyz_rpy(values[:3] + (values[3:] or [0.0, 0.0, 0.0]))
    elif poses is not None:
        camera = poses[0] @ mount
    else:
        raise CliError("--scenario: the camera pose is unknown (no odometry): give --pose")
    out = []
    for src in scenario.sources:
        d = camera[:3, :3].T @ (np.asarray(src.position, dtype=float) - camera[:3, 3])
        d /= np.linalg.norm(d)
        out.append(
            (
                getattr(src.isotope, "name", str(src.isotope)),
                math.degrees(math.atan2(d[1], d[0])),
                math.degrees(math.asin(d[2])),
            )
        )
    return out


def _label_offset(azimuth: float, elevation: float) -> tuple[tuple[int, int], str, str]:
    """Put a label on the side of its marker that faces the middle: never off the plot."""
    dx, ha = (-9, "right") if azimuth > 90 else (9, "left")
    dy, va = (-9, "top") if elevation > 60 else (9, "bottom")
    return (dx, dy), ha, va


def _truth_label_offset(azimuth: float, elevation: float) -> tuple[tuple[int, int], str, str]:
    """A truth label sits below its marker, a peak label above (a peak on the truth must not
    hide it), except near the top and bottom edges, where both face the middle."""
    (dx, dy), ha, va = _label_offset(azimuth, elevation)
    if abs(elevation) <= 60:
        dy, va = -dy, ("top" if va == "bottom" else "bottom")
    return (dx, dy), ha, va


def draw_png(result, path: Path, title: str, truths=()) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dens = result.density.astype(float)
    fig, ax = plt.subplots(figsize=(9, 4.8), dpi=110)
    im = ax.imshow(
        dens / dens.max() if dens.max() > 0 else dens,
        extent=(-180, 180, -90, 90),
        origin="upper",
        cmap="inferno",
        aspect="equal",
    )
    for k, p in enumerate(result.peaks):
        ax.plot(p.azimuth_deg, p.elevation_deg, "o", mfc="none", mec="cyan", ms=14, mew=1.5)
        offset, ha, va = _label_offset(p.azimuth_deg, p.elevation_deg)
        ax.annotate(
            f"{k + 1}: {p.fraction:.0%}",
            (p.azimuth_deg, p.elevation_deg),
            xytext=offset, textcoords="offset points", ha=ha, va=va, color="cyan",
        )  # fmt: skip
    for iso, az, el in truths:
        ax.plot(az, el, "x", color="lime", ms=12, mew=2.5)
        offset, ha, va = _truth_label_offset(az, el)
        ax.annotate(f"{iso} truth", (az, el), xytext=offset, textcoords="offset points",
                    ha=ha, va=va, color="lime")  # fmt: skip
    ax.set_xlabel("azimuth (deg, camera frame)")
    ax.set_ylabel("elevation (deg)")
    ax.set_xticks(range(-180, 181, 45))
    ax.set_yticks(range(-90, 91, 30))
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label="MLEM intensity per sr (relative)", shrink=0.8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from gamma_loc.imaging.config import ImagingConfig
    from gamma_loc.imaging.pipeline import image_dwell, resolve_window

    resolution = _number(args.resolution, "--resolution", 0.5, 10.0)
    iterations = int(_number(args.iterations, "--iterations", 1, 1000, integer=True))
    config = ImagingConfig(resolution_deg=resolution, iterations=iterations)
    png = Path(args.png) if args.png else None
    if png is not None and not png.parent.exists():
        raise CliError(f"--png: {args.png}: directory {png.parent} does not exist")
    path = Path(args.file)
    window = None
    if args.window:
        try:
            window = resolve_window(args.window, config) if ":" in args.window else None
        except ValueError as err:
            raise CliError(f"--window: {err}") from None
        if window is None:
            raise CliError(f"--window: {args.window!r}: expected LO:HI in keV")
    elif args.isotope:
        try:
            window = resolve_window(args.isotope, config)
        except KeyError as err:
            raise CliError(f"--isotope: {err.args[0]}") from None
    hits, source = load_events(path, args.topic)
    if window is None:
        window = resolve_window(_auto_isotope(hits, config), config)
    print(f"{path}: {hits.size} hits; imaging {window.label} ...", file=sys.stderr)
    result = image_dwell(hits, window, None, config)
    result.peaks = sorted(result.peaks, key=lambda p: -p.fraction)  # strongest first
    out = result.summary()
    out["file"] = str(path)
    out["source"] = source
    poses = bag_poses(path, args.odom_topic)
    if poses is not None:
        travel, turn = motion(poses)
        out["motion"] = {"travel_m": travel, "rotation_deg": turn}
        if travel > MOVING_M or turn > MOVING_DEG:
            print(
                f"gamma-loc image: warning: {path}: the camera moved {travel:.2f} m / "
                f"{turn:.1f} deg during the recording; this image treats it as one stationary "
                "dwell (gamma-loc map images each dwell at its pose)",
                file=sys.stderr,
            )
    truths = truth_directions(args, path, poses)
    if truths:
        out["truth"] = [{"isotope": i, "azimuth_deg": a, "elevation_deg": e} for i, a, e in truths]
    if png is not None:
        draw_png(result, png, f"{path.name}: {window.label}, {result.cones} cones", truths)
        out["png"] = str(png)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(
            f"{path.name}: {result.events} events, {result.counts} in {window.label} window, "
            f"{result.cones} cones imaged"
        )
        for k, p in enumerate(result.peaks):
            print(
                f"  peak {k + 1}: azimuth {p.azimuth_deg:7.2f} deg, elevation "
                f"{p.elevation_deg:6.2f} deg, {p.fraction:.1%} of the image"
            )
        if not result.peaks:
            print("  no peak (no imageable events)")
        if result.dropped:
            dropped = ", ".join(f"{k} {v}" for k, v in sorted(result.dropped.items()))
            print(f"  left out: {dropped}")
    return 0
