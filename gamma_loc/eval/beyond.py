"""Beyond the paper, measured against our paper-faithful pipeline on the same simulated data.

Table I scenarios (``config/scenarios/table1_*.yaml``), one trial = one simulated mission of a
test, twice:

- **stop and dwell** (the paper): the robot stops at every waypoint for ``dwell_s`` and drives
  between them at the scenario's speed. The very same hits feed (a) the paper-faithful pipeline,
  sky MLEM per dwell -> Algorithm 1 occupancy map -> sources (:class:`MappingSensor`, exactly as
  ``gamma-loc eval passive``), (b) the joint 3D list-mode MLEM (``mlem3d``) and its peaks, and
  (c) the APSL point-source fit seeded with those peaks (positions, activities, covariances).
- **free-moving**: the robot patrols the same waypoints back and forth without stopping, at the
  same speed, for ``free_fraction`` of the stop-and-dwell mission's total time, the camera
  recording all along; every event is posed from 20 Hz odometry interpolated at its time.
  (b) and (c) run on that data, and (a) on motion-compensated pseudo-dwells of ``slice_s``
  (:mod:`gamma_loc.imaging.moving`: the paper's pipeline fed by a moving camera).

Errors per true source are the distance to the matched estimate (:mod:`gamma_loc.eval.matching`:
per isotope, the k most confident estimates, Hungarian). A source counts as *seen from* a dwell
when the dwell's expected imaged cones from it (true activity, calibrated response, the world's
attenuation) reach ``view_min_cones``; the activity criterion applies to sources seen from >= 3.

Seeds: test ``name``, trial ``i``: stop-and-dwell camera ``SeedSequence([seed, crc32(name), i,
100])``, free-moving camera ``[..., 101]`` (independent of ``gamma-loc eval passive``'s seeds).
"""

from __future__ import annotations

import math
import time
import zlib
from dataclasses import dataclass, field

import numpy as np

from gamma_loc.calibration import calibrate_response
from gamma_loc.estimation.apsl import FitConfig, FittedSource, fit_sources
from gamma_loc.eval.campaign import seed_sequence
from gamma_loc.eval.matching import match_isotope, mean_error
from gamma_loc.eval.scenarios import PassiveTest, load_passive_test
from gamma_loc.eval.sensor import ExtractionSettings, MappingSensor, cropped_sources
from gamma_loc.geometry.poses import PoseBuffer
from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.moving import pseudo_dwells
from gamma_loc.listmode import concat
from gamma_loc.mapping.mlem3d.mlem import Mlem3dConfig
from gamma_loc.mapping.mlem3d.offline import analyze, data_from_dwells, data_from_stream
from gamma_loc.mapping.occupancy.radiation_map import RadiationMap
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.paths import MotionPlan
from gamma_loc.system_model.response import load_response
from gamma_loc.system_model.settings import ModelSettings

DEFAULT_TESTS = ("table1_1sm", "table1_2sm", "table1_3sm", "table1_4lg")
METHODS = (
    "occupancy",
    "mlem3d",
    "fit",
    "fit_scene",
    "occupancy_free",
    "mlem3d_free",
    "fit_free",
    "fit_scene_free",
)


@dataclass(frozen=True)
class BeyondSettings:
    seed: int = 0
    voxel_m: float = 0.10  # the occupancy map (the paper)
    imaging: ImagingConfig = field(default_factory=ImagingConfig)
    extraction: ExtractionSettings = field(default_factory=ExtractionSettings)
    model: ModelSettings = field(default_factory=ModelSettings)
    mlem3d: Mlem3dConfig = field(default_factory=Mlem3dConfig)
    fit: FitConfig = field(default_factory=FitConfig)
    free_fraction: float = 0.6  # free-moving mission time / stop-and-dwell mission time
    odometry_hz: float = 20.0
    view_min_cones: float = 20.0
    chunk_s: float = 30.0  # free-moving simulation slices (bounds memory)
    slice_s: float = 10.0  # free-moving pseudo-dwells for the occupancy map

    def __post_init__(self) -> None:
        if not 0.05 <= self.free_fraction <= 5.0:
            raise ValueError(f"free_fraction must be in [0.05, 5], got {self.free_fraction}")


