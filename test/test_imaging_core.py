"""Imaging building blocks: kinematics, cones, the sparse system matrix, MLEM guards, peaks."""

from __future__ import annotations

import numpy as np
import pytest

from gamma_loc.eval.bench.sky_mlem import reference_mlem, reference_system_matrix
from gamma_loc.imaging import mlem as mlem_mod
from gamma_loc.imaging.cones import ConeSet, build_cones, cone_from_sequence
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.kinematics import (
    compton_cos,
    compton_edge,
    klein_nishina,
    sigma_theta_energy,
)
from gamma_loc.imaging.peaks import find_peaks, fwhm_deg
from gamma_loc.imaging.selection import parse_window, window_for_isotope
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.listmode import HIT_DTYPE
from gamma_loc.physics import compton as phys

CONFIG = ImagingConfig()


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _random_cones(n: int, seed: int, sigma_deg=(3.0, 20.0)) -> ConeSet:
    rng = np.random.default_rng(seed)
    axis = _unit(rng.normal(size=(n, 3)))
    theta = rng.uniform(0.05, np.pi - 0.05, n)
    sigma = np.deg2rad(rng.uniform(*sigma_deg, n))
    z = np.zeros(n, dtype=np.int64)
    return ConeSet(
        np.zeros((n, 3)), axis, np.cos(theta), sigma, np.full(n, 661.657), np.zeros(n),
        np.arange(n), z + 2, z, z,
    )  # fmt: skip


def test_kinematics_agree_with_the_physics_module():
    e0 = np.array([200.0, 661.657, 1332.0])
    c = np.array([-0.7, 0.1, 0.9])
    e2 = phys.scattered_energy(e0, c)
    assert np.allclose(compton_cos(e0 - e2, e0), c)
    assert np.allclose(compton_edge(e0), phys.compton_edge(e0))
    assert compton_edge(661.657) == pytest.approx(477.3, abs=0.1)
    ratio = klein_nishina(e0, c) / phys.kn_dsigma_domega(e0, c)
    assert np.allclose(ratio, ratio[0])  # same shape, our constant is r_e^2 / 2


def test_energy_sigma_matches_numeric_propagation():
    e1, e2 = 250.0, 411.657
    v1, v2 = 3.0**2, 4.0**2
    h = 1e-4

    def theta(a, b):
        return np.arccos(compton_cos(a, a + b))

    d1 = (theta(e1 + h, e2) - theta(e1 - h, e2)) / (2 * h)
    d2 = (theta(e1, e2 + h) - theta(e1, e2 - h)) / (2 * h)
    numeric = np.sqrt(d1**2 * v1 + d2**2 * v2)
    assert sigma_theta_energy(np.array(e1), np.array(e2), v1, v2) == pytest.approx(numeric, 1e-4)


def test_cone_of_an_exact_two_hit_event_contains_the_source_direction():
    rng = np.random.default_rng(3)
    for _ in range(50):
        src = _unit(rng.normal(size=3))  # towards the source
        r1 = rng.uniform(-0.005, 0.005, 3)
        out = _unit(rng.normal(size=3))  # scattered photon direction
        r2 = r1 + 0.006 * out
        cos_t = float(-src @ out)  # photon travels along -src
        e0 = 661.657
        e2 = float(phys.scattered_energy(e0, cos_t))
        apex, axis, c, sigma, arm = cone_from_sequence(
            np.array([[r1, r2]]), np.array([[e0 - e2, e2]]), CONFIG
        )
        assert np.allclose(apex[0], r1) and arm[0] == pytest.approx(0.006)
        assert c[0] == pytest.approx(axis[0] @ src, abs=1e-9)
        assert 0 < sigma[0] < np.pi


def _event(rows, ev=0, t=1.0):
    return np.array([(ev, t, x, y, z, e, 0) for x, y, z, e in rows], dtype=HIT_DTYPE)


