"""Event rates and resolution of the simulated camera, as reported in docs/simulation.md.

    python -m gamma_loc.eval.studies.mc_rates [--duration S] [--seed N] [--json] [--png F]

For 100 uCi Cs-137 at 1 m (no background), face-on (source on the +z axis, seeing the 2 x 2 cm
face) and side-on (+x, seeing a 2 x 1.5 cm side): incident photons/s, all recorded events/s,
photopeak events/s (|E - 661.7| < 12 keV, about 1.5 FWHM), photopeak events with 2 or more hits
(the imageable Compton events), with exactly 2 hits, and the truth's full-energy 2+ events/s;
plus the all-event photopeak FWHM.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from gamma_loc.listmode import event_energies, event_slices
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.spectrum import peak_fwhm
from gamma_loc.sim.world import PointSource, World

CS137_KEV = 661.657
WINDOW_KEV = 12.0

GEOMETRIES = {"face-on": (0.0, 0.0, 1.0), "side-on": (1.0, 0.0, 0.0)}


def imaging_rates(
    direction, distance_m: float = 1.0, activity_uci: float = 100.0, duration_s: float = 2000.0,
    seed: int = 0,
) -> dict[str, float]:  # fmt: skip
    """Rates (1/s) of a Cs-137 source at ``distance_m`` along ``direction`` (camera frame)."""
    d = np.asarray(direction, float)
    position = distance_m * d / np.linalg.norm(d)
    world = World([PointSource("Cs-137", activity_uci * UCI_TO_BQ, position)])
    sim = CameraSimulator(world, seed)
    hits, truth = sim.simulate(np.eye(4), duration_s)
    e = event_energies(hits)
    _, n = event_slices(hits)
    peak = np.abs(e - CS137_KEV) < WINDOW_KEV
    gamma = truth["energy"] == CS137_KEV
    position_keV, fwhm = peak_fwhm(e, 630.0, 690.0)
    return {
        "incident_cps": sim.incident_rate(np.eye(4)),
        "events_cps": truth.size / duration_s,
        "photopeak_cps": peak.sum() / duration_s,
        "photopeak_2plus_cps": (peak & (n >= 2)).sum() / duration_s,
        "photopeak_2_cps": (peak & (n == 2)).sum() / duration_s,
        "photopeak_3plus_cps": (peak & (n >= 3)).sum() / duration_s,
        "full_energy_2plus_cps": (gamma & truth["full_energy"] & (n >= 2)).sum() / duration_s,
        "peak_keV": position_keV,
        "fwhm_percent": 100.0 * fwhm / CS137_KEV,
    } | {"_energies": e, "_multiplicity": n}


def plot_spectrum(energies: np.ndarray, multiplicity: np.ndarray, path: str, duration_s: float):
    """Event-energy spectrum, all events and 2+-hit events, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bins = np.arange(0.0, 720.0, 2.0)
    fig, ax = plt.subplots(figsize=(7, 4))
    for sel, label in ((multiplicity >= 1, "all events"), (multiplicity >= 2, "2+ hits")):
        h, _ = np.histogram(energies[sel], bins=bins)
        ax.step(bins[:-1], h / duration_s / 2.0, where="post", label=label)
    ax.axvline(477.3, ls=":", c="grey", label="Compton edge 477 keV")
    ax.set_yscale("log")
    ax.set_xlabel("event energy (keV)")
    ax.set_ylabel("events / s / keV")
    ax.set_title("Simulated Polaris-H, 100 uCi Cs-137 at 1 m, face-on")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m gamma_loc.eval.studies.mc_rates", description=__doc__
    )
    parser.add_argument("--duration", type=float, default=2000.0, help="simulated seconds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--png", help="also plot the face-on spectrum to this PNG file")
    args = parser.parse_args(argv)
    results = {
        name: imaging_rates(direction, duration_s=args.duration, seed=args.seed + k)
        for k, (name, direction) in enumerate(GEOMETRIES.items())
    }
    spectra = {name: (r.pop("_energies"), r.pop("_multiplicity")) for name, r in results.items()}
    if args.png:
        plot_spectrum(*spectra["face-on"], args.png, args.duration)
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    keys = list(next(iter(results.values())))
    print(f"{'100 uCi Cs-137 at 1 m':<24}" + "".join(f"{name:>12}" for name in results))
    for key in keys:
        print(f"{key:<24}" + "".join(f"{r[key]:>12.3f}" for r in results.values()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
