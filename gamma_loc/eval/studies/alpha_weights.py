"""Compare the two readings of Algorithm 1's weights on Monte Carlo dwells.

    python -m gamma_loc.eval.studies.alpha_weights [--seeds N]

The 5 x 4 x 3 m room, one 100 uCi Cs-137 source, 4 one-minute dwells along a straight path
(x = 1..4 m, y = 0.8 m); "low": source at (2.6, 2.1, 1.1), camera 0.5 m high; "high": source at
(2.6, 1.6, 2.6), camera 0.4 m high (steep elevations). Both readings map the *same* dwells;
printed: localization error of the most confident estimate per seed, mean and max.
"""

from __future__ import annotations

import argparse

import numpy as np

from gamma_loc.geometry import make_pose
from gamma_loc.imaging.pipeline import image_dwell, to_dwell_image
from gamma_loc.mapping.occupancy.algorithm1 import ALPHA_MODES
from gamma_loc.mapping.occupancy.radiation_map import RadiationMap
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World

ROOM = np.array([[0.0, 0.0, 0.0], [5.0, 4.0, 3.0]])
GEOMETRIES = {"low": (np.array([2.6, 2.1, 1.1]), 0.5), "high": (np.array([2.6, 1.6, 2.6]), 0.4)}


def simulate_dwells(source: np.ndarray, camera_z: float, seed: int) -> list:
    world = World(sources=[PointSource("Cs-137", 100.0 * UCI_TO_BQ, source)], background_cps=5.0)
    sim = CameraSimulator(world, seed)
    out, t0 = [], 0.0
    for n, x in enumerate((1.0, 2.0, 3.0, 4.0)):
        pose = make_pose([x, 0.8, camera_z])
        hits, _ = sim.simulate(pose, 60.0, t0)
        out.append(to_dwell_image(image_dwell(hits, "Cs-137"), n, t0, t0 + 60.0, pose))
        t0 += 80.0
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gamma_loc.eval.studies.alpha_weights")
    parser.add_argument("--seeds", type=int, default=6)
    args = parser.parse_args(argv)
    for geo, (source, z) in GEOMETRIES.items():
        runs = [
            simulate_dwells(source, z, 100 * (geo == "high") + s) for s in range(1, 1 + args.seeds)
        ]
        for mode in ALPHA_MODES:
            errs = []
            for dwells in runs:
                rmap = RadiationMap(ROOM, 0.10, alpha_mode=mode)
                for d in dwells:
                    rmap.update(d)
                found = rmap.sources()
                errs.append(float(np.linalg.norm(found[0].position - source)) if found else np.inf)
            e = np.array(errs)
            print(
                f"{geo:4s} {mode:15s} errors m {np.round(e, 3).tolist()}  "
                f"mean {e.mean():.3f}  max {e.max():.3f}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
