"""Table I: passive mapping along fixed paths, our map against the count-based baseline.

A *trial* of a test (one ``config/scenarios/table1_*.yaml``) simulates every dwell of the path
with the Monte Carlo camera, images it once per isotope present (:mod:`gamma_loc.imaging`),
feeds the images to the map (Algorithm 1) and the window counts of the very same dwells to the
baseline's particle filters (one per isotope, initialised with the isotope's true strength(s)).
At the end both sets of estimates are paired with the true sources
(:mod:`gamma_loc.eval.matching`). The robot drives between dwells at the scenario's speed; the
camera only records while it stands (1-minute dwells, Table I).

Seeds: test ``name``, trial ``i``: camera ``SeedSequence([seed, crc32(name), i, 0])``, baseline
``SeedSequence([seed, crc32(name), i, 1])``; independent of ``--jobs`` and of the other tests.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass, field

import numpy as np

from gamma_loc.baseline.calibration import calibrate_count_model
from gamma_loc.baseline.count_model import CountModel
from gamma_loc.baseline.particle_filter import CountParticleFilter, FilterConfig
from gamma_loc.estimation.update import UpdateConfig
from gamma_loc.eval.campaign import seed_sequence
from gamma_loc.eval.matching import match_isotope, mean_error
from gamma_loc.eval.scenarios import PassiveTest, load_passive_test
from gamma_loc.eval.sensor import ExtractionSettings, MappingSensor, window_counts
from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.pipeline import resolve_window
from gamma_loc.mapping.estimate import EstimatorSettings, SourceFitter
from gamma_loc.mapping.occupancy.algorithm1 import DEFAULT_ALPHA_MODE

DEFAULT_TESTS = ("table1_1sm", "table1_2sm", "table1_3sm", "table1_4lg")

# The paper's Table I: test -> [(isotope, uCi, baseline, experiment, simulation)] (metres).
PAPER_TABLE1: dict[str, list[tuple[str, float, float, float, float]]] = {
    "1-SM": [("Na-22", 61.28, 0.471, 0.034, 0.034)],
    "2-SM": [("Na-22", 61.28, 0.528, 0.096, 0.031)],
    "3-SM": [
        ("Cs-137", 100.0, 0.431, 0.055, 0.053),
        ("Na-22", 61.28, 0.560, 0.120, 0.037),
        ("Co-60", 48.60, 0.516, 0.105, 0.089),
        ("Ba-133", 82.11, 0.970, 0.228, 0.110),
    ],
    "4-LG": [
        ("Cs-137", 27.24, 3.796, 0.2621, 0.0632),
        ("Cs-137", 100.0, 2.608, 1.055, 1.1859),
        ("Na-22", 61.28, 0.769, 0.490, 0.584),
        ("Co-60", 48.60, 0.552, 0.188, 0.048),
    ],
}
PAPER_PATHS = {"1-SM": "Straight (6)", "2-SM": "Straight (6)", "3-SM": "Lawnmower (11)",
               "4-LG": "Coverage (10)"}  # fmt: skip


# Table I thresholds each isotope's map at half its maximum: in a cluttered room most dwells do
# not see a given source, so the moving average stays below the mapper node's absolute 0.5 (the
# node's rule is scored too, as ``error_m_node_rule``).
TABLE1_EXTRACTION = ExtractionSettings(threshold_of_max=0.5)
NODE_EXTRACTION = ExtractionSettings()
# Table I fits once, at the end: with a discovery scan (a weak Cs-137 of 4-LG that the map
# merges into the strong one is found by it, not by the map's components) and, without scene
# knowledge, per-dwell transmission factors (a dwell blocked by clutter is not read as
# distance: gamma_loc.estimation.dwell_factors)
TABLE1_ESTIMATOR = EstimatorSettings(
    update=UpdateConfig(discover_spacing_m=1.0, dwell_factors=True)
)
# with the scene's boxes in the model the factors are not needed (the boxes explain the deficit);
# the plain model (neither) is scored beside both
PLAIN_UPDATE = UpdateConfig(discover_spacing_m=1.0)


@dataclass(frozen=True)
class PassiveSettings:
    seed: int = 0
    voxel_m: float = 0.10  # the paper
    imaging: ImagingConfig = field(default_factory=ImagingConfig)
    extraction: ExtractionSettings = TABLE1_EXTRACTION
    baseline: FilterConfig = field(default_factory=FilterConfig)  # 1000 particles, 5 m
    alpha_mode: str = DEFAULT_ALPHA_MODE  # Algorithm 1 weights (docs/mapping.md)


@dataclass(frozen=True)
class PassiveTask:
    file: str
    trial: int
    settings: PassiveSettings
    models: dict[str, CountModel]  # the baseline's count model per isotope (calibrated once)


def _counter(isotope: str, config: ImagingConfig):
    window = resolve_window(isotope, config)

    def count(hits: np.ndarray) -> int:
        return window_counts(hits, window, config)

    return count


def calibrate_models(
    tests: list[PassiveTest], config: ImagingConfig
) -> dict[tuple[str, float], CountModel]:
    """One count model per (isotope, background rate) over the tests (a few seconds each)."""
    out: dict[tuple[str, float], CountModel] = {}
    for t in tests:
        for iso in t.isotopes:
            key = (iso, float(t.world.background_cps))
            if key not in out:
                out[key] = calibrate_count_model(iso, _counter(iso, config), key[1])
    return out


def _test_key(name: str) -> int:
    return zlib.crc32(name.encode())


def _other_fit(sensor: MappingSensor, test: PassiveTest, iso: str, components, scene: bool):
    """The same fit without the per-dwell factors, with the scenario's obstacles in the model
    (``scene``: the known-scene figure) or without (the plain model)."""
    store = sensor.listmode[iso]
    if not store.n or not components:
        return []
    boxes = tuple(test.world.obstacles) if scene else ()
    fitter = SourceFitter(test.bounds, EstimatorSettings(update=PLAIN_UPDATE, obstacles=boxes))
    seeds = np.array([c.position for c in components]).reshape(-1, 3)
    fitter.fit(store.data(), seeds, iso)
    return fitter.estimates(iso)


def run_passive_trial(task: PassiveTask) -> dict:
    """Our map and the baseline on one simulated run of a Table I test."""
    t_wall = time.perf_counter()
    t_cpu = time.process_time()
    test = load_passive_test(task.file)
    s = task.settings
    key = _test_key(test.name)
    cam_rng = np.random.default_rng(seed_sequence(s.seed, key, task.trial, 0))
    pf_rng = np.random.default_rng(seed_sequence(s.seed, key, task.trial, 1))
    sensor = MappingSensor(
        test.world,
        test.bounds,
        test.isotopes,
        cam_rng,
        s.voxel_m,
        s.imaging,
        s.extraction,
        TABLE1_ESTIMATOR,
        alpha_mode=s.alpha_mode,
    )
    filters = {}
    for iso in test.isotopes:
        strengths = [src.activity_bq for src in test.sources if src.isotope == iso]
        filters[iso] = CountParticleFilter(
            test.bounds, strengths, task.models[iso], s.baseline, pf_rng
        )
    speed = 0.5
    t = 0.0
    dwells = []
    poses = test.camera_poses()
    for k, pose in enumerate(poses):
        if k:
            t += float(np.linalg.norm(pose[:3, 3] - poses[k - 1][:3, 3])) / speed
        hits = sensor.record(pose, test.dwell_s, t)
        results = {}
        for iso in test.isotopes:
            cones, sel = build_cones(hits, sensor.windows[iso], sensor.imaging)
            results[iso] = sensor.image(iso, cones, sel)
        sensor.map_dwell(results, pose, t, t + test.dwell_s)
        for iso, res in results.items():
            filters[iso].update(pose[:3, 3], res.counts, test.dwell_s)
        dwells.append({iso: {"counts": r.counts, "cones": r.cones} for iso, r in results.items()})
        t += test.dwell_s

    sources_out: list[dict] = [{} for _ in test.sources]
    extra = {"ours": 0, "baseline": 0}
    for iso in test.isotopes:
        idx = [i for i, src in enumerate(test.sources) if src.isotope == iso]
        truth = np.array([test.sources[i].position for i in idx])
        ours = sensor.sources(iso)  # the fit, no scene knowledge
        node = sensor.sources(iso, NODE_EXTRACTION)
        components = sensor.map_sources(iso)
        scene = _other_fit(sensor, test, iso, components, scene=True)
        plain = _other_fit(sensor, test, iso, components, scene=False)
        base = filters[iso].estimates(iso)
        extra["ours"] += max(0, len(ours) - len(idx))
        extra["baseline"] += max(0, len(base) - len(idx))
        matches = [
            match_isotope(truth, np.array([e.position for e in found]).reshape(-1, 3))
            for found in (ours, node, base, components, scene, plain)
        ]
        for m_o, m_n, m_b, m_c, m_s, m_p in zip(*matches, strict=True):
            i = idx[m_o.truth_index]
            src = test.sources[i]
            o = None if m_o.estimate_index is None else ours[m_o.estimate_index]
            b = None if m_b.estimate_index is None else base[m_b.estimate_index]
            sources_out[i] = {
                "isotope": iso,
                "activity_uCi": src.activity_uci,
                "position": [float(v) for v in src.position],
                "error_m": m_o.error_m,
                "baseline_error_m": m_b.error_m,
                "error_m_node_rule": m_n.error_m,
                "error_m_map": m_c.error_m,  # the paper's estimate: the map's component
                "error_m_known_scene": m_s.error_m,  # the fit with the scene's boxes
                "error_m_plain": m_p.error_m,  # the fit without factors or boxes
                "estimate": None if o is None else [float(v) for v in o.position],
                "spread_m": None if o is None else float(o.spread_m),
                "baseline_estimate": None if b is None else [float(v) for v in b.position],
            }
    return {
        "test": test.name,
        "file": test.file,
        "trial": task.trial,
        "path": test.path_name,
        "dwells": len(poses),
        "dwell_positions": [[float(v) for v in p[:3, 3]] for p in poses],
        "sources": sources_out,
        "extra_estimates": extra,
        "dwell_counts": dwells,
        "wall_s": time.perf_counter() - t_wall,
        "cpu_s": time.process_time() - t_cpu,
    }


# --- summary ---------------------------------------------------------------------------------


def _stats(values: list[float | None]) -> tuple[float | None, float | None, int]:
    v = [x for x in values if x is not None]
    if not v:
        return None, None, len(values)
    std = float(np.std(v, ddof=1)) if len(v) > 1 else 0.0
    return float(np.mean(v)), std, len(values) - len(v)


def summarize(records: list[dict]) -> dict:
    """DESIGN.md s.6 ``eval passive`` object: per test, per source, errors averaged over trials;
    ``mean_error_m`` is the mean over every source row of every test (as the paper's 0.26 m)."""
    tests: dict[str, dict] = {}
    for name in dict.fromkeys(r["test"] for r in records):
        runs = [r for r in records if r["test"] == name]
        paper = PAPER_TABLE1.get(name, [])
        rows = []
        for i, src in enumerate(runs[0]["sources"]):
            mean, std, missed = _stats([r["sources"][i]["error_m"] for r in runs])
            bmean, bstd, bmissed = _stats([r["sources"][i]["baseline_error_m"] for r in runs])
            nmean, _, nmissed = _stats([r["sources"][i]["error_m_node_rule"] for r in runs])
            cmean, _, cmissed = _stats([r["sources"][i].get("error_m_map") for r in runs])
            smean, _, smissed = _stats([r["sources"][i].get("error_m_known_scene") for r in runs])
            pmean, _, pmissed = _stats([r["sources"][i].get("error_m_plain") for r in runs])
            row = {
                "isotope": src["isotope"],
                "activity_uCi": src["activity_uCi"],
                "position": src["position"],
                "error_m": mean,
                "error_m_std": std,
                "missed": missed,
                "baseline_error_m": bmean,
                "baseline_error_m_std": bstd,
                "baseline_missed": bmissed,
                "error_m_node_rule": nmean,
                "node_rule_missed": nmissed,
                "error_m_map": cmean,
                "map_missed": cmissed,
                "error_m_known_scene": smean,
                "known_scene_missed": smissed,
                "error_m_plain": pmean,
                "plain_missed": pmissed,
            }
            if i < len(paper) and paper[i][0] == src["isotope"]:
                row["paper"] = {
                    "baseline_error_m": paper[i][2],
                    "experiment_error_m": paper[i][3],
                    "simulation_error_m": paper[i][4],
                }
            rows.append(row)
        ours = mean_error([r["error_m"] for r in rows])
        base = mean_error([r["baseline_error_m"] for r in rows])
        known = mean_error([r["error_m_known_scene"] for r in rows])
        tests[name] = {
            "known_scene_mean_error_m": known,
            "plain_mean_error_m": mean_error([r["error_m_plain"] for r in rows]),
            "path": runs[0]["path"],
            "dwells": runs[0]["dwells"],
            "trials": len(runs),
            "sources": rows,
            "mean_error_m": ours,
            "baseline_mean_error_m": base,
            "below_baseline": None if ours is None or base is None else ours < base,
        }
    all_rows = [row for t in tests.values() for row in t["sources"]]
    return {
        "tests": tests,
        "mean_error_m": mean_error([r["error_m"] for r in all_rows]),
        "baseline_mean_error_m": mean_error([r["baseline_error_m"] for r in all_rows]),
        "known_scene_mean_error_m": mean_error([r["error_m_known_scene"] for r in all_rows]),
        "map_mean_error_m": mean_error([r["error_m_map"] for r in all_rows]),
        "plain_mean_error_m": mean_error([r["error_m_plain"] for r in all_rows]),
        "missed": sum(r["missed"] for r in all_rows),
        "paper": {"mean_error_m": 0.263, "baseline_mean_error_m": 1.120},
    }


def _m(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def markdown_table(summary: dict) -> str:
    """Table I layout: ours (mean over trials) beside the paper's three columns."""
    lines = [
        "| Test | Path (dwells) | Source (µCi) | Baseline, ours | Fit, ours | "
        "Fit, known scene | Fit, plain model | Map component | "
        "Paper baseline / experiment / simulation |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, t in summary["tests"].items():
        for k, row in enumerate(t["sources"]):
            p = row.get("paper")
            paper = (
                f"{p['baseline_error_m']:.3f} / {p['experiment_error_m']:.3f} / "
                f"{p['simulation_error_m']:.3f}"
                if p
                else "-"
            )
            path = f"{t['path']} ({t['dwells']})" if k == 0 else ""
            miss = f" ({row['missed']} missed)" if row["missed"] else ""
            bmiss = f" ({row['baseline_missed']} missed)" if row["baseline_missed"] else ""
            lines.append(
                f"| {name if k == 0 else ''} | "
                f"{path} | "
                f"{row['isotope']} ({row['activity_uCi']:g}) | "
                f"{_m(row['baseline_error_m'])} ± {_m(row['baseline_error_m_std'])}{bmiss} | "
                f"{_m(row['error_m'])} ± {_m(row['error_m_std'])}{miss} | "
                f"{_m(row.get('error_m_known_scene'))} | {_m(row.get('error_m_plain'))} | "
                f"{_m(row.get('error_m_map'))} | {paper} |"
            )
    lines.append(
        f"| **mean** | | | {_m(summary['baseline_mean_error_m'])} | "
        f"{_m(summary['mean_error_m'])} | {_m(summary.get('known_scene_mean_error_m'))} | "
        f"{_m(summary.get('plain_mean_error_m'))} | "
        f"{_m(summary.get('map_mean_error_m'))} | "
        f"{summary['paper']['baseline_mean_error_m']:.3f} / "
        f"{summary['paper']['mean_error_m']:.3f} / - |"
    )
    return "\n".join(lines) + "\n"


def warmup() -> None:
    """Load the numba kernels a passive trial uses (imaging, map, camera)."""
    from gamma_loc.eval.active import warmup as active_warmup

    active_warmup()
