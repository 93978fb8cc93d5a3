"""Compare the readings of Algorithm 1's weights on paired passive and active Monte Carlo runs.

    python -m gamma_loc.eval.studies.alpha_weights [--seeds N] [--active-trials N] [--jobs 2]

Every weighting (``ALPHA_MODES``) maps the *same* dwells (passive) or flies missions from the
same starts with the same camera streams (active), so the differences are paired.

Passive: the 5 x 4 x 3 m room, one 100 uCi Cs-137 source, 4 dwells along a straight path
(x = 1..4 m, y = 0.8 m); "low": source at (2.6, 2.1, 1.1), camera 0.5 m high; "high": source at
(2.6, 1.6, 2.6), camera 0.4 m high (steep elevations). Dwells either "equal" (60 s each: counts
and time weights are then nearly proportional) or "cones" (until 100 cones, as Table II dwells:
short near dwells, long far ones, where the readings differ). Printed: localization error of
the most confident estimate per seed, mean and max.

Active (``--active-trials N`` > 0): Table II missions (``gamma_loc.eval.active``, seed 0, trial
i's start shared by every weighting and mode) for each weighting; printed: success, waypoints,
error, dwell, path length per mode, and each weighting's paired difference from
``moving_average`` (mean and its standard error over the trials where both converged).
"""

from __future__ import annotations

import argparse

import numpy as np

from gamma_loc.geometry import make_pose
from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.pipeline import image_cones, image_dwell, resolve_window, to_dwell_image
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.listmode import concat
from gamma_loc.mapping.occupancy.algorithm1 import ALPHA_MODES
from gamma_loc.mapping.occupancy.radiation_map import RadiationMap
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World

ROOM = np.array([[0.0, 0.0, 0.0], [5.0, 4.0, 3.0]])
GEOMETRIES = {"low": (np.array([2.6, 2.1, 1.1]), 0.5), "high": (np.array([2.6, 1.6, 2.6]), 0.4)}
PATH_X = (1.0, 2.0, 3.0, 4.0)
CONES = 100  # the "cones" dwells: as Table II's DwellPolicy
CHUNK_S = 5.0


def _equal_dwell(sim: CameraSimulator, pose: np.ndarray, n: int, t0: float):
    hits, _ = sim.simulate(pose, 60.0, t0)
    return to_dwell_image(image_dwell(hits, "Cs-137"), n, t0, t0 + 60.0, pose), 60.0


def _cone_dwell(sim: CameraSimulator, pose: np.ndarray, n: int, t0: float):
    """Record in 5 s chunks until the Cs-137 window holds CONES cones (at most 300 s)."""
    config = ImagingConfig().validate()
    window = resolve_window("Cs-137", config)
    chunks, t = [], t0
    while t - t0 < 300.0:
        hits, _ = sim.simulate(pose, CHUNK_S, t)
        chunks.append(hits)
        t += CHUNK_S
        cones, sel = build_cones(concat(chunks), window, config)
        if len(cones) >= CONES:
            break
    res = image_cones(cones, window, SkyGrid.from_resolution(config.resolution_deg), config, sel)
    return to_dwell_image(res, n, t0, t, pose), t - t0


def simulate_dwells(source: np.ndarray, camera_z: float, seed: int, kind: str = "equal") -> list:
    world = World(sources=[PointSource("Cs-137", 100.0 * UCI_TO_BQ, source)], background_cps=5.0)
    sim = CameraSimulator(world, seed)
    dwell = _equal_dwell if kind == "equal" else _cone_dwell
    out, t0 = [], 0.0
    for n, x in enumerate(PATH_X):
        d, duration = dwell(sim, make_pose([x, 0.8, camera_z]), n, t0)
        out.append(d)
        t0 += duration + 20.0
    return out


def passive_study(seeds: int, kinds: tuple[str, ...] = ("equal", "cones")) -> None:
    for kind in kinds:
        for geo, (source, z) in GEOMETRIES.items():
            runs = [
                simulate_dwells(source, z, 100 * (geo == "high") + s, kind)
                for s in range(1, 1 + seeds)
            ]
            for mode in ALPHA_MODES:
                errs = []
                for dwells in runs:
                    rmap = RadiationMap(ROOM, 0.10, alpha_mode=mode)
                    for d in dwells:
                        rmap.update(d)
                    found = rmap.sources()
                    best = found[0].position if found else None
                    errs.append(np.inf if best is None else float(np.linalg.norm(best - source)))
                e = np.array(errs)
                print(
                    f"passive {kind:5s} {geo:4s} {mode:15s} errors m {np.round(e, 3).tolist()}  "
                    f"mean {e.mean():.3f}  max {e.max():.3f}",
                    flush=True,
                )