@dataclass(frozen=True)
class Table1Task:
    file: str
    trial: int
    settings: BeyondSettings


def _key(name: str) -> int:
    return zlib.crc32(name.encode())


def expected_cones(
    test: PassiveTest, src_index: int, pose: np.ndarray, duration: float, settings: BeyondSettings
) -> float:
    """Expected imaged cones from true source ``src_index`` at a camera pose over ``duration``."""
    src = test.sources[src_index]
    resp = load_response(src.isotope, settings.imaging, settings.model)
    d = src.position - pose[:3, 3]
    r = float(np.linalg.norm(d))
    w = pose[:3, :3].T @ (d / r)
    world_src = test.world.sources[src_index]
    e, rates = world_src.emission()
    lines = len(world_src.isotope.lines)
    trans = test.world.transmission(world_src.position, pose[:3, 3], e[:lines])
    air = np.exp(-resp.mu_air_per_m * r)
    # the response model has air in it; the world's transmission has air and obstacles
    t_eff = float((rates[:lines] * trans).sum() / rates[:lines].sum()) / air
    return float(src.activity_bq * resp.rate_per_bq(r, w) * t_eff * duration)


def _estimates(method_sources, isotope: str) -> np.ndarray:
    return np.array([s.position for s in method_sources]).reshape(-1, 3)


def _score(test: PassiveTest, per_iso: dict[str, list], extra: dict | None = None) -> list[dict]:
    """Per true source: the matched estimate's error (m), and the estimate."""
    out: list[dict] = [{} for _ in test.sources]
    for iso in test.isotopes:
        idx = [i for i, s in enumerate(test.sources) if s.isotope == iso]
        truth = np.array([test.sources[i].position for i in idx])
        est = per_iso.get(iso, [])
        for m in match_isotope(truth, _estimates(est, iso)):
            i = idx[m.truth_index]
            e = None if m.estimate_index is None else est[m.estimate_index]
            row = {
                "error_m": m.error_m,
                "estimate": None if e is None else [float(v) for v in e.position],
            }
            # activities where the method estimates them (map peaks, fits; the occupancy
            # table's rows carry NaN), their sigmas where it is a fit
            activity = float(getattr(e, "activity_uci", math.nan))
            if math.isfinite(activity):
                row["activity_uCi"] = activity
            if isinstance(e, FittedSource):
                row["activity_sigma_uCi"] = float(e.activity_sigma_uci)
                row["position_sigma_m"] = float(e.position_sigma_m)
            out[i] = row
    return out


def _scene_fit(data, test: PassiveTest, iso: str, plain, s: BeyondSettings):
    """The fit with the scene's boxes in the model (the same as the plain fit without boxes)."""
    if not test.world.obstacles:
        return plain.fit
    seeds = np.array([p.position for p in plain.peaks]).reshape(-1, 3)
    t0 = time.process_time()
    out = fit_sources(data.with_scene(test.world.obstacles), test.bounds, s.fit, seeds, iso)
    plain.seconds["fit_scene"] = time.process_time() - t0
    return out


def _simulate_free(test: PassiveTest, plan: MotionPlan, rng, chunk_s: float) -> np.ndarray:
    cam = CameraSimulator(test.world, rng)
    parts = []
    t = plan.t0
    while t < plan.t_end - 1e-9:
        dt = min(chunk_s, plan.t_end - t)
        hits, _ = cam.simulate(plan.camera_pose, dt, t)
        parts.append(hits)
        t += dt
    return concat(parts)


def _speed(file: str) -> float:
    from gamma_loc.sim.scenario import load_scenario

    scen = load_scenario(file)
    return 0.3 if scen.robot is None else float(scen.robot.speed)


@dataclass
class _StopAndDwell:
    """The stop-and-dwell mission: its hits, the paper's sensor and its occupancy sources."""

    sensor: MappingSensor
    hit_parts: list
    total_s: float
    occupancy: dict


