"""Table II: active localization of one source, fixed step sizes against the adaptive step.

One *trial* is a whole mission in process (paper section III-C): the robot starts at a random
point of the scenario's bounds, the Monte Carlo camera dwells until it has enough photons for the
direction, the imager and the map (Algorithm 1) update, the planner (eq. 12-15) picks the next
waypoint, the robot drives there; until the stop rule holds (``stop_rule`` "sigma": the fit's
position sigma below ``stop_sigma_m``; "spread": the paper's spread below ``stop_spread_m``) or the
mission time (dwells and travel) reaches ``time_limit_s``. The defaults (stand-off, dwell policy,
``stop_sigma_m``) are chosen in docs/planning.md "Table II: where the information is". Success =
the mission stopped because it converged. Error = distance from the final estimate to the true
source.

Distance travelled, two conventions (docs/results.md has the evidence): ``distance_m`` is the
path length the robot drove; ``paper_distance_m`` is the paper's printed figure, which equals
(waypoints - 1) x step / 2 in all three fixed-step columns of its Table II (8.16, 10.65, 18.58 m
from 17.32, 11.65, 10.29 waypoints), i.e. half the sum of the nominal steps; for the adaptive
step the same is half the sum of the steps chosen. ``start_distance_m`` (the start's distance
from the source) is beside them: the paper's adaptive 6.87 m is close to its mean.

Seeding: trial ``i`` draws its start from ``SeedSequence([seed, i])``, the same for every step
mode (paired comparison), and its camera from ``SeedSequence([seed, i, mode])``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from gamma_loc.eval.campaign import seed_sequence
from gamma_loc.eval.sensor import ActiveSensor, DwellPolicy, ExtractionSettings, MappingSensor
from gamma_loc.geometry import pose_from_xyz_rpy
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.mapping.estimate import EstimatorSettings
from gamma_loc.mapping.occupancy.algorithm1 import ALPHA_MODES, DEFAULT_ALPHA_MODE
from gamma_loc.planning.environment import Environment
from gamma_loc.planning.factory import PlannerSettings, make_mission
from gamma_loc.planning.loop import run_mission
from gamma_loc.planning.mission import STANDOFF_FIT_M, STOP_SIGMA_M, MissionConfig
from gamma_loc.planning.steps import AdaptiveStep, FixedStep
from gamma_loc.planning.stop import StopReason
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.robot import StraightLineRobot
from gamma_loc.sim.scenario import Scenario, find_scenario, load_scenario

MODES = ("1", "2", "4", "adaptive")
MODE_INDEX = {m: i for i, m in enumerate(MODES)}
DEFAULT_SCENARIO = "cube15_cs137_500uci"
# Dwell until 50 cones and at least 15 s (docs/planning.md "Table II: where the information
# is"): a far dwell only has to give the approach a bearing (its cones carry r^-2 less position
# information each, and come r^-2 slower), so 50 cones halve its cost; near the source 15 s
# gather ~600 cones where 5 s would stop at ~200, one more view's worth per waypoint.
TABLE2_DWELL = DwellPolicy(min_cones=50, min_dwell_s=15.0)

# The paper's Table II (section III-C), for the side-by-side tables.
PAPER_TABLE2 = {
    "1": {"success_rate": 0.53, "waypoints": (17.32, 1.01), "error_cm": (1.40, 1.95),
          "dwell_min": (12.47, 2.46), "distance_m": (8.16, 1.95)},
    "2": {"success_rate": 0.95, "waypoints": (11.65, 0.69), "error_cm": (0.62, 1.74),
          "dwell_min": (10.36, 2.54), "distance_m": (10.65, 2.15)},
    "4": {"success_rate": 0.90, "waypoints": (10.29, 0.79), "error_cm": (2.59, 2.47),
          "dwell_min": (9.38, 2.38), "distance_m": (18.58, 3.42)},
    "adaptive": {"success_rate": 1.00, "waypoints": (11.88, 0.97), "error_cm": (2.50, 2.41),
                 "dwell_min": (6.88, 1.87), "distance_m": (6.87, 1.84)},
}  # fmt: skip


def parse_modes(text: str) -> list[str]:
    """``"1,2,4,adaptive"`` -> modes; a fixed step may be any positive number of metres."""
    modes = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        if part in ("a", "adaptive"):
            modes.append("adaptive")
            continue
        try:
            step = float(part.removesuffix("m"))
        except ValueError:
            raise ValueError(f"mode {part!r}: expected a step in metres or 'adaptive'") from None
        if not 0.05 <= step <= 50:
            raise ValueError(f"mode {part!r}: a fixed step must be in [0.05, 50] m")
        modes.append(f"{step:g}")
    if not modes:
        raise ValueError("no step mode given")
    return list(dict.fromkeys(modes))


def _mode_key(mode: str) -> int:
    """Stable integer for a mode's seed (fixed steps in cm, adaptive 0)."""
    return 0 if mode == "adaptive" else int(round(float(mode) * 100))