def paired_difference(a: list[dict], b: list[dict], key: str) -> tuple[float, float, int]:
    """Mean and standard error of b - a over trials where both converged (keyed by trial)."""
    ok_a = {r["trial"]: r[key] for r in a if r["success"] and r[key] is not None}
    ok_b = {r["trial"]: r[key] for r in b if r["success"] and r[key] is not None}
    common = sorted(set(ok_a) & set(ok_b))
    if not common:
        return float("nan"), float("nan"), 0
    d = np.array([ok_b[t] - ok_a[t] for t in common])
    se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0
    return float(d.mean()), se, len(d)


def active_study(
    trials: int, jobs: int, modes: list[str], seed: int = 0, save: str | None = None
) -> dict:
    """Paired Table II trials, interleaved (trial, mode, weighting) so that a partial run is
    paired too; with ``save`` every record is appended to that JSON-lines file as it finishes
    (with its ``alpha_mode``)."""
    import json

    from gamma_loc.eval import active
    from gamma_loc.eval.campaign import run_tasks

    settings = {
        w: active.ActiveSettings(seed=seed, alpha_mode=w, keep_trajectory=False)
        for w in ALPHA_MODES
    }
    tasks = [
        active.TrialTask(settings[w], m, i)
        for i in range(trials)
        for m in modes
        for w in ALPHA_MODES
    ]

    def keep(i: int, record: dict) -> None:
        if save is not None:
            with open(save, "a") as f:
                f.write(json.dumps({"alpha_mode": tasks[i].settings.alpha_mode, **record}) + "\n")

    done, timing = run_tasks(
        active.run_trial, tasks, jobs, active.warmup, "active weighting", on_result=keep
    )
    print(f"active: wall {timing.wall_s:.0f} s, CPU {timing.cpu_s:.0f} s on {jobs} worker(s)")
    records: dict[str, list[dict]] = {w: [] for w in ALPHA_MODES}
    for task, record in zip(tasks, done, strict=True):
        records[task.settings.alpha_mode].append(record)
    print_active(records, modes)
    return records


def load_records(path: str) -> dict[str, list[dict]]:
    """Records saved by ``active_study`` (a partial run included), by weighting."""
    import json

    records: dict[str, list[dict]] = {w: [] for w in ALPHA_MODES}
    with open(path) as f:
        for line in f:
            r = json.loads(line)
            records[r["alpha_mode"]].append(r)
    return records


def print_active(records: dict[str, list[dict]], modes: list[str]) -> None:
    """The paired comparison as a markdown table (docs/mapping.md)."""
    keys = ("waypoints", "error_cm", "dwell_min", "distance_m")
    print(
        "| mode | weighting | success | waypoints | error cm | dwell min | path m "
        "| paired d dwell min | d path m | d error cm |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for m in modes:
        ref = [r for r in records["moving_average"] if r["mode"] == m]
        for weighting, recs in records.items():
            mine = [r for r in recs if r["mode"] == m]
            ok = [r for r in mine if r["success"]]
            means = [f"{np.mean([r[k] for r in ok]):.2f}" if ok else "-" for k in keys]
            diffs = ["-", "-", "-"]
            if weighting != "moving_average":
                for j, k in enumerate(("dwell_min", "distance_m", "error_cm")):
                    mean, se, _pairs = paired_difference(ref, mine, k)
                    diffs[j] = f"{mean:+.2f} ± {se:.2f}"
            label = "adaptive" if m == "adaptive" else f"{m} m"
            cells = [label, f"`{weighting}`", f"{len(ok)}/{len(mine)}", *means, *diffs]
            print("| " + " | ".join(cells) + " |", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gamma_loc.eval.studies.alpha_weights")
    parser.add_argument("--seeds", type=int, default=6, help="passive seeds per geometry (6)")
    parser.add_argument("--passive", choices=("equal", "cones", "both", "none"), default="both")
    parser.add_argument("--active-trials", type=int, default=0, help="paired Table II trials")
    parser.add_argument("--modes", default="1,2,4,adaptive", help="active step modes")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--save", default=None, help="append active records to this JSONL")
    parser.add_argument("--report", default=None, help="print the comparison of a saved JSONL")
    args = parser.parse_args(argv)
    if args.report:
        from gamma_loc.eval.active import parse_modes

        print_active(load_records(args.report), parse_modes(args.modes))
        return 0
    if args.passive != "none":
        kinds = ("equal", "cones") if args.passive == "both" else (args.passive,)
        passive_study(args.seeds, kinds)
    if args.active_trials > 0:
        from gamma_loc.eval.active import parse_modes

        active_study(args.active_trials, args.jobs, parse_modes(args.modes), save=args.save)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
