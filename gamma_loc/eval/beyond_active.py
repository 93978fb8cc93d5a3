"""Multi-source active search on the 3-source version of the Table II space.

One trial is a whole mission in process (:func:`gamma_loc.planning.loop.run_mission`): the robot
starts at a random point (seeded, at least 2 m from every source), the Monte Carlo camera dwells
(or, ``free_moving``, records while the robot drives), every event goes to the world with its
pose, and after every dwell the bounded fit update (:mod:`gamma_loc.estimation.update`, the
node graph's estimator) re-estimates all sources from all events so far (seeded by the previous
fit, a discovery scan for the sources it lacks). The multi-source mission core
(:class:`gamma_loc.planning.multi.MultiMission`, the one ``fim_planner`` runs with ``strategy:
multi``, bounds rule included: fits pinned to a face of the bounds are not served) then serves
the least certain source or explores what is unobserved, until every source is precise and the
whole space observed, or the time limit. Success: every true source has a fitted estimate within
``success_m`` (Hungarian matching per isotope).

Seeding: trial ``i``: start ``SeedSequence([seed, i, 7])``, camera ``[seed, i, 8]``.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from gamma_loc.calibration import calibrate_response
from gamma_loc.estimation.apsl import FitConfig, FittedSource
from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.estimation.update import UpdateConfig, fit_update
from gamma_loc.eval.campaign import seed_sequence
from gamma_loc.eval.matching import match_isotope
from gamma_loc.geometry import pose_from_xyz_rpy
from gamma_loc.geometry.poses import PoseBuffer
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.pipeline import resolve_window
from gamma_loc.imaging.world_cones import WorldCones, cones_from_buffer, cones_with_pose
from gamma_loc.planning.dwells import DwellObservation
from gamma_loc.planning.environment import Environment
from gamma_loc.planning.factory import PlannerSettings, make_mission
from gamma_loc.planning.loop import Sensed, run_mission
from gamma_loc.planning.multi.mission import CoverageSettings, MultiMission, MultiMissionConfig
from gamma_loc.planning.multi.planner import MultiSourceConfig
from gamma_loc.planning.protocol import Decision
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.paths import MotionPlan
from gamma_loc.sim.robot import StraightLineRobot
from gamma_loc.sim.scenario import find_scenario, load_scenario
from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.settings import ModelSettings

DEFAULT_SCENARIO = "cube15_three_cs137"
log_ = logging.getLogger(__name__)


@dataclass(frozen=True)
class MultiCampaignSettings:
    scenario: str = DEFAULT_SCENARIO
    seed: int = 0
    time_limit_s: float = 3600.0
    free_moving: bool = False
    success_m: float = 0.20
    imaging: ImagingConfig = field(default_factory=ImagingConfig)
    model: ModelSettings = field(default_factory=ModelSettings)
    fit: FitConfig = field(default_factory=lambda: FitConfig(grid_spacing_m=1.0, max_sources=6))
    # the fit after every dwell or leg is the node graph's bounded update
    # (gamma_loc.estimation.update): the previous sources refined on a capped subset, then a
    # discovery scan of a grid this coarse for a source the model lacks (the residual check:
    # a source lost from the model is found again before the coverage rule can stop), then
    # polished on all events. Its cost no longer grows with the whole-volume scan of every leg.
    discover_spacing_m: float = 1.0
    max_fit_events: int = 8000
    planner: MultiSourceConfig = field(default_factory=MultiSourceConfig)
    coverage_cell_m: float = 1.5
    explore_activity_uci: float = 100.0
    explore_min_cones: float = 30.0
    min_cones: int = 150  # a dwell ends with this many new cones (all windows) ...
    chunk_s: float = 5.0
    min_dwell_s: float = 10.0
    max_dwell_s: float = 120.0  # ... or after this long
    free_segment_min_s: float = 10.0  # free-moving: a leg takes at least this long (slower)
    # free-moving: the fit's path guard refuses a source only where the camera spent this long
    # within its min_camera_distance_m (a drive-by at 0.5 m/s spends <= 2 s within 0.5 m; with
    # the guard on every pose sample a source the robot drove past could never be fitted, and the
    # coverage rule, which counts its events, declared its place observed)
    free_camera_time_s: float = 5.0
    start_margin_m: float = 0.5
    min_start_distance_m: float = 2.0
    odometry_hz: float = 20.0


@dataclass(frozen=True)
class SearchTask:
    settings: MultiCampaignSettings
    trial: int


def random_start(
    settings: MultiCampaignSettings, bounds, sources, trial: int, planar: bool, z0: float
):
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

    def __init__(self, world, isotopes, settings: MultiCampaignSettings, rng) -> None:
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

    def drive(self, plan: MotionPlan) -> Trajectory:
        """Record while following ``plan`` (free-moving), events posed from odometry; returns
        the camera's path."""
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
        path = Trajectory.from_buffer(buffer, [(plan.t0, plan.t_end)], 0.25)
        self.trajectory.append(path)
        return path

    def data(self, iso: str) -> ListModeData:
        traj = Trajectory.concatenate(self.trajectory)
        resp = calibrate_response(iso, self.settings.imaging, self.settings.model)
        return ListModeData(
            WorldCones.concatenate(self.cones[iso]), traj, resp, self.settings.model
        )