def _stop_and_dwell(test: PassiveTest, task: Table1Task, speed: float, poses) -> _StopAndDwell:
    """Simulate the dwells; the paper-faithful pipeline (sky MLEM -> Algorithm 1) on them."""
    s = task.settings
    rng = np.random.default_rng(seed_sequence(s.seed, _key(test.name), task.trial, 100))
    sensor = MappingSensor(
        test.world, test.bounds, test.isotopes, rng, s.voxel_m, s.imaging, s.extraction
    )
    t = 0.0
    hit_parts = []
    for k, pose in enumerate(poses):
        if k:
            t += float(np.linalg.norm(pose[:3, 3] - poses[k - 1][:3, 3])) / speed
        hits = sensor.record(pose, test.dwell_s, t)
        hit_parts.append(hits)
        results = {}
        for iso in test.isotopes:
            cones, sel = build_cones(hits, sensor.windows[iso], sensor.imaging)
            results[iso] = sensor.image(iso, cones, sel)
        sensor.map_dwell(results, pose, t, t + test.dwell_s)
        t += test.dwell_s
    occupancy = {iso: sensor.sources(iso) for iso in test.isotopes}
    return _StopAndDwell(sensor, hit_parts, t, occupancy)


def _occupancy_free(test, hits_free, buffer, plan, windows, s: BeyondSettings) -> dict:
    """The paper's pipeline on motion-compensated pseudo-dwells of the free-moving data."""
    omap = RadiationMap(test.bounds, s.voxel_m)
    for pd in pseudo_dwells(hits_free, buffer, windows, s.imaging, plan.t0, plan.t_end, s.slice_s):
        for d in pd.dwell_images().values():
            omap.update(d)
    return {
        iso: sorted(
            cropped_sources(omap[iso], **s.extraction.kwargs()) if iso in omap else [],
            key=lambda e: (-e.confidence, -e.n_voxels),
        )
        for iso in test.isotopes
    }


def _scores(test, occupancy, stop, stop_scene, occupancy_free, free, free_scene) -> dict:
    return {
        "occupancy": _score(test, occupancy),
        "mlem3d": _score(test, {i: a.peaks for i, a in stop.items()}),
        "fit": _score(test, {i: a.fit.sources for i, a in stop.items()}),
        "fit_scene": _score(test, {i: f.sources for i, f in stop_scene.items()}),
        "occupancy_free": _score(test, occupancy_free),
        "mlem3d_free": _score(test, {i: a.peaks for i, a in free.items()}),
        "fit_free": _score(test, {i: a.fit.sources for i, a in free.items()}),
        "fit_scene_free": _score(test, {i: f.sources for i, f in free_scene.items()}),
    }


def _source_rows(test: PassiveTest, poses, scores: dict, s: BeyondSettings) -> list[dict]:
    rows = []
    for i, src in enumerate(test.sources):
        views = sum(expected_cones(test, i, p, test.dwell_s, s) >= s.view_min_cones for p in poses)
        row = {
            "isotope": src.isotope,
            "activity_uCi": src.activity_uci,
            "position": [float(v) for v in src.position],
            "views": int(views),
        }
        for m in METHODS:
            row[m] = scores[m][i]
        rows.append(row)
    return rows


def calibrate(isotopes, settings: BeyondSettings) -> None:
    """Make sure every isotope's response is calibrated for the campaign's config (a campaign
    may change the imaging config or the model settings; the trials then read the cache)."""
    for iso in dict.fromkeys(isotopes):
        calibrate_response(iso, settings.imaging, settings.model)