@dataclass(frozen=True)
class ActiveSettings:
    """Everything a Table II trial depends on; the defaults are the paper's."""

    scenario: str = DEFAULT_SCENARIO
    seed: int = 0
    voxel_m: float = 0.10  # the paper
    stop_rule: str = "sigma"  # planning.stop.STOP_RULES; "spread" = the paper's
    stop_sigma_m: float = STOP_SIGMA_M  # the "sigma" rule's threshold (the fit's position sigma)
    stop_spread_m: float = 0.15  # the paper
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)  # "map": the paper
    time_limit_s: float = 1800.0  # the paper: 30 min
    # eta 0.5/0.15, xi 50, 0.602 and the straight approach (planning.steps, docs/planning.md)
    adaptive: AdaptiveStep = field(default_factory=AdaptiveStep)
    dwell: DwellPolicy = field(default_factory=lambda: TABLE2_DWELL)
    start_margin_m: float = 0.5  # random starts keep this far from the bounds
    min_start_distance_m: float = 2.0  # and at least this far from the source
    imaging: ImagingConfig = field(default_factory=ImagingConfig)
    extraction: ExtractionSettings = field(default_factory=ExtractionSettings)
    # None: the planner's stand-off for the estimator (planning.mission.STANDOFF_FIT_M with the
    # fit, else MissionConfig's default, the occupancy map's)
    standoff_m: float | None = None
    # The planner's Q0 (photons/s at 1 m): "counts" = estimated online from the dwell counts
    # (the fim_planner node's default), "camera" = the camera model's incident rate (the paper's
    # "known" Q0), or a number.
    q0: float | str = "counts"
    keep_trajectory: bool = True
    alpha_mode: str = DEFAULT_ALPHA_MODE  # Algorithm 1 weights (docs/mapping.md)

    def __post_init__(self) -> None:
        if self.alpha_mode not in ALPHA_MODES:
            raise ValueError(f"alpha_mode must be one of {ALPHA_MODES}, got {self.alpha_mode!r}")

    def with_(self, **changes) -> ActiveSettings:
        return replace(self, **changes)


@dataclass(frozen=True)
class TrialTask:
    settings: ActiveSettings
    mode: str
    trial: int


def load_active_scenario(name_or_path: str) -> Scenario:
    scenario = load_scenario(find_scenario(name_or_path))
    if not scenario.sources:
        raise ValueError(f"{scenario.path}: sources: an active trial needs a source")
    return scenario


def random_start(settings: ActiveSettings, scenario: Scenario, trial: int) -> np.ndarray:
    """Trial ``trial``'s start: uniform in the bounds less the margin, not next to the source."""
    rng = np.random.default_rng(seed_sequence(settings.seed, trial))
    lo = scenario.bounds[0] + settings.start_margin_m
    hi = scenario.bounds[1] - settings.start_margin_m
    source = scenario.sources[0].position
    for _ in range(10_000):
        p = rng.uniform(lo, hi)
        if np.linalg.norm(p - source) >= settings.min_start_distance_m:
            break
    if scenario.robot is not None and scenario.robot.planar:
        p[2] = scenario.robot.start[2]
    return p


