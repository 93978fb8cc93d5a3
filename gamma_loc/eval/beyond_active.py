"""Multi-source active search on the 3-source version of the Table II space.

One trial is a whole mission in process: the robot starts at a random point (seeded, at least
2 m from every source), the Monte Carlo camera dwells (or, ``free_moving``, records while the
robot drives), every event goes to the world with its pose, and after every dwell the APSL fit
(:mod:`gamma_loc.estimation`) re-estimates all sources from all events so far (warm-started from
the previous fit). The multi-source planner (:mod:`gamma_loc.planning.multi`) then serves the least
certain source or explores what is unobserved, until every source is precise and the whole space
observed, or the time limit. Success: every true source has a fitted estimate within
``success_m`` (Hungarian matching per isotope).

Seeding: trial ``i``: start ``SeedSequence([seed, i, 7])``, camera ``[seed, i, 8]``.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from gamma_loc.calibration import calibrate_response
from gamma_loc.estimation.apsl import FitConfig, fit_sources
from gamma_loc.eval.campaign import seed_sequence
from gamma_loc.eval.matching import match_isotope
from gamma_loc.geometry import pose_from_xyz_rpy
from gamma_loc.geometry.poses import PoseBuffer
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.pipeline import resolve_window
from gamma_loc.imaging.world_cones import WorldCones, cones_from_buffer, cones_with_pose
from gamma_loc.planning.environment import Environment
from gamma_loc.planning.multi.coverage import CoverageMap
from gamma_loc.planning.multi.planner import MultiSourceConfig, MultiSourcePlanner
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.paths import MotionPlan
from gamma_loc.sim.robot import StraightLineRobot
from gamma_loc.sim.scenario import find_scenario, load_scenario
from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.settings import ModelSettings

DEFAULT_SCENARIO = "cube15_three_cs137"
log_ = logging.getLogger(__name__)


@dataclass(frozen=True)
class SearchSettings:
    scenario: str = DEFAULT_SCENARIO
    seed: int = 0
    time_limit_s: float = 3600.0
    free_moving: bool = False
    success_m: float = 0.20
    imaging: ImagingConfig = field(default_factory=ImagingConfig)
    model: ModelSettings = field(default_factory=ModelSettings)
    fit: FitConfig = field(default_factory=lambda: FitConfig(grid_spacing_m=1.0, max_sources=6))
    planner: MultiSourceConfig = field(default_factory=MultiSourceConfig)
    coverage_cell_m: float = 1.5
    explore_activity_uci: float = 100.0
    explore_min_cones: float = 30.0
    min_cones: int = 150  # a dwell ends with this many new cones (all windows) ...
    chunk_s: float = 5.0
    min_dwell_s: float = 10.0
    max_dwell_s: float = 120.0  # ... or after this long
    free_segment_min_s: float = 10.0  # free-moving: a leg takes at least this long (slower)
    start_margin_m: float = 0.5
    min_start_distance_m: float = 2.0
    odometry_hz: float = 20.0


@dataclass(frozen=True)
class SearchTask:
    settings: SearchSettings
    trial: int


def random_start(settings: SearchSettings, bounds, sources, trial: int, planar: bool, z0: float):
    rng = np.random.default_rng(seed_sequence(settings.seed, trial, 7))
    lo = bounds[0] + settings.start_margin_m
    hi = bounds[1] - settings.start_margin_m
    p = rng.uniform(lo, hi)
    for _ in range(10_000):
        p = rng.uniform(lo, hi)
        if planar:
            p[2] = z0
        if all(np.linalg.norm(p - s) >= settings.min_start_distance_m for s in sources):
            break
    return p


class _Recorder:
    """Camera + per-isotope world cones + trajectory of one mission."""

    def __init__(self, world, isotopes, settings: SearchSettings, rng) -> None:
        self.camera = CameraSimulator(world, rng)
        self.settings = settings
        self.windows = {iso: resolve_window(iso, settings.imaging) for iso in isotopes}
        self.cones: dict[str, list[WorldCones]] = {iso: [] for iso in isotopes}
        self.trajectory: list[Trajectory] = []

    def dwell(self, pose: np.ndarray, t: float) -> float:
        """Stand at ``pose`` from ``t``; returns the dwell's duration."""
        s = self.settings
        n = 0
        elapsed = 0.0
        while True:
            hits, _ = self.camera.simulate(pose, s.chunk_s, t + elapsed)
            elapsed += s.chunk_s
            for iso, w in self.windows.items():
                c, _ = build_cones(hits, w, s.imaging)
                self.cones[iso].append(cones_with_pose(c, pose))
                n += len(c)
            if elapsed >= s.max_dwell_s - 1e-9:
                break
            if elapsed >= s.min_dwell_s - 1e-9 and n >= s.min_cones:
                break
        self.trajectory.append(Trajectory.from_poses([pose], [elapsed]))
        return elapsed

    def drive(self, plan: MotionPlan) -> None:
        """Record while following ``plan`` (free-moving), events posed from odometry."""
        s = self.settings
        times, base = plan.odometry(s.odometry_hz)
        buffer = PoseBuffer(max_gap_s=1.0)
        buffer.extend(times, [b @ plan.mount for b in base])
        t = plan.t0
        while t < plan.t_end - 1e-9:
            dt = min(30.0, plan.t_end - t)
            hits, _ = self.camera.simulate(plan.camera_pose, dt, t)
            for iso, w in self.windows.items():
                c, _ = build_cones(hits, w, s.imaging)
                wc, _ = cones_from_buffer(c, buffer)
                self.cones[iso].append(wc)
            t += dt
        self.trajectory.append(Trajectory.from_buffer(buffer, [(plan.t0, plan.t_end)], 0.25))

    def data(self, iso: str) -> ListModeData:
        traj = Trajectory.concatenate(self.trajectory)
        resp = calibrate_response(iso, self.settings.imaging, self.settings.model)
        return ListModeData(
            WorldCones.concatenate(self.cones[iso]), traj, resp, self.settings.model
        )


