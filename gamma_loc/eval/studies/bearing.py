"""How many cones make a bearing: the image peak's direction error against the dwell length.

``python -m gamma_loc.eval.studies.bearing`` prints, for dwells that stop at N cones (the Table II
``DwellPolicy``) at several distances from the 500 uCi Cs-137 source of the Table II scenario,
the RMS, 90th percentile and largest angle between the imager's peak and the true direction, and
the mean dwell length. The Table II default (100 cones) is the smallest N whose RMS error stays
below the planner's bearing sigma (0.05 rad) at every distance.
"""

from __future__ import annotations

import argparse

import numpy as np

from gamma_loc.eval.sensor import ActiveSensor, DwellPolicy, MappingSensor
from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.sim.world import PointSource, World

SOURCE = np.array([7.5, 7.5, 7.5])
BOUNDS = np.array([[0.0, 0.0, 0.0], [15.0, 15.0, 15.0]])


def bearing_errors(cones: int, distance_m: float, n: int, seed: int) -> tuple[np.ndarray, float]:
    """Peak direction errors (deg) of ``n`` dwells to ``cones`` cones, and their mean length."""
    world = World([PointSource("Cs-137", 500 * 3.7e4, SOURCE)], background_cps=5.0)
    rng = np.random.default_rng([seed, cones, int(distance_m * 100)])
    mapping = MappingSensor(world, BOUNDS, ["Cs-137"], rng)
    sensor = ActiveSensor(mapping, "Cs-137", DwellPolicy(min_cones=cones))
    errors, lengths = [], []
    for _ in range(n):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        pose = make_pose(SOURCE + distance_m * u, rpy_to_matrix(0.0, 0.0, rng.uniform(-3, 3)))
        obs, _ = sensor.dwell(pose, 0.0)
        cos = float(np.clip(obs.peak_direction @ -u, -1.0, 1.0))
        errors.append(np.degrees(np.arccos(cos)))
        lengths.append(obs.duration)
    return np.array(errors), float(np.mean(lengths))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cones", type=int, nargs="+", default=[50, 100, 150])
    parser.add_argument("--distances", type=float, nargs="+", default=[2.5, 5.0, 8.0])
    parser.add_argument("--dwells", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print("| cones | distance m | RMS deg | p90 deg | max deg | mean dwell s |")
    print("|---|---|---|---|---|---|")
    for cones in args.cones:
        for d in args.distances:
            e, length = bearing_errors(cones, d, args.dwells, args.seed)
            rms = float(np.sqrt(np.mean(e**2)))
            print(f"| {cones} | {d:g} | {rms:.2f} | {np.percentile(e, 90):.2f} | {e.max():.1f} "
                  f"| {length:.0f} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