class SearchSensor:
    """The campaign's sensor for :func:`gamma_loc.planning.loop.run_mission`: the Monte Carlo
    camera (standing, or recording while the robot drives) and, after every dwell or leg, the
    bounded fit update of each isotope over all events so far (the node graph's estimator),
    seeded by the previous fit."""

    def __init__(self, recorder: _Recorder, bounds, isotopes, mount, speed: float) -> None:
        self.recorder = recorder
        self.settings = recorder.settings
        self.bounds = bounds
        self.isotopes = list(isotopes)
        self.mount = mount
        self.speed = speed
        self.fits: dict[str, list[FittedSource]] = {iso: [] for iso in self.isotopes}
        s = self.settings
        fit = s.fit
        if s.free_moving:
            fit = replace(fit, min_camera_time_s=s.free_camera_time_s)
        self.fit_config = fit
        self.update_config = UpdateConfig(
            fit=fit, max_fit_events=s.max_fit_events, discover_spacing_m=s.discover_spacing_m
        )
        self.fit_cpu_s = 0.0

    def dwell(self, camera_pose: np.ndarray, start: float) -> Sensed:
        d = self.recorder.dwell(camera_pose, start)
        obs = DwellObservation(
            camera_pose[:3, 3].copy(), start, start + d, 0, rotation=camera_pose[:3, :3].copy()
        )
        return obs, self.fit()

    def travel(self, robot: StraightLineRobot, base_goal: np.ndarray, start: float) -> Sensed:
        """Free-moving: record while driving to ``base_goal`` (a leg takes at least
        ``free_segment_min_s``); the leg is one dwell with its recorded path."""
        leg = float(np.linalg.norm(base_goal - robot.position))
        if leg <= 1e-6:
            robot.drive_to(base_goal)
            return self.dwell(robot.pose() @ self.mount, start)
        leg_s = max(leg / self.speed, self.settings.free_segment_min_s)
        plan = MotionPlan(
            [robot.position, base_goal],
            max(leg / leg_s, 1e-3),
            self.mount,
            t0=start,
            initial_yaw=robot.yaw,
        )
        path = self.recorder.drive(plan)
        robot.drive_to(base_goal)
        pose = robot.pose() @ self.mount
        obs = DwellObservation(
            pose[:3, 3].copy(), plan.t0, plan.t_end, 0, rotation=pose[:3, :3].copy(), path=path
        )
        return obs, self.fit()

    def fit(self) -> list[SourceEstimate]:
        """Every isotope's fitted sources, as rows of the source table."""
        f0 = time.process_time()
        table = []
        for iso in self.isotopes:
            prev = np.array([x.position for x in self.fits[iso]]).reshape(-1, 3)
            res = fit_update(
                self.recorder.data(iso),
                self.bounds,
                initial=prev,
                config=self.update_config,
                isotope=iso,
            )
            self.fits[iso] = res.sources
            table += [x.as_estimate() for x in res.sources]
        self.fit_cpu_s += time.process_time() - f0
        return table