def run_table1_trial(task: Table1Task) -> dict:
    """One Table I test, stop-and-dwell and free-moving, every method (see module doc)."""
    t_wall = time.perf_counter()
    s = task.settings
    test = load_passive_test(task.file)
    calibrate(test.isotopes, s)
    speed = _speed(task.file)
    poses = test.camera_poses()

    # ---- stop and dwell: the paper-faithful pipeline on the hits, then ours on the same hits
    cpu = {}
    c0 = time.process_time()
    dwell = _stop_and_dwell(test, task, speed, poses)
    cpu["simulate+occupancy"] = time.process_time() - c0
    stop, stop_scene = {}, {}
    for iso in test.isotopes:
        data = data_from_dwells(
            dwell.hit_parts, poses, [test.dwell_s] * len(poses), iso, s.imaging, s.model
        )
        stop[iso] = analyze(data, test.bounds, iso, s.mlem3d, s.fit)
        stop_scene[iso] = _scene_fit(data, test, iso, stop[iso], s)
        stop[iso].seconds["events"] = data.n
    # ---- free-moving: patrol the same waypoints for a fraction of the stop-and-dwell time
    c0 = time.process_time()
    budget = s.free_fraction * dwell.total_s
    plan = MotionPlan(
        test.waypoints, speed, test.camera_mount, back_and_forth=True, duration=budget
    )
    rng_free = np.random.default_rng(seed_sequence(s.seed, _key(test.name), task.trial, 101))
    hits_free = _simulate_free(test, plan, rng_free, s.chunk_s)
    times, base = plan.odometry(s.odometry_hz)
    buffer = PoseBuffer(max_gap_s=1.0)
    buffer.extend(times, [b @ test.camera_mount for b in base])
    cpu["simulate_free"] = time.process_time() - c0
    c0 = time.process_time()
    windows = {iso: dwell.sensor.windows[iso] for iso in test.isotopes}
    occupancy_free = _occupancy_free(test, hits_free, buffer, plan, windows, s)
    cpu["occupancy_free"] = time.process_time() - c0
    free, free_scene = {}, {}
    for iso in test.isotopes:
        data, dropped = data_from_stream(
            hits_free, buffer, iso, s.imaging, s.model, intervals=[(plan.t0, plan.t_end)]
        )
        free[iso] = analyze(data, test.bounds, iso, s.mlem3d, s.fit)
        free_scene[iso] = _scene_fit(data, test, iso, free[iso], s)
        free[iso].seconds["events"] = data.n
        free[iso].seconds["dropped_unposed"] = dropped

    scores = _scores(test, dwell.occupancy, stop, stop_scene, occupancy_free, free, free_scene)
    return {
        "test": test.name,
        "file": test.file,
        "trial": task.trial,
        "path": test.path_name,
        "dwells": len(poses),
        "stop_total_s": dwell.total_s,
        "stop_dwell_s": test.dwell_s * len(poses),
        "free_total_s": plan.duration,
        "free_distance_m": plan.distance_m(),
        "sources": _source_rows(test, poses, scores, s),
        "fitted_k": {
            "stop": {i: a.fit.k for i, a in stop.items()},
            "free": {i: a.fit.k for i, a in free.items()},
        },
        "fits": {
            "stop": {i: a.fit.as_dict() for i, a in stop.items()},
            "free": {i: a.fit.as_dict() for i, a in free.items()},
        },
        "seconds": {
            "stop": {i: a.seconds for i, a in stop.items()},
            "free": {i: a.seconds for i, a in free.items()},
            **cpu,
        },
        "wall_s": time.perf_counter() - t_wall,
    }


# --- summary ---------------------------------------------------------------------------------


def _mean(values) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.mean(v)) if v else None


