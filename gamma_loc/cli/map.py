"""``gamma-loc map BAG [--json] [--out DIR]``: offline passive mapping of a recorded bag.

Reads ``/gamma_camera/events`` (PointCloud2, DESIGN.md s.4), ``/odom``, ``/tf`` and ``/tf_static``
from a rosbag2 / MCAP bag, poses the camera in ``map`` at each odometry stamp from TF as the nodes
do (``msg_adapters.tf.bag_camera_poses``; without TF, the odometry taken as in ``map`` x the
mount), finds the dwells from those poses (``gamma_loc.imaging.dwells``: the robot stood still),
images each dwell per isotope (``gamma_loc.imaging.pipeline``), updates one Algorithm 1 map per
isotope, and writes into DIR: ``map.npz`` (the radiation_mapper snapshot format), ``map.ply``
(voxels coloured by probability) and ``map.png`` (top and side views, sources, trajectory).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from gamma_loc.cli.errors import CliError, InputError

HELP = "offline passive mapping of a bag with events, odometry and TF"


def _floats(n: int, what: str):
    def parse(text: str) -> list[float]:
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            values = []
        if len(values) != n or not all(np.isfinite(values)):
            raise argparse.ArgumentTypeError(
                f"{what} {text!r}: expected {n} comma-separated numbers"
            )
        return values

    return parse


def _in_range(lo: float, hi: float):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = float("nan")
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a number in [{lo:g}, {hi:g}]")
        return v

    return parse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gamma_loc.mapping.occupancy.algorithm1 import ALPHA_MODES, DEFAULT_ALPHA_MODE

    parser.add_argument("bag", help="rosbag2 directory or .mcap file")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--out", default="map_out", help="output directory (default: map_out)")
    parser.add_argument(
        "--isotopes",
        default=None,
        help="comma-separated isotopes or LO:HI keV windows to map, or 'auto': the isotopes whose "
        "lines stand out of the dwells' spectrum (default: the bag's config, else auto)",
    )
    parser.add_argument(
        "--bounds",
        type=_floats(6, "--bounds"),
        help="map box xmin,ymin,zmin,xmax,ymax,zmax in metres (default: the bag's config, else "
        "the dwells +/- --margin)",
    )
    parser.add_argument("--margin", type=_in_range(0.1, 50.0), default=3.0,
                        help="metres around the dwells for the default box (3)")  # fmt: skip
    parser.add_argument("--voxel", type=_in_range(0.01, 2.0), default=None,
                        help="voxel edge in metres (the bag's config, else 0.10)")  # fmt: skip
    parser.add_argument(
        "--camera-mount",
        type=_floats(6, "--camera-mount"),
        default=None,
        help="base_link -> gamma_camera as x,y,z,roll,pitch,yaw (default: the bag's /tf_static "
        "or config, else identity)",
    )
    parser.add_argument("--events-topic", default="/gamma_camera/events")
    parser.add_argument("--odom-topic", default="/odom")
    parser.add_argument(
        "--map-frame",
        default=None,
        help="frame the map is in: camera poses from the bag's TF map -> ... -> --camera-frame, "
        "else the odometry taken as in it (default: the bag's config, else map)",
    )
    parser.add_argument("--camera-frame", default="gamma_camera",
                        help="the camera's TF frame (gamma_camera)")  # fmt: skip
    parser.add_argument("--settle", type=_in_range(0.0, 600.0), default=1.0,
                        help="seconds still before a dwell starts (1)")  # fmt: skip
    parser.add_argument("--min-dwell", type=_in_range(0.0, 3600.0), default=5.0,
                        help="shorter stops are not dwells (5 s)")  # fmt: skip
    parser.add_argument("--max-dwell", type=_in_range(1.0, 86400.0), default=600.0,
                        help="longer stops are split into dwells this long (600 s)")  # fmt: skip
    parser.add_argument("--alpha-mode", choices=ALPHA_MODES, default=DEFAULT_ALPHA_MODE)
    parser.add_argument("--occupancy-threshold", type=_in_range(0.001, 1.0), default=0.5)
    parser.add_argument("--source-threshold", type=_in_range(0.001, 1.0), default=0.5)
    parser.add_argument("--source-relative", type=_in_range(0.0, 1.0), default=0.7)
    parser.add_argument("--ply-threshold", type=_in_range(0.0, 1.0), default=0.5,
                        help="voxels written to map.ply have m_p >= this (0.5)")  # fmt: skip
    parser.add_argument(
        "--scenario",
        help="scenario YAML or bundled name: truth drawn in map.png and its bounds as the box "
        "(default: scenario.yaml beside the bag, as demo writes it, if there is one)",
    )
    parser.add_argument("--floor", type=float, default=0.0,
                        help="the default box starts at this z (m; default 0)")  # fmt: skip


def _scenario_truth(args) -> tuple[list[tuple[str, np.ndarray]], np.ndarray | None]:
    """(isotope, position) truths and the (2, 3) bounds of the run's scenario, if known."""
    from gamma_loc.sim.scenario import find_scenario, load_scenario

    name = args.scenario
    if name is None:
        beside = Path(args.bag).resolve().parent / "scenario.yaml"
        if Path(args.bag).is_dir():
            beside = Path(args.bag) / "scenario.yaml"
        if not beside.is_file():
            return [], None
        name = beside
    try:
        scenario = load_scenario(find_scenario(name))
    except ValueError as err:  # ScenarioError names file and key
        raise CliError(str(err)) from None
    truths = [
        (getattr(s.isotope, "name", str(s.isotope)), np.asarray(s.position, dtype=float))
        for s in scenario.sources
    ]
    return truths, np.asarray(scenario.bounds, dtype=float).reshape(2, 3)