def _log_row(mission: MultiMission, decision: Decision) -> dict:
    return {
        "t": round(mission.state.elapsed_s, 2),
        "position": [round(float(v), 3) for v in mission.dwells[-1].position],
        "sources": [
            [round(float(v), 3) for v in x.position]
            + [round(x.activity_uci, 1), round(x.spread_m, 4)]
            for x in mission.estimates
        ],
        "observed": round(mission.coverage.observed_fraction, 4),
        "decision": str(decision.reason),
    }


def _source_rows(truth, fits: dict[str, list[FittedSource]]) -> list[dict]:
    """Each true source matched (Hungarian, per isotope) to a fitted one."""
    rows = []
    for iso, est in fits.items():
        idx = [i for i, tr in enumerate(truth) if tr[0] == iso]
        tpos = np.array([truth[i][1] for i in idx])
        for m in match_isotope(tpos, np.array([e.position for e in est]).reshape(-1, 3)):
            i = idx[m.truth_index]
            e = None if m.estimate_index is None else est[m.estimate_index]
            rows.append(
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
    return rows


def search_mission(
    s: MultiCampaignSettings, scen, planar: bool, isotope: str, response
) -> MultiMission:
    """The multi-source mission core of a trial, as ``fim_planner`` (strategy multi) makes it."""
    bounds = scen.bounds
    env = Environment.from_bounds(bounds, [(o.min, o.max) for o in scen.obstacles])
    planner = MultiSourceConfig(
        **{**s.planner.__dict__, "time_limit_s": s.time_limit_s, "planar": planar}
    )
    coverage = CoverageSettings(s.coverage_cell_m, s.explore_activity_uci, s.explore_min_cones)
    config = MultiMissionConfig(planner, env, bounds, coverage, isotope=isotope)
    mission = make_mission("multi", PlannerSettings(multi=config), response)
    assert isinstance(mission, MultiMission)
    return mission


def run_search_trial(task: SearchTask) -> dict:
    t_wall = time.perf_counter()
    c0 = time.process_time()
    s = task.settings
    scen = load_scenario(find_scenario(s.scenario))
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
    rng = np.random.default_rng(seed_sequence(s.seed, task.trial, 8))
    recorder = _Recorder(scen.world(), isotopes, s, rng)
    sensor = SearchSensor(recorder, bounds, isotopes, mount, speed)
    response = calibrate_response(isotopes[0], s.imaging, s.model)
    mission = search_mission(s, scen, planar, isotopes[0], response)
    log: list[dict] = []

    def on_dwell(m, decision) -> None:
        log.append(_log_row(m, decision))
        log_.info("trial %d: %s", task.trial, log[-1])

    robot = StraightLineRobot(start, speed=speed, planar=planar)
    result = run_mission(
        mission, robot, sensor, mount, on_dwell=on_dwell, record_while_driving=s.free_moving
    )
    rows = _source_rows(truth, sensor.fits)
    found_all = all(r["error_m"] is not None and r["error_m"] <= s.success_m for r in rows)
    st = mission.state
    return {
        "trial": task.trial,
        "free_moving": s.free_moving,
        "start": [float(v) for v in start],
        "stop_reason": result.stop_reason,
        "success": bool(found_all),
        "sources": rows,
        "fitted_k": len(mission.estimates),
        "waypoints": st.waypoints,
        "mission_s": result.end_time,
        "dwell_s": sum(d.duration for d in mission.dwells if d.path is None),
        "distance_m": st.distance_m,
        "observed_fraction": mission.coverage.observed_fraction,
        "fit_cpu_s": sensor.fit_cpu_s,
        "cpu_s": time.process_time() - c0,
        "wall_s": time.perf_counter() - t_wall,
        "trajectory": [[round(float(v), 3) for v in p] for p in result.waypoints],
        "log": log,
    }


def _ms(values) -> tuple[float | None, float | None]:
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return None, None
    return float(np.mean(v)), float(np.std(v, ddof=1)) if len(v) > 1 else 0.0


def summarize(records: list[dict], settings: MultiCampaignSettings | None = None) -> dict:
    s = settings or MultiCampaignSettings()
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
