"""Imaging performance against the Monte Carlo camera.

    python -m gamma_loc.eval.studies.imaging_report

Prints (or with ``--json`` dumps) the numbers quoted in docs/imaging.md: peak errors over 24
directions (100 uCi Cs-137 at 2 m, 300 s), the image FWHM at several iteration counts, the ARM
(angular resolution measure) FWHM of the cones, the sequencing accuracy against the true
interaction order, two-source and two-isotope results, and the sensitivity model's deviation.
Deterministic (fixed seeds); takes about a minute on two cores.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time

import numpy as np

from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.neighbours import side_neighbour_groups
from gamma_loc.imaging.peaks import fwhm_deg
from gamma_loc.imaging.pipeline import image_cones, image_dwell
from gamma_loc.imaging.selection import window_for_isotope
from gamma_loc.imaging.sensitivity import interaction_area_m2
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.listmode import event_slices

UCI = 3.7e4


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _sep(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(_unit(a) @ _unit(b), -1.0, 1.0))))


def sphere_directions() -> np.ndarray:
    d = [s * v for v in np.eye(3) for s in (1.0, -1.0)]
    d += [_unit(s) for s in itertools.product((1.0, -1.0), repeat=3)]
    d += [_unit([a, b, 0.0]) for a, b in itertools.product((1.0, -1.0), repeat=2)]
    d += [_unit(v) for v in np.random.default_rng(7).normal(size=(6, 3))]
    return np.array(d)


def _sim(sources, duration, seed, air=True):
    from gamma_loc.sim.camera import CameraSimulator
    from gamma_loc.sim.world import World

    world = World(sources=sources) if air else World(sources=sources, air=None)
    return CameraSimulator(world, seed).simulate(np.eye(4), duration)


def histogram_fwhm(values_deg: np.ndarray, lo: float = -60.0, hi: float = 60.0) -> float:
    """FWHM of a distribution from a 1-deg histogram smoothed over 3 bins."""
    h, edges = np.histogram(values_deg, bins=np.arange(lo, hi + 1.0, 1.0))
    h = np.convolve(h, np.ones(3) / 3.0, mode="same")
    k = int(np.argmax(h))
    half = h[k] / 2.0
    left = k
    while left > 0 and h[left] > half:
        left -= 1
    right = k
    while right < h.size - 1 and h[right] > half:
        right += 1
    return float(edges[right] - edges[left])


def correct_order(hits, truth, cones, config: ImagingConfig | None = None) -> np.ndarray:
    """Cones whose first two interactions are the true first two; side-neighbour pixels the
    imaging merges (imaging.neighbours) count as one interaction."""
    config = config or ImagingConfig()
    starts, _ = event_slices(hits)
    order = truth[cones.event]["order"]
    group = side_neighbour_groups(hits, config.pixel_pitch_m, config.neighbour_merge_dz_m)
    g = np.where(order >= 0, group[starts[cones.event][:, None] + np.maximum(order, 0)], -1)
    later = (g != g[:, :1]) & (g >= 0)
    second = np.where(later.any(axis=1), g[np.arange(g.shape[0]), np.argmax(later, axis=1)], -1)
    return (group[cones.first_hit] == g[:, 0]) & (group[cones.second_hit] == second)


def main(argv: list[str] | None = None) -> int:
    from gamma_loc.sim.world import PointSource

    parser = argparse.ArgumentParser(prog="python -m gamma_loc.eval.studies.imaging_report")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    config = ImagingConfig()
    grid = SkyGrid.from_resolution(config.resolution_deg)
    omega = grid.solid_angles.reshape(grid.shape)
    out: dict = {}
    t_start = time.perf_counter()

    # 1. 24 directions, 100 uCi Cs-137 at 2 m, 300 s
    errors, widths, cones_n, widths_it = [], [], [], {10: [], 30: [], 100: []}
    for k, d in enumerate(sphere_directions()):
        hits, _ = _sim([PointSource("Cs-137", 100 * UCI, 2.0 * d)], 300.0, 100 + k)
        res = image_dwell(hits, "Cs-137", grid, config)
        errors.append(_sep(res.peaks[0].direction, d))
        widths.append(fwhm_deg(res.density * omega, grid, res.peaks[0].direction))
        cones_n.append(res.cones)
        if k % 4 == 0:  # iteration dependence on a subset
            for it in widths_it:
                r = image_cones(res.cone_set, res.window, grid, config.with_(iterations=it))
                widths_it[it].append(fwhm_deg(r.density * omega, grid, r.peaks[0].direction))
    out["directions"] = {
        "n": len(errors),
        "peak_error_deg_max": round(max(errors), 2),
        "peak_error_deg_mean": round(float(np.mean(errors)), 2),
        "cones_mean": round(float(np.mean(cones_n)), 1),
        "image_fwhm_deg_median_30it": round(float(np.median(widths)), 2),
        "image_fwhm_deg_range_30it": [round(min(widths), 2), round(max(widths), 2)],
        "image_fwhm_deg_median_by_iterations": {
            str(k): round(float(np.median(v)), 2) for k, v in widths_it.items()
        },
    }

    # 2. ARM and sequencing (500 uCi Cs-137 at 1 m for statistics; Co-60 too)
    seq = {}
    for iso, seed in (("Cs-137", 5), ("Co-60", 6)):
        d = _unit([0.6, 0.3, 0.74])
        hits, truth = _sim([PointSource(iso, 500 * UCI, 1.0 * d)], 120.0, seed)
        window = window_for_isotope(iso, config)
        entry = {}
        for rule in ("likelihood", "largest_first"):
            cones, _ = build_cones(hits, window, config.with_(sequencing=rule))
            ok = correct_order(hits, truth, cones)
            entry[rule] = {
                "cones": len(cones),
                "correct": round(float(ok.mean()), 3),
                "correct_2_hits": round(float(ok[cones.hits == 2].mean()), 3),
                "correct_3plus_hits": round(float(ok[cones.hits >= 3].mean()), 3),
                "full_energy": round(float(truth["full_energy"][cones.event].mean()), 3),
            }
            if rule == "likelihood":
                dirs = truth["direction"][cones.event]
                geo = np.arccos(np.clip(np.einsum("ij,ij->i", cones.axis, dirs), -1, 1))
                arm = np.degrees(geo - cones.theta)
                entry["arm_fwhm_deg_all"] = round(histogram_fwhm(arm), 1)
                entry["arm_fwhm_deg_correctly_sequenced"] = round(histogram_fwhm(arm[ok]), 1)
                entry["cone_sigma_deg_median"] = round(
                    float(np.degrees(np.median(cones.sigma))), 2
                )
        seq[iso] = entry
    out["sequencing_and_arm"] = seq

    # 3. two equal Cs-137 sources 90 deg apart, and Cs-137 + Co-60
    d1 = _unit([1.0, 0.2, 0.3])
    d2 = _unit(np.cross(d1, [0.0, 0.0, 1.0]))
    two = []
    for seed in range(51, 56):
        hits, _ = _sim([PointSource("Cs-137", 100 * UCI, 2.0 * d) for d in (d1, d2)], 300.0, seed)
        res = image_dwell(hits, "Cs-137", grid, config)
        top = res.peaks[:2]
        errs = [min(_sep(p.direction, d) for p in top) for d in (d1, d2)] if len(top) == 2 else []
        two.append({"peaks": len(res.peaks), "errors_deg": [round(e, 2) for e in errs]})
    out["two_sources_90deg"] = two
    d_cs, d_co = _unit([1.0, -0.5, 0.3]), _unit([-0.5, 0.5, -0.6])
    mixed = []
    for seed in range(61, 64):
        sources = [
            PointSource("Cs-137", 100 * UCI, 2 * d_cs),
            PointSource("Co-60", 100 * UCI, 2 * d_co),
        ]
        hits, _ = _sim(sources, 300.0, seed)
        entry = {}
        for iso, d in (("Cs-137", d_cs), ("Co-60", d_co)):
            res = image_dwell(hits, iso, grid, config)
            entry[iso] = round(_sep(res.peaks[0].direction, d), 2)
        mixed.append(entry)
    out["cs137_plus_co60_errors_deg"] = mixed

    # 4. sensitivity model vs Monte Carlo imaged-event counts (far field)
    dirs = np.array([_unit(v) for v in ([0, 0, 1], [0, 0, -1], [1, 0, 0], [1, 1, 0], [1, 1, 1],
                                        [1, -2, 0.5], [-0.3, 0.2, -1])])  # fmt: skip
    window = window_for_isotope("Cs-137", config)
    counts = []
    for k, d in enumerate(dirs):
        hits, _ = _sim([PointSource("Cs-137", 3.7e9, 5.0 * d)], 12.0, 20 + k, air=False)
        counts.append(len(build_cones(hits, window, config)[0]))
    counts = np.array(counts, float)
    model = interaction_area_m2(dirs, 661.657)
    ratio = (counts / counts.mean()) / (model / model.mean())
    out["sensitivity_max_relative_deviation"] = round(float(np.max(np.abs(ratio - 1))), 3)
    out["seconds"] = round(time.perf_counter() - t_start, 1)

    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for key, value in out.items():
            print(f"{key}: {json.dumps(value)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