def test_sequencing_picks_the_kinematically_possible_order():
    # E1 = 500 keV is above the 477 keV Compton edge of 661.7 keV: only (161.7, 500) works
    hits = _event([(0.004, 0.0, 0.0, 500.0), (-0.004, 0.0, 0.0, 161.657)])
    cones, sel = build_cones(hits, window_for_isotope("Cs-137", CONFIG), CONFIG)
    assert len(cones) == 1 and cones.first_hit[0] == 1 and cones.second_hit[0] == 0
    assert np.allclose(cones.axis[0], [-1.0, 0.0, 0.0])
    # 100 keV split 50 / 50: either deposit is above the 28 keV edge, no order is possible
    hits = _event([(0.004, 0.0, 0.0, 50.0), (-0.004, 0.0, 0.0, 50.0)])
    cones, sel = build_cones(hits, parse_window("90:110"), CONFIG)
    assert len(cones) == 0 and sel.dropped == {"compton_edge": 1}


def test_windows_from_isotope_lines():
    cs = window_for_isotope("cs137", CONFIG)
    (lo, hi), = cs.intervals  # fmt: skip
    assert lo < 661.657 < hi and 10 < hi - lo < 40
    co = window_for_isotope("Co-60", CONFIG)
    assert len(co.intervals) == 2 and co.contains(np.array([1173.2, 1332.5, 1250.0])).tolist() == [
        True, True, False,
    ]  # fmt: skip
    ba = window_for_isotope("Ba-133", CONFIG)  # weak lines (< 5 %) are not imaged
    assert 356.013 in ba.lines_kev and 53.162 not in ba.lines_kev
    with pytest.raises(ValueError, match="LO:HI"):
        parse_window("600-700")
    with pytest.raises(ValueError):
        parse_window("700:600")
    with pytest.raises(KeyError, match="unknown isotope"):
        window_for_isotope("Xx-999", CONFIG)


def _seam_cones() -> ConeSet:
    """Cones whose bands cross the azimuth seam (-180 deg) in the two ways that lost or added
    pixels before: a band entering the seam from the left in a row scanned column by column
    (axis az -135 deg), and a band covering the whole row but for a hole (axis az -45 deg)."""
    az = np.radians([-135.0, -105.4, -45.0, -45.0, 180.0 - 1e-7])
    el = np.radians([1.45, 53.8, -22.5, 45.0, 10.0])
    axis = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    theta = np.radians([36.06, 39.54, 71.24, 71.24, 50.0])
    sigma = np.radians([12.72, 12.35, 12.35, 12.35, 15.0])
    n = az.size
    z = np.zeros(n, dtype=np.int64)
    return ConeSet(
        np.zeros((n, 3)), axis, np.cos(theta), sigma, np.full(n, 661.657), np.zeros(n),
        np.arange(n), z + 2, z, z,
    )  # fmt: skip


@pytest.mark.parametrize("value_dtype", [np.float32, mlem_mod.Uint24, np.uint16, np.uint8])
@pytest.mark.parametrize("resolution", [4.0, 2.0])
def test_system_matrix_matches_a_dense_numpy_model(value_dtype, resolution):
    grid = SkyGrid.from_resolution(resolution)
    cones = ConeSet.concatenate([_random_cones(60, 1), _seam_cones()])
    # poles, the azimuth seam and near-forward / backward cones included
    cones.axis[:4] = _unit([[0, 0, 1], [0, 0, -1], [-1, 1e-9, 0], [-1, -1e-9, 0.1]])
    cones.cos_theta[4:6] = np.cos([0.06, np.pi - 0.06])
    system = mlem_mod.build_system_matrix(cones, grid, 2.5, True, value_dtype)
    # uint8: 8-bit steps of the peak + a Chebyshev fit to 1e-3 of it; float32: fits to 1e-6;
    # uint16: those fits in steps of 1/65535 of the peak (rounded: 7.6e-6 at most)
    tolerance = 0.01 if value_dtype is np.uint8 else 1e-5
    row_ptr, cols, vals = reference_system_matrix(cones, grid, 2.5)
    for i in range(len(cones)):
        ref = np.zeros(grid.size)
        ref[cols[row_ptr[i] : row_ptr[i + 1]]] = vals[row_ptr[i] : row_ptr[i + 1]]
        ours = system.dense_row(i)
        support = np.zeros(grid.size, dtype=bool)
        for k in range(system.seg_ptr[i], system.seg_ptr[i + 1]):
            j0 = system.seg_pix[k]
            assert not support[j0 : j0 + system.seg_len[k]].any()  # runs do not overlap
            support[j0 : j0 + system.seg_len[k]] = True
        ref_support = np.zeros(grid.size, dtype=bool)
        ref_support[cols[row_ptr[i] : row_ptr[i + 1]]] = True
        # the same pixels, up to rounding exactly at the cutoff
        assert (support ^ ref_support).sum() <= 2, i
        peak = ref.max()
        assert np.max(np.abs(ours - ref)) <= tolerance * peak, i
    assert system.nnz == pytest.approx(cols.size, rel=0.01)