def summarize_table1(records: list[dict], settings: BeyondSettings | None = None) -> dict:
    """Mean errors per test and method, over every source row (as the paper's mean)."""
    s = settings or BeyondSettings()
    tests: dict[str, dict] = {}
    for name in dict.fromkeys(r["test"] for r in records):
        runs = [r for r in records if r["test"] == name]
        rows = []
        for i, src in enumerate(runs[0]["sources"]):
            row = {
                "isotope": src["isotope"],
                "activity_uCi": src["activity_uCi"],
                "views": src["views"],
            }
            for m in METHODS:
                errs = [r["sources"][i][m].get("error_m") for r in runs]
                row[f"{m}_error_m"] = _mean(errs)
                row[f"{m}_missed"] = sum(e is None for e in errs)
            for m in ("fit", "fit_free", "fit_scene", "fit_scene_free"):
                acts = [r["sources"][i][m].get("activity_uCi") for r in runs]
                rel = [None if a is None else a / src["activity_uCi"] - 1.0 for a in acts]
                row[f"{m}_activity_uCi"] = _mean(acts)
                row[f"{m}_activity_rel_error"] = _mean(
                    [None if x is None else abs(x) for x in rel]
                )
                row[f"{m}_activity_within_30pct"] = sum(
                    x is not None and abs(x) <= 0.30 for x in rel
                )
            rows.append(row)
        tests[name] = {
            "path": runs[0]["path"],
            "dwells": runs[0]["dwells"],
            "trials": len(runs),
            "stop_total_s": _mean([r["stop_total_s"] for r in runs]),
            "free_total_s": _mean([r["free_total_s"] for r in runs]),
            "sources": rows,
            **{
                f"{m}_mean_error_m": mean_error([row[f"{m}_error_m"] for row in rows])
                for m in METHODS
            },
        }
    all_rows = [row for t in tests.values() for row in t["sources"]]
    seen = [row for row in all_rows if row["views"] >= 3]
    trials = {name: t["trials"] for name, t in tests.items()}

    def activity_share(method: str) -> float | None:
        total = sum(
            trials[n] for n, t in tests.items() for row in t["sources"] if row["views"] >= 3
        )
        good = sum(row[f"{method}_activity_within_30pct"] for row in seen)
        return good / total if total else None

    return {
        "tests": tests,
        "found": {m: _found(records, m) for m in METHODS},
        "paired": {
            f"{a}_vs_{b}": _paired(records, a, b)
            for a, b in (
                ("mlem3d", "occupancy"),
                ("fit", "occupancy"),
                ("fit", "mlem3d"),
                ("fit_free", "fit"),
                ("mlem3d_free", "mlem3d"),
                ("fit_free", "occupancy"),
                ("fit_scene", "occupancy"),
                ("fit_scene", "fit"),
                ("fit_scene_free", "fit_scene"),
            )
        },
        **{
            f"{m}_mean_error_m": mean_error([r[f"{m}_error_m"] for r in all_rows]) for m in METHODS
        },
        "stop_total_s": sum(t["stop_total_s"] for t in tests.values()),
        "free_total_s": sum(t["free_total_s"] for t in tests.values()),
        "free_fraction": s.free_fraction,
        "activity": {
            "sources_seen_from_3": len(seen),
            "fit_within_30pct_share": activity_share("fit"),
            "fit_free_within_30pct_share": activity_share("fit_free"),
            "fit_mean_abs_rel_error": _mean([r["fit_activity_rel_error"] for r in seen]),
            "fit_free_mean_abs_rel_error": _mean([r["fit_free_activity_rel_error"] for r in seen]),
            "fit_scene_within_30pct_share": activity_share("fit_scene"),
            "fit_scene_free_within_30pct_share": activity_share("fit_scene_free"),
        },
    }


def _found(records: list[dict], method: str) -> dict:
    """(source, trial) rows with an estimate, of all rows."""
    rows = [src[method].get("error_m") for r in records for src in r["sources"]]
    return {"found": sum(e is not None for e in rows), "rows": len(rows)}


def _paired(records: list[dict], a: str, b: str) -> dict:
    """Mean errors of methods a and b over the (source, trial) rows where both have an
    estimate: the fair comparison when one of them misses sources the other finds."""
    pairs = [
        (src[a]["error_m"], src[b]["error_m"])
        for r in records
        for src in r["sources"]
        if src[a].get("error_m") is not None and src[b].get("error_m") is not None
    ]
    if not pairs:
        return {"rows": 0, a: None, b: None}
    arr = np.array(pairs)
    return {
        "rows": len(pairs),
        a: float(arr[:, 0].mean()),
        b: float(arr[:, 1].mean()),
        f"{a}_better_rows": int(np.sum(arr[:, 0] < arr[:, 1])),
        f"{a}_median": float(np.median(arr[:, 0])),
        f"{b}_median": float(np.median(arr[:, 1])),
    }