def run_search_trial(task: SearchTask) -> dict:
    t_wall = time.perf_counter()
    c0 = time.process_time()
    s = task.settings
    scen = load_scenario(find_scenario(s.scenario))
    world = scen.world()
    bounds = scen.bounds
    truth = [
        (src.isotope.name, src.position.copy(), src.activity_bq / 3.7e4) for src in scen.sources
    ]
    isotopes = list(dict.fromkeys(t[0] for t in truth))
    planar = bool(scen.robot.planar) if scen.robot is not None else False
    speed = scen.robot.speed if scen.robot is not None else 0.5
    z0 = scen.robot.start[2] if scen.robot is not None else bounds[0, 2] + 1.0
    start = random_start(s, bounds, [t[1] for t in truth], task.trial, planar, z0)
    mount = pose_from_xyz_rpy(scen.camera_mount)
    env = Environment.from_bounds(bounds, [(o.min, o.max) for o in scen.obstacles])
    pcfg = MultiSourceConfig(
        **{**s.planner.__dict__, "time_limit_s": s.time_limit_s, "planar": planar}
    )
    planner = MultiSourcePlanner(pcfg, env)
    robot = StraightLineRobot(start, speed=speed, planar=planar)
    rec = _Recorder(
        world, isotopes, s, np.random.default_rng(seed_sequence(s.seed, task.trial, 8))
    )
    coverage = CoverageMap(bounds, s.coverage_cell_m, s.explore_activity_uci, s.explore_min_cones)

    t = 0.0
    distance = 0.0
    dwell_s = 0.0
    positions: list[np.ndarray] = []
    durations: list[float] = []
    fits: dict[str, list] = {iso: [] for iso in isotopes}
    sources = []
    log = []
    fit_cpu = 0.0
    # the first look: a dwell where the robot starts (also free-moving: it must start somewhere)
    pose = robot.pose() @ mount
    d = rec.dwell(pose, t)
    t += d
    dwell_s += d
    positions.append(pose[:3, 3].copy())
    durations.append(d)
    decision = None
    while True:
        f0 = time.process_time()
        sources = []
        for iso in isotopes:
            data = rec.data(iso)
            prev = np.array([x.position for x in fits[iso]]).reshape(-1, 3)
            res = fit_sources(
                data, bounds, s.fit, isotope=iso, initial=prev if len(prev) else None
            )
            fits[iso] = res.sources
            sources += res.sources
        coverage.update(Trajectory.concatenate(rec.trajectory), rec.data(isotopes[0]).response)
        fit_cpu += time.process_time() - f0
        cam_pos = (robot.pose() @ mount)[:3, 3]
        decision = planner.decide(
            cam_pos, sources, np.array(positions), np.array(durations), coverage, t
        )
        log.append(
            {
                "t": round(t, 2),
                "position": [round(float(v), 3) for v in cam_pos],
                "sources": [
                    [round(float(v), 3) for v in x.position]
                    + [round(x.activity_uci, 1), round(x.position_sigma_m, 4)]
                    for x in sources
                ],
                "observed": round(coverage.observed_fraction, 4),
                "decision": decision.reason,
            }
        )
        log_.info("trial %d: %s", task.trial, log[-1])
        if decision.stop:
            break
        goal = np.asarray(decision.goal, dtype=float) - mount[:3, 3]
        leg = float(np.linalg.norm(goal - robot.position))
        if s.free_moving:
            leg_s = max(leg / speed, s.free_segment_min_s)
            plan = (
                MotionPlan(
                    [robot.position, goal],
                    max(leg / leg_s, 1e-3),
                    mount,
                    t0=t,
                    initial_yaw=robot.yaw,
                )
                if leg > 1e-6
                else None
            )
            if plan is None:
                d = rec.dwell(robot.pose() @ mount, t)
                t += d
            else:
                rec.drive(plan)
                t = plan.t_end
            robot.drive_to(goal)
            distance += leg
            positions.append((robot.pose() @ mount)[:3, 3].copy())
            durations.append(max(leg_s, 1e-3))
        else:
            t += robot.drive_to(goal)
            distance += leg
            pose = robot.pose() @ mount
            d = rec.dwell(pose, t)
            t += d
            dwell_s += d
            positions.append(pose[:3, 3].copy())
            durations.append(d)

    errors = []
    est_rows = []
    for iso in isotopes:
        idx = [i for i, tr in enumerate(truth) if tr[0] == iso]
        tpos = np.array([truth[i][1] for i in idx])
        est = fits[iso]
        for m in match_isotope(tpos, np.array([e.position for e in est]).reshape(-1, 3)):
            i = idx[m.truth_index]
            e = None if m.estimate_index is None else est[m.estimate_index]
            errors.append(m.error_m)
            est_rows.append(
                {
                    "isotope": iso,
                    "truth": [float(v) for v in truth[i][1]],
                    "activity_uCi": truth[i][2],
                    "error_m": m.error_m,
                    "estimate": None if e is None else [float(v) for v in e.position],
                    "fit_activity_uCi": None if e is None else e.activity_uci,
                    "position_sigma_m": None if e is None else e.position_sigma_m,
                }
            )
    found_all = all(e is not None and e <= s.success_m for e in errors)
    return {
        "trial": task.trial,
        "free_moving": s.free_moving,
        "start": [float(v) for v in start],
        "stop_reason": decision.reason if decision is not None else "",
        "success": bool(found_all),
        "sources": est_rows,
        "fitted_k": int(len(sources)),
        "waypoints": len(positions),
        "mission_s": t,
        "dwell_s": dwell_s,
        "distance_m": distance,
        "observed_fraction": coverage.observed_fraction,
        "fit_cpu_s": fit_cpu,
        "cpu_s": time.process_time() - c0,
        "wall_s": time.perf_counter() - t_wall,
        "trajectory": [[round(float(v), 3) for v in p] for p in positions],
        "log": log,
    }