@pytest.mark.parametrize("value_dtype", [np.float32, mlem_mod.Uint24, np.uint16, np.uint8])
def test_runs_from_the_count_pass_equal_runs_found_again(monkeypatch, value_dtype):
    """The fill copies the count pass's runs from scratch rows of RUNS_PER_ROW x rows per event
    and finds them again for events with more (or for all, past SCRATCH_RUNS_BYTES): the same
    matrix either way, seam cones included."""
    grid = SkyGrid.from_resolution(4.0)
    cones = ConeSet.concatenate([_random_cones(80, 3), _seam_cones()])
    full = mlem_mod.build_system_matrix(cones, grid, 2.5, True, value_dtype)
    runs = np.diff(full.seg_ptr)
    monkeypatch.setattr(mlem_mod, "RUNS_PER_ROW", 1)  # cap = 45 runs per event
    assert (runs > grid.rows).any() and (runs <= grid.rows).any()
    partly = mlem_mod.build_system_matrix(cones, grid, 2.5, True, value_dtype)
    monkeypatch.setattr(mlem_mod, "SCRATCH_RUNS_BYTES", 0)
    again = mlem_mod.build_system_matrix(cones, grid, 2.5, True, value_dtype)
    for other in (partly, again):
        for name in ("seg_ptr", "seg_pix", "seg_len", "val_ptr", "vals", "scale", "vals_lo"):
            assert np.array_equal(getattr(full, name), getattr(other, name)), name