def _m(v, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


LABELS = {
    "occupancy": "occupancy (paper)",
    "mlem3d": "mlem3d peak",
    "fit": "mlem3d + fit",
    "fit_scene": "fit, known scene",
    "occupancy_free": "free: occupancy",
    "mlem3d_free": "free: mlem3d",
    "fit_free": "free: fit",
    "fit_scene_free": "free: fit, scene",
}


def table1_markdown(summary: dict) -> str:
    head = "| Test | Source (µCi) | views | " + " | ".join(LABELS[m] for m in METHODS)
    lines = [
        head + " | fit activity µCi (stop / free) |",
        "|---|---|---|" + "---|" * len(METHODS) + "---|",
    ]
    for name, t in summary["tests"].items():
        for k, r in enumerate(t["sources"]):
            cells = " | ".join(_m(r[f"{m}_error_m"]) for m in METHODS)
            lines.append(
                f"| {name if k == 0 else ''} | {r['isotope']} ({r['activity_uCi']:g}) | "
                f"{r['views']} | {cells} | {_m(r['fit_activity_uCi'], 1)} / "
                f"{_m(r['fit_free_activity_uCi'], 1)} |"
            )
    means = " | ".join(_m(summary[f"{m}_mean_error_m"]) for m in METHODS)
    lines.append(f"| **mean** | | | {means} | |")
    lines.append("")
    lines.append(
        f"Mission time over the tests: stop-and-dwell {summary['stop_total_s']:.0f} s, "
        f"free-moving {summary['free_total_s']:.0f} s."
    )
    lines += ["", "Sources found (source x trial rows with an estimate):", ""]
    lines.append("| " + " | ".join(METHODS) + " |")
    lines.append("|" + "---|" * len(METHODS))
    lines.append(
        "| "
        + " | ".join(
            f"{summary['found'][m]['found']}/{summary['found'][m]['rows']}" for m in METHODS
        )
        + " |"
    )
    lines += ["", "Paired means (rows where both methods have an estimate), m:", ""]
    lines.append("| comparison | rows | first | second | first better in |")
    lines.append("|---|---|---|---|---|")
    for key, v in summary["paired"].items():
        a, b = key.split("_vs_")
        lines.append(
            f"| {a} vs {b} | {v['rows']} | {_m(v.get(a))} | {_m(v.get(b))} | "
            f"{v.get(f'{a}_better_rows', '-')} |"
        )
    return "\n".join(lines) + "\n"


def warmup() -> None:
    """Load every numba kernel a trial uses (camera, imaging, map, 3D MLEM, fit)."""
    from gamma_loc.eval.passive import warmup as passive_warmup

    passive_warmup()
    from gamma_loc.estimation.apsl import fit_sources
    from gamma_loc.geometry.trajectory import Trajectory
    from gamma_loc.imaging.world_cones import WorldCones
    from gamma_loc.mapping.mlem3d.mlem import reconstruct
    from gamma_loc.system_model.data import ListModeData

    rng = np.random.default_rng(0)
    n = 50
    ax = rng.normal(size=(n, 3))
    ax /= np.linalg.norm(ax, axis=1)[:, None]
    wc = WorldCones(
        rng.uniform(0, 1, (n, 3)),
        ax,
        rng.uniform(-0.5, 0.9, n),
        np.full(n, 0.14),
        np.full(n, 662.0),
        np.zeros(n),
        np.tile(np.eye(3), (n, 1, 1)),
        np.zeros((n, 3)),
    )
    data = ListModeData(wc, Trajectory.from_poses([np.eye(4)], [10.0]), load_response("Cs-137"))
    b = np.array([[0.0, 0.0, 0.0], [2.0, 2.0, 2.0]])
    reconstruct(
        data, b, Mlem3dConfig(coarse_voxel_m=0.5, levels=1, coarse_iterations=1, fine_iterations=1)
    )
    fit_sources(data, b, FitConfig(max_sources=1))