def _ms(values) -> tuple[float | None, float | None]:
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return None, None
    return float(np.mean(v)), float(np.std(v, ddof=1)) if len(v) > 1 else 0.0


def summarize(records: list[dict], settings: SearchSettings | None = None) -> dict:
    s = settings or SearchSettings()
    n = len(records)
    ok = [r for r in records if r["success"]]
    errs = [src["error_m"] for r in records for src in r["sources"]]
    within = [e is not None and e <= s.success_m for e in errs]
    act = [
        abs(src["fit_activity_uCi"] / src["activity_uCi"] - 1.0)
        for r in records
        for src in r["sources"]
        if src["fit_activity_uCi"] is not None
    ]
    out = {
        "trials": n,
        "successes": len(ok),
        "success_rate": len(ok) / n if n else None,
        "success_m": s.success_m,
        "sources_within": sum(within),
        "sources_total": len(errs),
        "stop_reasons": {
            k: sum(r["stop_reason"] == k for r in records)
            for k in dict.fromkeys(r["stop_reason"] for r in records)
        },
        "activity_abs_rel_error_mean": float(np.mean(act)) if act else None,
        "activity_within_30pct_share": float(np.mean([a <= 0.3 for a in act])) if act else None,
    }
    for key in ("mission_s", "dwell_s", "distance_m", "waypoints", "observed_fraction"):
        out[f"{key}_mean"], out[f"{key}_std"] = _ms([r[key] for r in records])
    out["error_m_mean"], out["error_m_std"] = _ms(errs)
    out["error_m_max"] = max((e for e in errs if e is not None), default=None)
    out["cpu_s_mean"] = _ms([r["cpu_s"] for r in records])[0]
    return out