@pytest.mark.parametrize("value_dtype", [np.float32, mlem_mod.Uint24, np.uint16])
def test_value_blocks_cover_the_runs_at_the_seam(monkeypatch, value_dtype):
    """The block passes (float32, 24- and 16-bit values) read values in blocks of PAD
    (blk_pix): rebuilt from its blocks, every row equals the row rebuilt from its runs, pads zero
    (seam cones, poles)."""
    grid = SkyGrid.from_resolution(2.0)
    cones = ConeSet.concatenate([_random_cones(40, 4), _seam_cones()])
    cones.axis[:2] = _unit([[0, 0, 1], [-1, 1e-9, 0]])
    system = mlem_mod.build_system_matrix(cones, grid, 2.0, True, value_dtype)
    pad = mlem_mod.PAD
    assert system.blk_pix.size * pad == system.vals.size
    assert system.blk_pix.dtype == np.uint16  # where the grid fits (16,200 pixels here)
    for i in range(len(cones)):
        row = np.zeros(grid.size + pad)
        for q in range(system.val_ptr[i] // pad, system.val_ptr[i + 1] // pad):
            j = int(system.blk_pix[q])
            values = system.stored_values(q * pad, (q + 1) * pad)
            row[j : j + pad] += values * float(system.scale[i])
        assert np.array_equal(row[: grid.size], system.dense_row(i)), i
        assert not row[grid.size :].any()
    # the int32 block pixels of grids too large for uint16: the same image
    s = np.ones(grid.size, dtype=np.float32)
    monkeypatch.setattr(mlem_mod, "SMALL_BLOCK_PIXELS", False)
    wide = mlem_mod.build_system_matrix(cones, grid, 2.0, True, value_dtype)
    assert wide.blk_pix.dtype == np.int32
    assert np.array_equal(mlem_mod.mlem(wide, s, 5).image, mlem_mod.mlem(system, s, 5).image)


def test_float32_mlem_equals_the_numpy_reference_per_pixel():
    """The float32 system matrix reconstructs the float model: every pixel of the image within
    1e-4 relative of the plain-numpy reference on the same cones (measured ~3e-6 on the
    benchmark's 10,000 MC cones); 24-bit values (Uint24) too. uint16 values only to ~4e-4 here
    (~5e-5 on the benchmark's cones), so they are an option, not the default; the uint8 matrix
    to ~1e-2 (the old kernel)."""
    grid = SkyGrid.from_resolution(2.0)
    rng = np.random.default_rng(8)
    src = _unit([0.55, -0.35, 0.76])
    n = 1500
    axis = _unit(rng.normal(size=(n, 3)))
    theta = np.arccos(np.clip(axis @ src, -1, 1)) + np.deg2rad(7.0) * rng.normal(size=n)
    theta = np.clip(theta, 0.02, np.pi - 0.02)
    z = np.zeros(n, dtype=np.int64)
    cones = ConeSet(
        np.zeros((n, 3)), axis, np.cos(theta), np.deg2rad(rng.uniform(4.0, 16.0, n)),
        rng.uniform(600.0, 700.0, n), np.zeros(n), np.arange(n), z + 2, z, z,
    )  # fmt: skip
    cones = ConeSet.concatenate([cones, _seam_cones()])
    s = (1.0 + 0.3 * grid.directions[:, 2] ** 2).astype(np.float32)
    ref = reference_mlem(*reference_system_matrix(cones, grid, 2.0), s, grid.solid_angles, 30)
    exact = mlem_mod.mlem(mlem_mod.build_system_matrix(cones, grid, 2.0, True, np.float32), s, 30)
    rel = np.abs(exact.image.reshape(-1) - ref) / ref
    assert ref.min() > 0 and rel.max() < 1e-4, rel.max()
    half = mlem_mod.mlem(mlem_mod.build_system_matrix(cones, grid, 2.0, True, np.uint16), s, 30)
    words = mlem_mod.mlem(mlem_mod.build_system_matrix(cones, grid, 2.0, True, mlem_mod.Uint24),
                          s, 30)  # fmt: skip
    words_rel = np.abs(words.image.reshape(-1) - ref) / ref
    assert words_rel.max() < 1e-4, words_rel.max()
    assert not np.array_equal(words.image, exact.image)  # the 24-bit words, not float32
    # uint16 (the option): close, but 30 iterations carry the same quantisation errors into
    # each update, so some pixels miss 1e-4 (measured 3.2e-5 median, 3.9e-4 largest)
    half_rel = np.abs(half.image.reshape(-1) - ref) / ref
    assert np.median(half_rel) < 1e-4 and half_rel.max() < 2e-3, half_rel.max()
    assert half_rel.max() > 10 * rel.max()  # the uint16 values, not the float32 ones
    old = mlem_mod.mlem(mlem_mod.build_system_matrix(cones, grid, 2.0, True, np.uint8), s, 30)
    old_rel = np.abs(old.image.reshape(-1) - ref) / ref
    assert old_rel.max() > 1e-4 and np.median(old_rel) < 0.02  # quantised: close, not equal
    with pytest.raises(ValueError, match="value_dtype"):
        mlem_mod.build_system_matrix(cones, grid, 2.0, True, np.float64)


def test_mlem_matches_the_numpy_reference_and_keeps_counts():
    grid = SkyGrid.from_resolution(4.0)
    rng = np.random.default_rng(2)
    src = _unit([0.3, -0.5, 0.8])
    n = 400
    axis = _unit(rng.normal(size=(n, 3)))
    theta = np.arccos(np.clip(axis @ src, -1, 1)) + np.deg2rad(5.0) * rng.normal(size=n)
    theta = np.clip(theta, 0.02, np.pi - 0.02)
    z = np.zeros(n, dtype=np.int64)
    cones = ConeSet(
        np.zeros((n, 3)), axis, np.cos(theta), np.full(n, np.deg2rad(6.0)), np.full(n, 661.657),
        np.zeros(n), np.arange(n), z + 2, z, z,
    )  # fmt: skip
    s = (1.0 + 0.3 * grid.directions[:, 2] ** 2).astype(np.float32)
    res = mlem_mod.mlem(mlem_mod.build_system_matrix(cones, grid), s, 20)
    ref = reference_mlem(*reference_system_matrix(cones, grid, 2.0), s, grid.solid_angles, 20)
    assert res.image.sum() == pytest.approx(n, rel=1e-4)
    assert ref.sum() == pytest.approx(n, rel=1e-4)
    assert np.corrcoef(res.image.reshape(-1), ref)[0, 1] > 0.99
    peaks = find_peaks(res.image, grid, s)
    assert np.degrees(np.arccos(peaks[0].direction @ src)) < 4.0


def test_mlem_guards_drop_unsupported_events_and_never_make_nan():
    grid = SkyGrid.from_resolution(2.0)
    cones = _random_cones(50, 4)
    # a ring so thin that it passes between pixel centres: no support at all
    cones.axis[0] = _unit([0.3, 0.2, 0.9])
    cones.cos_theta[0] = np.cos(np.deg2rad(0.05))
    cones.sigma[0] = np.deg2rad(0.001)
    s = np.ones(grid.size, dtype=np.float32)
    s[: grid.cols] = 0.0  # a blind row stays empty
    s[grid.cols] = np.nan  # and a broken sensitivity value is treated as blind
    res = mlem_mod.mlem(mlem_mod.build_system_matrix(cones, grid), s, 30)
    assert res.no_support == 1 and res.events_used == 49 and not res.active[0]
    assert np.all(np.isfinite(res.image)) and res.image.min() >= 0
    assert np.all(res.image.reshape(-1)[: grid.cols + 1] == 0)
    assert res.image.sum() == pytest.approx(49, rel=1e-4)
    # no cones, or a zero sensitivity everywhere: an empty image
    empty = mlem_mod.mlem(mlem_mod.build_system_matrix(ConeSet.empty(), grid), s, 5)
    assert empty.image.shape == grid.shape and empty.image.sum() == 0
    blind = mlem_mod.mlem(mlem_mod.build_system_matrix(cones, grid), np.zeros(grid.size), 5)
    assert blind.image.sum() == 0 and blind.events_used == 0


def test_tolerance_stops_mlem_early():
    grid = SkyGrid.from_resolution(4.0)
    system = mlem_mod.build_system_matrix(_random_cones(200, 6), grid)
    s = np.ones(grid.size, dtype=np.float32)
    full = mlem_mod.mlem(system, s, 200)
    early = mlem_mod.mlem(system, s, 200, tolerance=0.05)
    assert full.iterations == 200 and 1 < early.iterations < 200


def test_peaks_strongest_first_with_fractions_and_fwhm():
    grid = SkyGrid.from_resolution(2.0)
    a, b = _unit([1.0, 0.2, 0.1]), _unit([-0.3, 1.0, -0.4])
    cos_a, cos_b = grid.directions @ a, grid.directions @ b
    width = np.deg2rad(6.0) / 2.3548  # 6 deg FWHM blobs
    dens = 3.0 * np.exp(-(np.arccos(np.clip(cos_a, -1, 1)) ** 2) / (2 * width**2))
    dens += 1.0 * np.exp(-(np.arccos(np.clip(cos_b, -1, 1)) ** 2) / (2 * width**2))
    img = (dens * grid.solid_angles).reshape(grid.shape)
    peaks = find_peaks(img, grid)
    assert len(peaks) == 2
    assert np.degrees(np.arccos(peaks[0].direction @ a)) < 0.5
    assert np.degrees(np.arccos(peaks[1].direction @ b)) < 0.5
    assert peaks[0].fraction == pytest.approx(0.75, abs=0.02)
    assert peaks[1].fraction == pytest.approx(0.25, abs=0.02)
    assert fwhm_deg(img, grid, a) == pytest.approx(6.0, abs=1.0)
    assert find_peaks(np.zeros(grid.shape), grid) == []


def test_config_rejects_out_of_range_values():
    with pytest.raises(ValueError, match="iterations"):
        ImagingConfig(iterations=0).validate()
    with pytest.raises(ValueError, match="sequencing"):
        ImagingConfig(sequencing="random").validate()
    with pytest.raises(ValueError, match="unknown imaging parameter"):
        ImagingConfig.from_dict({"iteratons": 3})
