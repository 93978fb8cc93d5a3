"""Electron transport in the crystal: the ESTAR data, the condensed-history tracks against their
tables, escapes, energy conservation, truth counts, and the camera-level consequences (pixel
multiplicity and full-energy fraction with the point-deposit model side by side)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.stats import kstest

from gamma_loc.physics import electrons as el
from gamma_loc.physics.compton import MC2_KEV
from gamma_loc.physics.materials import get_material
from gamma_loc.sim import electrons as ek
from gamma_loc.sim import transport as tr
from gamma_loc.sim.camera import (
    POINT_DEPOSIT,
    DetectorResponse,
    TransportOptions,
    simulate_beam,
    simulate_point_source,
)

CZT = get_material("CdZnTe")
CO60_KEV = 1332.492
CS137_KEV = 661.657


# ESTAR's elemental mean excitation energies (eV; ICRU 37) and standard atomic weights
ESTAR_I_EV = {48: 469.0, 30: 330.0, 52: 485.0}
ATOMIC_WEIGHT = {48: 112.414, 30: 65.38, 52: 127.60}


def _z_over_a(composition) -> float:
    return sum(w * z / ATOMIC_WEIGHT[z] for z, w in composition)


def test_shipped_mean_excitation_energy_follows_icru37_compound_rule():
    # Bragg additivity of ln I over the electrons, elemental I raised by 13 % (ICRU 37 s.2.4)
    comp = CZT.composition
    ln_i = sum(w * z / ATOMIC_WEIGHT[z] * np.log(1.13 * ESTAR_I_EV[z]) for z, w in comp)
    assert np.exp(ln_i / _z_over_a(comp)) == pytest.approx(
        el.estar_table().mean_excitation_ev, rel=2e-4
    )
    # the same rule gives ESTAR's published CdTe value, 539.3 eV (no Zn)
    cdte = ((48, 112.414 / (112.414 + 127.60)), (52, 127.60 / (112.414 + 127.60)))
    ln_cdte = sum(w * z / ATOMIC_WEIGHT[z] * np.log(1.13 * ESTAR_I_EV[z]) for z, w in cdte)
    assert np.exp(ln_cdte / _z_over_a(cdte)) == pytest.approx(539.3, rel=5e-4)


def test_shipped_collision_stopping_power_is_the_bethe_formula():
    # ICRU 37 eq. 2.6 for electrons, computed here from the table's I and density effect
    table = el.estar_table()
    tau = table.energy_mev / (MC2_KEV * 1e-3)
    beta2 = tau * (tau + 2) / (tau + 1) ** 2
    i_over_mc2 = table.mean_excitation_ev * 1e-3 / MC2_KEV
    f_minus = 1 - beta2 + (tau**2 / 8 - (2 * tau + 1) * np.log(2)) / (tau + 1) ** 2
    bethe = (
        0.153537 * _z_over_a(CZT.composition) / beta2
        * (np.log(tau**2 * (tau + 2) / (2 * i_over_mc2**2)) + f_minus - table.density_effect)
    )  # fmt: skip
    np.testing.assert_allclose(table.collision_mev_cm2_g, bethe, rtol=1e-4)
    # the density effect is small below 2 MeV in CdZnTe (it only lowers the stopping power)
    sel = table.energy_mev <= 2.0
    assert np.all(table.density_effect[sel] >= 0) and table.density_effect[sel].max() < 0.5


def test_csda_range_integration_is_exact_for_a_power_law_and_gives_the_shipped_column():
    # S = k / E integrates to R = E^2 / (2 k), including ESTAR's start term E_0 / (2 S(E_0))
    e = np.geomspace(1e-3, 20.0, 120)
    np.testing.assert_allclose(el.csda_range_g_cm2(e, 3.0 / e), e**2 / 6.0, rtol=1e-4)
    table = el.estar_table()
    np.testing.assert_allclose(
        el.csda_range_g_cm2(table.energy_mev, table.total_mev_cm2_g), table.csda_g_cm2, rtol=1e-5
    )


def _big_crystal_resp(**options) -> np.ndarray:
    """Response vector of a 1 m crystal with one huge pixel: no escapes, no boundaries."""
    resp = DetectorResponse().as_array(TransportOptions(**options))
    resp[tr.R_HX] = resp[tr.R_HY] = resp[tr.R_HZ] = 1.0
    resp[tr.R_PITCH] = 2.0
    resp[tr.R_NPIX] = 1
    return resp


@pytest.mark.parametrize("energy", [100.0, 200.0, 500.0, 1000.0, 2000.0])
def test_mean_track_length_is_the_csda_range(energy):
    etab, ep = el.electron_kernel_table()
    resp = _big_crystal_resp(cutoff_kev=10.0, range_rejection_m=0.0, bremsstrahlung=False)
    out = ek.track_many(energy, 4000, int(energy), etab, ep, resp)
    table = el.estar_table()
    expected = float(table.csda_range_m(energy))
    measured = out[:, 0].mean() + float(table.csda_range_m(10.0))  # + the residual range
    assert measured == pytest.approx(expected, rel=0.05)
    np.testing.assert_allclose(out[:, 1], energy, rtol=1e-9)  # all deposited
    # with bremsstrahlung photons, the mean energy loss is unchanged: photons carry part of it,
    # ESTAR's radiation yield less the part below the 10 keV photon cut
    resp_b = _big_crystal_resp(cutoff_kev=10.0, range_rejection_m=0.0, bremsstrahlung=True)
    out_b = ek.track_many(energy, 20000, int(energy) + 1, etab, ep, resp_b)
    assert out_b[:, 0].mean() + float(table.csda_range_m(10.0)) == pytest.approx(
        expected, rel=0.05
    )
    radiated = energy - out_b[:, 1].mean()  # nothing escapes from the 1 m crystal
    yield_estar = np.interp(energy * 1e-3, table.energy_mev, table.radiation_yield) * energy
    low = 0.8 if energy >= 500 else 0.5  # (the share below 10 keV grows at low energy)
    assert low * yield_estar < radiated < 1.02 * yield_estar, (radiated, yield_estar)


def test_backscatter_from_a_thick_crystal_matches_measured_coefficients():
    # electrons hitting the 1.5 cm face head-on: the backscattered share is what multiple
    # scattering decides. Measured coefficients of Z = 47-50 targets are 0.35-0.40 from 0.1 to
    # 1 MeV, falling slowly above (Tabata, Ito & Okabe, NIM 94 (1971) 509)
    etab, ep = el.electron_kernel_table()
    resp = _big_crystal_resp(cutoff_kev=10.0, range_rejection_m=0.0, bremsstrahlung=False)
    resp[tr.R_HZ] = 0.0075
    eta = {}
    for energy in (100.0, 300.0, 1000.0, 2000.0):
        out = ek.track_many(energy, 20_000, 5, etab, ep, resp, 0.0075 * (1 - 1e-9), -1.0)
        eta[energy] = np.mean(out[:, 2] > 0)
        np.testing.assert_allclose(out[:, 1] + out[:, 2], energy, rtol=1e-9)
    assert all(0.3 < eta[e] < 0.45 for e in (100.0, 300.0, 1000.0)), eta
    assert 0.2 < eta[2000.0] < eta[300.0], eta


def test_kernel_range_table_is_the_estar_table():
    etab, _ = el.electron_kernel_table()
    t = np.geomspace(el.T_MIN_KEV, el.T_MAX_KEV, el.KERNEL_GRID)
    table = el.estar_table()
    e = table.energy_mev * 1e3
    sel = (e >= 100) & (e <= 2000)
    np.testing.assert_allclose(
        np.interp(np.log(e[sel]), np.log(t), etab[el.E_RANGE]),
        table.csda_g_cm2[sel] / table.density_g_cm3 * 1e-2,
        rtol=1e-3,
    )
    # ranges in CdZnTe from 0.1 to 2 MeV: 47 um .. 2.7 mm
    assert 40e-6 < float(table.csda_range_m(100.0)) < 55e-6
    assert 2.4e-3 < float(table.csda_range_m(2000.0)) < 2.9e-3


def _sauter_pdf(c, t_kev):
    gam = 1 + t_kev / MC2_KEV
    beta = np.sqrt(1 - 1 / gam**2)
    return (
        (1 - c**2) / (1 - beta * c) ** 4 * (1 + 0.5 * gam * (gam - 1) * (gam - 2) * (1 - beta * c))
    )


@pytest.mark.parametrize("t_kev", [30.0, 300.0, 1000.0])
def test_sauter_sampler_matches_its_law(t_kev):
    norm = quad(_sauter_pdf, -1, 1, args=(t_kev,), limit=200, points=[0.9, 0.99])[0]

    def cdf(x):
        return np.array([quad(_sauter_pdf, -1, v, args=(t_kev,), limit=200)[0] for v in x]) / norm

    s = tr.sample_sauter_many(t_kev, 20_000, 3)
    grid = np.linspace(-1, 1, 4001)
    table = cdf(grid)
    assert kstest(s, lambda x: np.interp(x, grid, table)).pvalue > 1e-3


def test_pencil_beam_escape_fraction_grows_with_energy():
    # a beam into the centre of the 2 x 2 cm face: electrons escape (backscatter out of the
    # entrance face, leave through the sides) more often as their ranges grow
    shares = []
    for energy in (200.0, CS137_KEV, CO60_KEV, 2614.5):
        _, truth, stats = simulate_beam(energy, 100_000, [3e-4, 3e-4, 0.05], [0, 0, -1], seed=2)
        shares.append(np.count_nonzero(truth["n_electron_escapes"]) / stats["interacted"])
    assert shares[0] < 3e-3  # 200 keV: ranges < 0.13 mm, only from the entrance face
    assert all(a < b for a, b in itertools.pairwise(shares)), shares
    assert 0.005 < shares[2] < 0.05, shares


@pytest.mark.parametrize("energy", [CS137_KEV, CO60_KEV, 2614.5])
def test_energy_conservation_per_event(energy):
    # a beam near a corner: photons, fluorescence, electrons and positrons all escape
    _, truth, _ = simulate_beam(energy, 40_000, [0.0092, 0.0093, 0.0076], [0.05, 0, -1], seed=7)
    assert np.count_nonzero(truth["n_electron_escapes"]) > 20
    balance = truth["deposited"] + truth["escaped"] - truth["energy"]
    assert np.max(np.abs(balance)) < 1e-6 * energy
    assert np.all(truth["escaped_charged"] <= truth["escaped"] + 1e-9)
    assert np.all((truth["escaped_charged"] > 0) == (truth["n_electron_escapes"] > 0))


@pytest.mark.parametrize("transport", [POINT_DEPOSIT, None], ids=["point", "electrons"])
def test_truth_counts_fluorescence_apart_from_interactions(transport):
    _, truth, _ = simulate_beam(
        CS137_KEV, 60_000, [3e-4, 3e-4, 0.05], [0, 0, -1], seed=8, transport=transport
    )
    full = truth["full_energy"]
    n_inter, n_fluor = truth["n_interactions"][full], truth["n_fluorescence"][full]
    # about a third of the full-energy events are a single photon interaction (the issue: 33 %
    # with the x-rays left out, 9 % when they were counted as interactions); with electron
    # transport a few more sites come from bremsstrahlung photons
    assert (0.25 if transport else 0.2) < np.mean(n_inter == 1) < 0.45
    assert np.mean(n_fluor > 0) > 0.5  # most end in a K-shell photoabsorption
    assert np.mean(n_inter + n_fluor == 1) < 0.15  # what the old count said


def _shares(truth):
    full = truth["full_energy"]
    n = np.minimum(truth["n_hits"][full], 4)
    return np.bincount(n, minlength=5)[1:] / full.sum(), truth["n_hits"][full].mean()


@pytest.fixture(scope="module")
def point_source_runs():
    """Face-on point source at 1 m, 662 and 1332 keV, both models (the issue's geometry)."""
    runs = {}
    for energy in (CS137_KEV, CO60_KEV):
        for name, transport in (("point", POINT_DEPOSIT), ("electrons", None)):
            _, truth, stats = simulate_point_source(
                energy, 600_000, [0, 0, 1.0], seed=11, transport=transport
            )
            runs[energy, name] = truth, stats
    return runs


def test_track_spread_moves_the_1332_kev_multiplicity(point_source_runs):
    (p1, _, p3, p4), mean_p = _shares(point_source_runs[CO60_KEV, "point"][0])
    (e1, _, e3, e4), mean_e = _shares(point_source_runs[CO60_KEV, "electrons"][0])
    # single-pixel share down (Geant4: the point model is 10-15 % high), 3 and 4+ pixels up
    assert e1 < 0.93 * p1
    assert e3 > p3 and e4 > p4
    assert mean_e > mean_p
    # at 662 keV the change is smaller (shorter tracks)
    (q1, *_), _ = _shares(point_source_runs[CS137_KEV, "point"][0])
    (f1, *_), _ = _shares(point_source_runs[CS137_KEV, "electrons"][0])
    assert abs(f1 / q1 - 1) < abs(e1 / p1 - 1)


def test_full_energy_fraction_drops_by_the_escape_fraction():
    # bremsstrahlung off, so photon transport is the same in both models: the fraction of
    # entering photons whose energy is all deposited drops by the share of photon-contained
    # events (no photon left the crystal) in which an electron or positron leaves it
    def run(transport):
        _, truth, stats = simulate_point_source(
            CO60_KEV, 2_000_000, [0, 0, 1.0], seed=12, transport=transport
        )
        absorbed = np.count_nonzero(np.abs(truth["escaped"]) < 1e-6) / stats["entered"]
        return truth, absorbed, stats["entered"]

    _, absorbed_point, n_point = run(POINT_DEPOSIT)
    truth, absorbed_el, n_el = run(TransportOptions(bremsstrahlung=False))
    contained = np.abs(truth["escaped"] - truth["escaped_charged"]) < 1e-6
    escape_share = np.mean(truth["n_electron_escapes"][contained] > 0)
    predicted = absorbed_point * (1 - escape_share)
    sigma = np.hypot(
        np.sqrt(absorbed_point * (1 - absorbed_point) / n_point),
        np.sqrt(absorbed_el * (1 - absorbed_el) / n_el),
    )
    assert 0.01 < escape_share < 0.1
    assert absorbed_point - absorbed_el > 5 * sigma  # the drop is resolved
    assert abs(absorbed_el - predicted) < 4 * sigma, (absorbed_point, absorbed_el, predicted)
