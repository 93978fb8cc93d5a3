"""Photon transport in the crystal: narrow-beam attenuation, secondaries, samplers, the RNG,
and agreement of the numba kernel with the plain-numpy reference transport."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid
from scipy.stats import kstest

from gamma_loc.listmode import event_energies
from gamma_loc.physics.materials import get_material
from gamma_loc.sim import reference, rng
from gamma_loc.sim import transport as tr
from gamma_loc.sim.camera import (
    BOUNDING_RADIUS_M,
    CRYSTAL_HALF_M,
    POINT_DEPOSIT,
    RAYLEIGH_X0_PER_ANGSTROM,
    DetectorResponse,
    crystal_tables,
    simulate_beam,
)

CZT = get_material("CdZnTe")


@pytest.mark.parametrize(
    ("energy", "axis"),
    [(661.657, 2), (200.0, 2), (1332.492, 0)],
    ids=["662keV-1.5cm", "200keV-1.5cm", "1332keV-2cm"],
)
def test_narrow_beam_interaction_probability(energy, axis):
    # a pencil beam through the crystal centre along z (1.5 cm) or x (2.0 cm)
    origin = np.full(3, 3e-4)  # off the pixel boundaries, inside the central pixel
    origin[axis] = 0.05
    direction = np.zeros(3)
    direction[axis] = -1.0
    n = 200_000
    _, _, stats = simulate_beam(energy, n, origin, direction, seed=int(energy))
    length = 2 * CRYSTAL_HALF_M[axis]
    expected = 1.0 - np.exp(-CZT.linear_attenuation(energy)[0] * length)
    measured = stats["interacted"] / n
    assert stats["entered"] == n
    assert measured == pytest.approx(expected, rel=0.02)
    sigma = np.sqrt(expected * (1 - expected) / n)
    assert abs(measured - expected) < 5 * sigma


def test_energy_is_conserved_and_flags_are_consistent():
    hits, truth, _ = simulate_beam(1332.492, 50_000, [3e-4, 3e-4, 0.05], [0, 0, -1], seed=4)
    assert np.all(truth["deposited"] <= truth["energy"] + 1e-9)
    full = truth["full_energy"]
    np.testing.assert_allclose(truth["deposited"][full], truth["energy"][full], rtol=1e-9)
    assert np.all(hits["energy"] >= DetectorResponse().threshold_kev)
    assert np.all(np.abs(hits["z"]) <= CRYSTAL_HALF_M[2])
    # lateral positions are pixel centres
    pitch = 1.72e-3
    for c in ("x", "y"):
        k = hits[c] / pitch + 5
        np.testing.assert_allclose(k, np.round(k), atol=1e-9)
        assert k.min() >= 0 and k.max() <= 10


def _counts(e, lo, hi):
    return int(np.count_nonzero((e >= lo) & (e < hi)))


def test_pair_production_makes_escape_peaks():
    # 2614.5 keV (Tl-208): single and double escape peaks at 2103.5 and 1592.5 keV
    hits, _, _ = simulate_beam(2614.5, 150_000, [3e-4, 3e-4, 0.05], [0, 0, -1], seed=5)
    e = event_energies(hits)
    for peak in (2103.5, 1592.5):
        on = _counts(e, peak - 12, peak + 12)
        side = (_counts(e, peak - 60, peak - 36) + _counts(e, peak + 36, peak + 60)) / 2
        assert on > side + 5 * np.sqrt(side + 1), (peak, on, side)


def test_k_fluorescence_escape_peaks():
    # a beam hitting the face near its edge: Cd/Te K x-rays escape -> peaks 23-27 keV below 662
    hits, _, _ = simulate_beam(661.657, 150_000, [0.0095, 3e-4, 0.05], [0, 0, -1], seed=6)
    e = event_energies(hits)
    on = _counts(e, 630, 641)
    side = _counts(e, 600, 611)
    assert on > side + 5 * np.sqrt(side + 1), (on, side)


def test_rayleigh_sampler_matches_its_law():
    e, x0 = 200.0, RAYLEIGH_X0_PER_ANGSTROM
    lam = tr.HC_KEV_ANGSTROM / e
    c = np.linspace(-1, 1, 400_001)
    u = (1 - c) / (2 * lam**2 * x0**2)
    pdf = (1 + c**2) / 2 * (1 + u) ** -4
    cdf = cumulative_trapezoid(pdf, c, initial=0.0)
    cdf /= cdf[-1]
    s = tr.sample_rayleigh_many(e, x0, 100_000, 11)
    assert kstest(s, lambda x: np.interp(x, c, cdf)).pvalue > 1e-3
    # coherent scattering at 662 keV is a few degrees forward
    assert np.median(np.degrees(np.arccos(tr.sample_rayleigh_many(662.0, x0, 20_000, 3)))) < 5


def test_random_generator_is_uniform_and_normal():
    u = rng.uniforms(123, 200_000)
    assert u.min() >= 0.0 and u.max() < 1.0
    assert kstest(u, "uniform").pvalue > 1e-3
    assert kstest(rng.normals(321, 200_000), "norm").pvalue > 1e-3
    assert not np.array_equal(rng.uniforms(1, 10), rng.uniforms(2, 10))
    np.testing.assert_array_equal(rng.uniforms(5, 10), rng.uniforms(5, 10))


def test_kernel_agrees_with_numpy_reference():
    # the reference is the point-deposit model: compare with electron transport off
    n = 300_000
    src = np.array([0.3, -0.2, 1.0])
    ca = float(np.sqrt(1 - (BOUNDING_RADIUS_M / np.linalg.norm(src)) ** 2))
    resp = DetectorResponse().as_array(POINT_DEPOSIT)
    tables = crystal_tables().args()
    ref = reference.transport_point_source(
        n, src, ca, 661.657, np.random.default_rng(8), tables, resp
    )
    out = tr.new_outputs(n, 2 * n + 1000)
    done, n_ev, n_hit, n_in, _ = tr.run_point_source(
        n, 9, src, ca, np.array([661.657]), np.array([1.0]), *tables, resp, out
    )
    hit_i, hit_f, ev_i, _, _ = out
    assert done == n

    def close(a, b, var):
        assert abs(a - b) < 5 * np.sqrt(var), (a, b)

    close(n_in, int(ref["entered"]), 2 * n_in)
    close(n_ev, ref["photon"].size, 2 * n_ev)
    mult_k = np.bincount(ev_i[:n_ev, tr.EI_NHITS], minlength=5)[1:5]
    mult_r = np.bincount(ref["n_hits"], minlength=5)[1:5]
    for a, b in zip(mult_k, mult_r, strict=True):
        close(a, b, 2 * a + 1)
    e_k = np.bincount(hit_i[:n_hit], weights=hit_f[:n_hit, tr.HF_E])
    close(_counts(e_k, 645, 680), _counts(ref["energy"], 645, 680), 2 * _counts(e_k, 645, 680))
    close(_counts(e_k, 30, 477), _counts(ref["energy"], 30, 477), 2 * _counts(e_k, 30, 477))