def _box(args, positions: np.ndarray, scenario_bounds) -> tuple[np.ndarray, np.ndarray]:
    """The map box: --bounds, else the scenario's, else the dwells' box +/- margin above the
    floor (a box reaching metres below the floor maps, and draws, nothing real)."""
    from gamma_loc.mapping.occupancy.offline import auto_bounds

    if args.bounds is not None:
        return np.array(args.bounds[:3]), np.array(args.bounds[3:])
    if scenario_bounds is not None:
        return scenario_bounds[0], scenario_bounds[1]
    lo, hi = auto_bounds(positions, args.margin, args.voxel)
    if positions[:, 2].min() >= args.floor:
        lo[2] = max(lo[2], args.floor)
    return lo, hi


def _check_topics(bag: Path, args) -> None:
    from msg_adapters.bag import BagError, bag_topics

    try:
        topics = {t.name: t for t in bag_topics(bag)}
    except BagError as err:
        raise InputError(bag, str(err).removeprefix(f"{bag}: ")) from err
    want = {
        args.events_topic: "sensor_msgs/msg/PointCloud2",
        args.odom_topic: "nav_msgs/msg/Odometry",
    }
    for name, type_name in want.items():
        if name not in topics:
            raise InputError(bag, f"has no {name} topic (topics: {', '.join(sorted(topics))})")
        if topics[name].type_name != type_name:
            raise InputError(bag, f"{name} is {topics[name].type_name}, expected {type_name}")


def _camera_poses(bag: Path, args):
    """The camera poses from the bag's TF and odometry (msg_adapters.tf.BagPoses) and the lines
    that say how they were made, for stderr."""
    from gamma_loc.geometry import pose_from_xyz_rpy
    from msg_adapters.tf import bag_camera_poses

    mount = pose_from_xyz_rpy(args.camera_mount)
    camera_frame = "" if args.mount_given else args.camera_frame  # the flag beats TF's mount
    found = bag_camera_poses(bag, args.odom_topic, mount, args.map_frame, camera_frame)
    c = found.made_by.counters
    if not found.tf_topics:  # an /odom-in-map bag (as before TF): no TF lines to explain
        return found, [f"{bag}: no /tf or /tf_static: camera poses = {args.odom_topic} (taken as "
                       f"in {args.map_frame}) x camera_mount"]  # fmt: skip
    lines = [f"{bag}: {line}" for line in c.notes]
    lines.append(f"{bag}: camera poses in {args.map_frame}: {c.from_tf} through TF, "
                 f"{c.from_odometry} from {args.odom_topic} alone, {c.dropped} dropped")
    return found, lines