def planner_q0(spec: float | str, scenario: Scenario) -> float:
    """MissionConfig.q0 for a ``--q0`` spec (0 = the mission estimates it from the counts)."""
    if spec == "counts":
        return 0.0
    if spec == "camera":
        return CameraSimulator(scenario.world(), 0).q0(0)
    value = float(spec)
    if not value > 0:
        raise ValueError(f"q0 must be 'counts', 'camera' or > 0, got {spec!r}")
    return value


def mission_config(settings: ActiveSettings, scenario: Scenario, mode: str) -> MissionConfig:
    env = Environment.from_bounds(scenario.bounds, [(o.min, o.max) for o in scenario.obstacles])
    step = settings.adaptive if mode == "adaptive" else FixedStep(float(mode))
    q0 = planner_q0(settings.q0, scenario)
    planar = bool(scenario.robot.planar) if scenario.robot is not None else False
    standoff = settings.standoff_m
    if standoff is None and settings.estimator.fits:
        standoff = STANDOFF_FIT_M
    extra = {} if standoff is None else {"standoff_m": standoff}
    return MissionConfig(
        environment=env,
        step=step,
        planar=planar,
        q0=q0,
        stop_rule=settings.stop_rule,
        stop_sigma_m=settings.stop_sigma_m,
        stop_spread_m=settings.stop_spread_m,
        time_limit_s=settings.time_limit_s,
        **extra,
    )


def paper_distance(mode: str, waypoints: float, steps: list[float]) -> float:
    """The paper's Table II distance: (waypoints - 1) x step / 2, i.e. half the sum of the nominal
    steps of the legs flown (for the adaptive step: of the steps it chose, ``steps``)."""
    legs = max(0.0, waypoints - 1)
    if mode != "adaptive":
        return legs * float(mode) / 2.0
    return float(sum(steps[: int(legs)])) / 2.0


def run_trial(task: TrialTask) -> dict:
    """One mission; a JSON-ready record of what happened."""
    t_wall = time.perf_counter()
    t_cpu = time.process_time()
    s = task.settings
    scenario = load_active_scenario(s.scenario)
    source = scenario.sources[0]
    isotope = source.isotope.name
    start = random_start(s, scenario, task.trial)
    rng = np.random.default_rng(seed_sequence(s.seed, task.trial, _mode_key(task.mode)))
    mapping = MappingSensor(
        scenario.world(),
        scenario.bounds,
        [isotope],
        rng,
        s.voxel_m,
        s.imaging,
        s.extraction,
        s.estimator,
        alpha_mode=s.alpha_mode,
    )
    sensor = ActiveSensor(mapping, isotope, s.dwell)
    config = mission_config(s, scenario, task.mode)
    speed = scenario.robot.speed if scenario.robot is not None else 0.5
    robot = StraightLineRobot(start, speed=speed, planar=config.planar)
    mount = pose_from_xyz_rpy(scenario.camera_mount)
    mission = make_mission("single", PlannerSettings(single=config))
    result = run_mission(mission, robot, sensor, camera_mount=mount)
    err = result.error_m(source.position)
    state = result.state
    record = {
        "mode": task.mode,
        "trial": task.trial,
        "start": [float(v) for v in start],
        "source": [float(v) for v in source.position],
        "stop_reason": result.stop_reason,
        "success": result.stop_reason == StopReason.CONVERGED,
        "waypoints": int(state["waypoints"]),
        "error_cm": float(err * 100.0) if math.isfinite(err) else None,
        "dwell_min": float(state["dwell_s"]) / 60.0,
        "distance_m": float(state["distance_m"]),
        "paper_distance_m": paper_distance(
            task.mode,
            int(state["waypoints"]),
            [d.step.step_m for d in result.decisions if d.step is not None],
        ),
        "start_distance_m": float(np.linalg.norm(start - source.position)),
        "elapsed_min": float(state["elapsed_s"]) / 60.0,
        "spread_m": float(state["spread_m"]) if math.isfinite(state["spread_m"]) else None,
        "wall_s": time.perf_counter() - t_wall,
        "cpu_s": time.process_time() - t_cpu,
    }
    if s.keep_trajectory:
        record["trajectory"] = [[float(v) for v in p] for p in result.waypoints]
        record["dwell_s"] = [round(r.end - r.start, 3) for r in sensor.log]
        record["cones"] = [int(r.cones) for r in sensor.log]
        record["spreads"] = [None if not math.isfinite(r.spread_m) else round(r.spread_m, 4)
                             for r in sensor.log]  # fmt: skip
        record["steps"] = [
            None if d.step is None else round(d.step.step_m, 4) for d in result.decisions
        ]
        est = result.estimate
        record["estimate"] = None if est is None else [float(v) for v in est.position]
    return record