def markdown(summary: dict, timing) -> str:
    def f(key, digits=2):
        m, sd = summary.get(f"{key}_mean"), summary.get(f"{key}_std")
        return "-" if m is None else f"{m:.{digits}f} ({sd:.{digits}f})"

    rate = summary["success_rate"]
    lines = [
        "# Multi-source active search (3 sources, 15 x 15 x 15 m)",
        "",
        "| metric | value |",
        "|---|---|",
        f"| trials | {summary['trials']} |",
        f"| all sources within {summary['success_m'] * 100:.0f} cm | {summary['successes']} "
        f"({'-' if rate is None else f'{100 * rate:.0f}%'}) |",
        f"| sources within | {summary['sources_within']} / {summary['sources_total']} |",
        f"| localization error, m, mean (std) | {f('error_m', 3)} |",
        f"| worst error, m | {_num(summary['error_m_max'], 3)} |",
        f"| mission time, min | {_min(summary)} |",
        f"| dwell time, s | {f('dwell_s', 0)} |",
        f"| distance, m | {f('distance_m', 1)} |",
        f"| waypoints | {f('waypoints', 1)} |",
        f"| observed fraction | {f('observed_fraction', 3)} |",
        f"| activity: mean abs. rel. error | {_num(summary['activity_abs_rel_error_mean'], 3)} |",
        f"| activity: share within 30 % | {_num(summary['activity_within_30pct_share'], 3)} |",
        f"| stop reasons | {summary['stop_reasons']} |",
        "",
        f"Wall {timing.wall_s:.0f} s, CPU {timing.cpu_s:.0f} s on {timing.jobs} worker(s).",
    ]
    return "\n".join(lines) + "\n"


def _num(value, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _min(summary: dict) -> str:
    m, sd = summary.get("mission_s_mean"), summary.get("mission_s_std")
    return "-" if m is None else f"{m / 60:.1f} ({sd / 60:.1f})"


def warmup() -> None:
    from gamma_loc.eval.beyond import warmup as table1_warmup

    table1_warmup()