def _read_bag(args) -> tuple[list, np.ndarray, dict, list[str]]:
    """Dwells, the camera trajectory in the map frame (n, 3), bookkeeping and the lines that say
    how the camera was posed, from the bag: the poses first (all of TF, then the odometry), then
    the events, each message handed to the dwell tracker in the order it was logged."""
    from gamma_loc.geometry import invert_pose
    from gamma_loc.imaging.dwells import DwellConfig, DwellTracker
    from msg_adapters.bag import BagError, read_messages
    from msg_adapters.events import pointcloud2_to_hits

    bag = Path(args.bag)
    _check_topics(bag, args)
    try:
        found, lines = _camera_poses(bag, args)
    except BagError as err:
        raise InputError(bag, str(err).removeprefix(f"{bag}: ")) from err
    mount = found.made_by.current_mount
    unmount = invert_pose(mount)
    tracker = DwellTracker(
        DwellConfig(
            settle_time=args.settle,
            max_dwell=args.max_dwell,
            min_cones=10_000_000,  # offline: one dwell per stop (split only by --max-dwell)
            min_duration=args.min_dwell,
        ),
        camera_mount=mount,
    )
    dwells, trajectory, odometry, k = [], [], found.odometry, 0

    def odometry_until(t_log: float) -> None:  # the odometry logged up to t_log, in order
        nonlocal dwells, k
        while k < len(odometry) and odometry[k][0] <= t_log:
            t = odometry[k][1]
            k += 1
            camera = found.poses.get(t)
            if camera is not None:  # None: no transform covered it (counted: dropped)
                trajectory.append(camera[:3, 3].copy())
                dwells += tracker.add_odometry(t, camera @ unmount)

    # malformed: unreadable odometry, transforms and event clouds, each skipped
    stats = {"events_messages": 0, "odom_messages": len(odometry),
             "malformed_messages": found.bad_messages}  # fmt: skip
    try:
        for _, msg, t_ns in read_messages(bag, [args.events_topic]):
            odometry_until(t_ns)
            stats["events_messages"] += 1
            try:
                hits = pointcloud2_to_hits(msg)
            except ValueError:
                stats["malformed_messages"] += 1
                continue
            dwells += tracker.add_events(hits)
    except BagError as err:
        raise InputError(bag, str(err).removeprefix(f"{bag}: ")) from err
    odometry_until(np.inf)
    dwells += tracker.flush()
    c = found.made_by.counters
    stats.update(poses_from_tf=c.from_tf, poses_from_odometry=c.from_odometry,
                 poses_dropped=c.dropped)  # fmt: skip
    stats["unused_events"] = int(tracker.unused_events)
    stats["short_stops"] = int(tracker.discarded)
    return dwells, np.array(trajectory).reshape(-1, 3), stats, lines


MAP_DEFAULTS = {
    "camera_mount": "identity",
    "bounds": "the dwells +/- --margin",
    "voxel_size": "0.10 m",
    "isotopes": "auto",
}


def _apply_bag_config(args) -> list[str]:
    """Options not given on the command line come from the bag's config, else the defaults;
    returns the lines that say which (msg_adapters.bag_config), for stderr once the bag has
    been read: a bad bag's error stays one line."""
    from msg_adapters.bag import BagError
    from msg_adapters.bag_config import describe, read_bag_config

    try:
        cfg, problems = read_bag_config(args.bag)
    except BagError as err:
        raise InputError(Path(args.bag), str(err).removeprefix(f"{args.bag}: ")) from err
    given = {
        "camera_mount": args.camera_mount is not None,
        "bounds": args.bounds is not None,
        "voxel_size": args.voxel is not None,
        "isotopes": args.isotopes is not None,
    }
    args.mount_given = given["camera_mount"]
    if args.map_frame is None:
        args.map_frame = cfg.values.get("map_frame") or "map"
    for key in [k for k, g in given.items() if g]:
        cfg.values.pop(key, None)
        cfg.origin.pop(key, None)
    lines = describe(cfg, MAP_DEFAULTS, skip=[k for k, g in given.items() if g])
    if args.camera_mount is None:
        args.camera_mount = cfg.get("camera_mount")
    if args.bounds is None:
        args.bounds = cfg.get("bounds")
    if args.voxel is None:
        args.voxel = cfg.get("voxel_size") or 0.10
    if args.isotopes is None:
        iso = cfg.get("isotopes")
        args.isotopes = ",".join(iso) if iso else "auto"
    return [f"{args.bag}: {line}" for line in problems + lines]