# --- summary ---------------------------------------------------------------------------------

METRICS = (
    "waypoints",
    "error_cm",
    "dwell_min",
    "distance_m",
    "paper_distance_m",
    "start_distance_m",
)


def _mean_std(values: list[float]) -> tuple[float | None, float | None]:
    v = [x for x in values if x is not None]
    if not v:
        return None, None
    return float(np.mean(v)), float(np.std(v, ddof=1)) if len(v) > 1 else 0.0


def summarize_mode(records: list[dict]) -> dict:
    """DESIGN.md s.6 figures of one mode: means and stds over the successful trials (as the
    paper's table), plus the same over all trials and the stop reasons."""
    ok = [r for r in records if r["success"]]
    out: dict = {"trials": len(records), "successes": len(ok)}
    out["success_rate"] = len(ok) / len(records) if records else None
    for m in METRICS:
        out[f"{m}_mean"], out[f"{m}_std"] = _mean_std([r.get(m) for r in ok])
    out["all_trials"] = {}
    for m in METRICS:
        mean, std = _mean_std([r.get(m) for r in records])
        out["all_trials"][f"{m}_mean"], out["all_trials"][f"{m}_std"] = mean, std
    reasons: dict[str, int] = {}
    for r in records:
        reasons[r["stop_reason"]] = reasons.get(r["stop_reason"], 0) + 1
    out["stop_reasons"] = reasons
    far = [r for r in ok if r["error_cm"] is not None and r["error_cm"] > 50.0]
    out["converged_farther_than_50cm"] = len(far)
    out["wall_s_mean"] = float(np.mean([r["wall_s"] for r in records])) if records else None
    out["cpu_s_mean"] = float(np.mean([r["cpu_s"] for r in records])) if records else None
    return out


def summarize(records: list[dict], modes: list[str]) -> dict:
    return {"modes": {m: summarize_mode([r for r in records if r["mode"] == m]) for m in modes}}


def _fmt(mean: float | None, std: float | None, digits: int = 2) -> str:
    if mean is None:
        return "-"
    return f"{mean:.{digits}f} ({std:.{digits}f})"


def mode_label(mode: str) -> str:
    return "Adaptive" if mode == "adaptive" else f"{mode} m"


