"""Event rates and resolution of the simulated camera, as reported in docs/simulation.md.

    python -m gamma_loc.eval.studies.mc_rates [--duration S] [--seed N] [--json] [--png F]
        [--point-deposit] [--validation [--photons N]]

For 100 uCi Cs-137 at 1 m (no background), face-on (source on the +z axis, seeing the 2 x 2 cm
face) and side-on (+x, seeing a 2 x 1.5 cm side): incident photons/s, all recorded events/s,
photopeak events/s (|E - 661.7| < 12 keV, about 1.5 FWHM), photopeak events with 2 or more hits
(the imageable Compton events), with exactly 2 hits, and the truth's full-energy 2+ events/s;
plus the all-event photopeak FWHM. ``--point-deposit`` runs the camera without electron
transport (the old model).

``--validation``: the electron-transport validation table of docs/simulation.md, both models
side by side (and the camera with bremsstrahlung photons on), for a point source 1 m in front of
the 2 x 2 cm face at 661.7 and 1332.5 keV:
interacting and full-energy fractions (per photon entering the crystal), the share of
interacting photons with an electron escape, the pixel multiplicity of full-energy events
(1, 2, 3, >= 4 pixels and the mean; ``merged_*`` the same once the imaging merges side-neighbour
pixels within 1 mm in depth, gamma_loc.imaging.neighbours) and the continuum-to-peak ratio
(events from 30 keV to the peak window over events in the window, |E - E0| < max(12 keV,
1.8 % E0)).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.neighbours import side_neighbour_groups
from gamma_loc.listmode import event_energies, event_slices
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import (
    POINT_DEPOSIT,
    CameraSimulator,
    TransportOptions,
    simulate_point_source,
)
from gamma_loc.sim.spectrum import peak_fwhm
from gamma_loc.sim.world import PointSource, World

CS137_KEV = 661.657
WINDOW_KEV = 12.0

GEOMETRIES = {"face-on": (0.0, 0.0, 1.0), "side-on": (1.0, 0.0, 0.0)}


def imaging_rates(
    direction, distance_m: float = 1.0, activity_uci: float = 100.0, duration_s: float = 2000.0,
    seed: int = 0, transport: TransportOptions | None = None,
) -> dict[str, float]:  # fmt: skip
    """Rates (1/s) of a Cs-137 source at ``distance_m`` along ``direction`` (camera frame)."""
    d = np.asarray(direction, float)
    position = distance_m * d / np.linalg.norm(d)
    world = World([PointSource("Cs-137", activity_uci * UCI_TO_BQ, position)])
    sim = CameraSimulator(world, seed, transport=transport)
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


def _merged_multiplicity(hits: np.ndarray, n_events: int) -> np.ndarray:
    """Interactions per event once the imaging merges side-neighbour pixels (event ids 0..)."""
    config = ImagingConfig()
    group = side_neighbour_groups(hits, config.pixel_pitch_m, config.neighbour_merge_dz_m)
    heads = group == np.arange(hits.size)
    return np.bincount(hits["event"][heads], minlength=n_events).astype(np.int64)


def validation_row(energy_keV: float, n_photons: int, seed: int, transport) -> dict[str, float]:
    """The validation figures of one model at one energy (see the module docstring)."""
    hits, truth, stats = simulate_point_source(
        energy_keV, n_photons, [0.0, 0.0, 1.0], seed=seed, transport=transport
    )
    full = truth["full_energy"]
    mult = np.minimum(truth["n_hits"][full], 4)
    shares = np.bincount(mult, minlength=5)[1:] / max(int(full.sum()), 1)
    e = event_energies(hits)
    window = max(WINDOW_KEV, 0.018 * energy_keV)
    peak = np.count_nonzero(np.abs(e - energy_keV) < window)
    continuum = np.count_nonzero((e >= 30.0) & (e < energy_keV - window))
    entered = stats["entered"]
    merged = _merged_multiplicity(hits, truth.size)[full]
    merged_shares = np.bincount(np.minimum(merged, 4), minlength=5)[1:] / max(int(full.sum()), 1)
    return {
        "interacting": stats["interacted"] / entered,
        "full_energy": full.sum() / entered,
        "electron_escape": np.count_nonzero(truth["n_electron_escapes"]) / stats["interacted"],
        "mult_1": shares[0],
        "mult_2": shares[1],
        "mult_3": shares[2],
        "mult_4plus": shares[3],
        "mult_mean": float(truth["n_hits"][full].mean()),
        "merged_mult_1": merged_shares[0],
        "merged_mult_2": merged_shares[1],
        "merged_mult_3": merged_shares[2],
        "merged_mult_4plus": merged_shares[3],
        "merged_mult_mean": float(merged.mean()) if merged.size else 0.0,
        "continuum_to_peak": continuum / max(peak, 1),
        "full_energy_events": int(full.sum()),
    }


def validation_table(n_photons: int = 4_000_000, seed: int = 0) -> dict[str, dict]:
    """{"662 point": row, "662 electrons": row, "662 +brems": row, "1332 point": ...}: the
    point-deposit model, the default camera, and the camera with bremsstrahlung photons."""
    out = {}
    for k, energy in enumerate((CS137_KEV, 1332.492)):
        for name, transport in (
            ("point", POINT_DEPOSIT),
            ("electrons", TransportOptions()),
            ("+brems", TransportOptions(bremsstrahlung=True)),
        ):
            out[f"{energy:.0f} {name}"] = validation_row(energy, n_photons, seed + k, transport)
    return out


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
    parser.add_argument(
        "--point-deposit", action="store_true", help="electron transport off (the old model)"
    )
    parser.add_argument("--validation", action="store_true", help="the validation table")
    parser.add_argument("--photons", type=int, default=4_000_000, help="for --validation")
    args = parser.parse_args(argv)
    if args.validation:
        return _print_table(validation_table(args.photons, args.seed), args.json)
    transport = POINT_DEPOSIT if args.point_deposit else None
    results = {
        name: imaging_rates(
            direction, duration_s=args.duration, seed=args.seed + k, transport=transport
        )
        for k, (name, direction) in enumerate(GEOMETRIES.items())
    }
    spectra = {name: (r.pop("_energies"), r.pop("_multiplicity")) for name, r in results.items()}
    if args.png:
        plot_spectrum(*spectra["face-on"], args.png, args.duration)
    return _print_table(results, args.json, title="100 uCi Cs-137 at 1 m")


def _print_table(results: dict[str, dict], as_json: bool, title: str = "") -> int:
    if as_json:
        print(json.dumps(results, indent=2))
        return 0
    keys = list(next(iter(results.values())))
    width = max(12, *(len(name) + 2 for name in results))
    print(f"{title:<24}" + "".join(f"{name:>{width}}" for name in results))
    for key in keys:
        print(f"{key:<24}" + "".join(f"{r[key]:>{width}.4g}" for r in results.values()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