def _named_isotopes(spec: str) -> list[str] | None:
    """The isotopes / windows of ``--isotopes`` (None for 'auto'), checked before any work."""
    from gamma_loc.imaging.config import ImagingConfig
    from gamma_loc.imaging.pipeline import resolve_window

    if spec.strip().lower() == "auto":
        return None
    names = [s.strip() for s in spec.split(",") if s.strip()]
    if not names:
        raise CliError("--isotopes: no isotope given")
    config = ImagingConfig()
    for n in names:
        try:
            resolve_window(n, config)
        except (KeyError, ValueError) as err:
            raise CliError(f"--isotopes: {n!r}: {str(err).strip(chr(34))}") from err
    return names


def _auto_isotopes(dwells) -> list[str]:
    from gamma_loc.listmode import concat
    from gamma_loc.mapping.occupancy.offline import present_isotopes

    found = present_isotopes(concat([d.hits for d in dwells]))
    for f in found:
        print(
            f"isotope {f.isotope}: {f.in_window} events in window, {f.net:.0f} net, "
            f"{f.significance:.1f} sigma",
            file=sys.stderr,
        )
    return [f.isotope for f in found]


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from gamma_loc.mapping.export import write_ply, write_png
    from gamma_loc.mapping.factory import make_mapper
    from gamma_loc.mapping.occupancy.core import OccupancySettings
    from gamma_loc.mapping.occupancy.offline import map_dwells
    from gamma_loc.mapping.protocol import SourceSelection

    config_lines = _apply_bag_config(args)
    named = _named_isotopes(args.isotopes)
    dwells, trajectory, stats, pose_lines = _read_bag(args)
    for line in config_lines + pose_lines:  # the bag is readable: say what it was read with
        print(line, file=sys.stderr)
    bag = Path(args.bag)
    if not dwells:
        raise InputError(bag, f"no dwell found: {args.odom_topic} never stood still long enough")
    isotopes = named if named is not None else _auto_isotopes(dwells)
    positions = np.array([d.camera_pose[:3, 3] for d in dwells])
    truths, scenario_bounds = _scenario_truth(args)
    lo, hi = _box(args, positions, scenario_bounds)
    selection = SourceSelection(threshold=args.source_threshold, relative=args.source_relative)
    settings = OccupancySettings(
        bounds=(*map(float, lo), *map(float, hi)),
        voxel=args.voxel,
        occupancy_threshold=args.occupancy_threshold,
        alpha_mode=args.alpha_mode,
        sources=selection,
    )
    try:
        core = make_mapper("occupancy", settings)
    except ValueError as err:
        raise CliError(f"map grid: {err}") from err
    rmap = core.rmap
    print(
        f"{bag}: {len(dwells)} dwell(s), isotopes {', '.join(isotopes) or 'none'}, "
        f"grid {rmap.shape} at {rmap.voxel:g} m",
        file=sys.stderr,
    )
    with tqdm(total=len(dwells) * len(isotopes), desc="imaging", unit="image",
              file=sys.stderr, disable=None) as bar:  # fmt: skip
        summaries = map_dwells(core, dwells, isotopes, on_image=bar.update)
    sources = core.estimates()
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        npz = core.save(
            out / "map.npz",
            extra={"bag": str(bag), "dwells": [s.as_dict() for s in summaries]},
        )
        n_ply = write_ply(rmap, out / "map.ply", args.ply_threshold)
        write_png(
            rmap,
            out / "map.png",
            sources,
            trajectory=trajectory,
            dwell_positions=positions,
            truth=truths or None,
            limits=(lo, hi),
            title=f"{bag.name}: {len(dwells)} dwells",
        )
    except OSError as err:
        raise CliError(f"{out}: cannot write outputs ({err})", code=1) from err
    summary = {
        "dwells": len(dwells),
        "sources": [s.as_dict() for s in sources],
        "isotopes": isotopes,
        "bounds": rmap.bounds.tolist(),
        "voxel": rmap.voxel,
        "grid": list(rmap.shape),
        "dwell_list": [s.as_dict() for s in summaries],
        "files": {"npz": str(npz), "ply": str(out / "map.ply"), "png": str(out / "map.png")},
        "ply_voxels": n_ply,
        "truth": [{"isotope": i, "position": p.tolist()} for i, p in truths],
        **stats,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{len(dwells)} dwells, {len(sources)} source(s); outputs in {out}")
        for s in sources:
            print(
                f"  {s.isotope:<8} x {s.position[0]:7.3f}  y {s.position[1]:7.3f}  "
                f"z {s.position[2]:7.3f} m  spread {s.spread_m:.3f} m  "
                f"confidence {s.confidence:.2f}"
            )
    return 0