def markdown_table(summary: dict, paper: bool = True) -> str:
    """The paper's Table II layout; with ``paper`` each cell reads 'ours / paper'."""
    modes = list(summary["modes"])
    head = "| Step Sizes | " + " | ".join(mode_label(m) for m in modes) + " |"
    lines = [head, "|---|" + "---|" * len(modes)]

    def cell(m: str, key: str) -> str:
        s = summary["modes"][m]
        p = PAPER_TABLE2.get(m) if paper else None
        if key == "success_rate":
            ours = "-" if s["success_rate"] is None else f"{100 * s['success_rate']:.0f}%"
            theirs = f"{100 * p['success_rate']:.0f}%" if p else None
        else:
            ours = _fmt(s.get(f"{key}_mean"), s.get(f"{key}_std"))
            # The paper prints one distance; it is compared with both of ours.
            pk = "distance_m" if key == "paper_distance_m" else key
            theirs = f"{p[pk][0]:.2f} ({p[pk][1]:.2f})" if p and pk in p else None
        return ours if theirs is None else f"{ours} / {theirs}"

    rows = [
        ("Rate of success", "success_rate"),
        ("# Waypoints µ (σ)", "waypoints"),
        ("Localization error, cm µ (σ)", "error_cm"),
        ("Total dwell time, min µ (σ)", "dwell_min"),
        ("Distance traveled (path length), m µ (σ)", "distance_m"),
        ("Distance, paper's convention (waypoints - 1) x step / 2, m µ (σ)", "paper_distance_m"),
        ("Start distance from the source, m µ (σ)", "start_distance_m"),
    ]
    for label, key in rows:
        lines.append(f"| {label} | " + " | ".join(cell(m, key) for m in modes) + " |")
    return "\n".join(lines) + "\n"


def paired_markdown(records: list[dict], modes: list[str]) -> str:
    """Adaptive against each fixed step, trial by trial (the trials where both converged)."""
    ada = {r["trial"]: r for r in records if r["mode"] == "adaptive" and r["success"]}
    lines = [
        "| fixed step | trials both converged | adaptive dwelt less in | dwell difference, min "
        "(± s.e.) | adaptive drove less in | path difference, m (± s.e.) |",
        "|---|---|---|---|---|---|",
    ]
    for m in (m for m in modes if m != "adaptive"):
        both = [(ada[r["trial"]], r) for r in records
                if r["mode"] == m and r["success"] and r["trial"] in ada]  # fmt: skip
        if len(both) < 2:
            continue
        cells = [f"{mode_label(m)}", str(len(both))]
        for key in ("dwell_min", "distance_m"):
            d = np.array([a[key] - f[key] for a, f in both])
            se = float(np.std(d, ddof=1) / math.sqrt(len(d)))
            cells += [str(int((d < 0).sum())), f"{d.mean():+.2f} ± {se:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def mode_notes(records: list[dict], modes: list[str]) -> str:
    """One line per mode: stop reasons, error median and max, CPU and wall per trial."""
    out = []
    for m in modes:
        recs = [r for r in records if r["mode"] == m]
        if not recs:
            continue
        s = summarize_mode(recs)
        errs = [r["error_cm"] for r in recs if r["success"] and r["error_cm"] is not None]
        err = f"error median {np.median(errs):.2f} cm, max {max(errs):.2f} cm; " if errs else ""
        out.append(f"- {mode_label(m)}: stop reasons {s['stop_reasons']}; {err}mean CPU per "
                   f"trial {s['cpu_s_mean']:.1f} s (wall {s['wall_s_mean']:.0f} s)")  # fmt: skip
    return "\n".join(out) + "\n"


def warmup() -> None:
    """Compile / load every numba kernel a trial uses (camera, cones, MLEM, map projection),
    outside any timed trial, on a small world."""
    from gamma_loc.geometry import make_pose
    from gamma_loc.sim.world import PointSource, World

    world = World([PointSource("Cs-137", 1.0e7, np.array([1.5, 1.5, 1.5]))], background_cps=5.0)
    bounds = np.array([[0.0, 0.0, 0.0], [3.0, 3.0, 3.0]])
    mapping = MappingSensor(world, bounds, ["Cs-137"], np.random.default_rng(0))
    sensor = ActiveSensor(mapping, "Cs-137", DwellPolicy(min_cones=20, chunk_s=2.0))
    for p in ([0.5, 0.5, 0.5], [2.5, 0.5, 1.0]):
        sensor.dwell(make_pose(np.array(p)), 0.0)
