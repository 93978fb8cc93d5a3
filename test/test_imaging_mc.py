"""Compton imaging against the Monte Carlo camera (gamma_loc.sim): the issue's acceptance checks.

- 100 uCi Cs-137 at 2 m, 300 s, 24 directions over the sphere (both poles, all crystal
  diagonals, the axes, face diagonals and random ones): main peak within 5 deg; the image FWHM is
  measured and must be in a sane range.
- two equal Cs-137 sources 90 deg apart: two peaks, each within 5 deg of a source;
- Cs-137 + Co-60 in different directions: each isotope's image peaks at its own source;
- sequencing against the true interaction order;
- the analytic sensitivity within 10 % of the Monte Carlo's imaged-event counts;
- garbage events mixed into real data are rejected, counted by reason and change nothing.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.neighbours import side_neighbour_groups
from gamma_loc.imaging.peaks import fwhm_deg
from gamma_loc.imaging.pipeline import image_dwell
from gamma_loc.imaging.selection import window_for_isotope
from gamma_loc.imaging.sensitivity import interaction_area_m2
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.listmode import HIT_DTYPE, concat, event_slices
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World

CONFIG = ImagingConfig()
GRID = SkyGrid.from_resolution(CONFIG.resolution_deg)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def sphere_directions() -> np.ndarray:
    """24 directions: +-x, +-y, +-z (poles), the 8 crystal (body) diagonals, the 4 diagonals of
    the 2x2 cm face and 6 random ones."""
    d = [s * v for v in np.eye(3) for s in (1.0, -1.0)]
    d += [_unit(s) for s in itertools.product((1.0, -1.0), repeat=3)]
    d += [_unit([a, b, 0.0]) for a, b in itertools.product((1.0, -1.0), repeat=2)]
    rng = np.random.default_rng(7)
    d += [_unit(v) for v in rng.normal(size=(6, 3))]
    return np.array(d)


def _simulate(sources, duration: float, seed: int):
    world = World(sources=sources)
    return CameraSimulator(world, seed).simulate(np.eye(4), duration)


@pytest.fixture(scope="module")
def single_source_images():
    """(direction, result) for 100 uCi Cs-137 at 2 m, 300 s, per sphere direction."""
    out = []
    for k, d in enumerate(sphere_directions()):
        hits, _ = _simulate([PointSource("Cs-137", 100 * UCI_TO_BQ, 2.0 * d)], 300.0, 100 + k)
        out.append((d, image_dwell(hits, "Cs-137", GRID, CONFIG)))
    return out


def test_main_peak_within_5_deg_over_the_whole_sphere(single_source_images):
    errors = []
    for d, res in single_source_images:
        assert res.peaks, f"no peak for source direction {d}"
        assert res.cones > 300, res.cones  # the MC gives ~600 imaged events in 300 s
        errors.append(_angle_deg(res.peaks[0].direction, d))
    errors = np.array(errors)
    assert len(errors) >= 20
    assert errors.max() < 5.0, f"peak errors (deg): {np.round(errors, 2)}"
    # and not by luck of a broad blob: the main peak holds most of the image
    fractions = [res.peaks[0].fraction for _, res in single_source_images]
    assert min(fractions) > 0.4, fractions


def test_image_fwhm_is_measured_and_sane(single_source_images):
    omega = GRID.solid_angles.reshape(GRID.shape)
    # the emission per pixel (density x solid angle) of each image, at its main peak
    widths = np.array(
        [fwhm_deg(res.density * omega, GRID, res.peaks[0].direction) for _, res in
         single_source_images]
    )  # fmt: skip
    assert np.all(np.isfinite(widths)), widths
    # 30 MLEM iterations on ~600 cones: a few degrees to ~15 deg (literature ~10 deg)
    assert 2.0 < np.median(widths) < 15.0, widths
    assert widths.max() < 20.0, widths


def test_image_is_expected_counts_summing_to_imaged_events(single_source_images):
    for _, res in single_source_images[:4]:
        assert res.image.dtype == np.float32 and res.image.shape == GRID.shape
        assert np.all(np.isfinite(res.image)) and res.image.min() >= 0
        assert res.image.sum() == pytest.approx(res.cones, rel=1e-3)


def test_two_equal_sources_90_deg_apart_give_two_peaks():
    d1 = _unit([1.0, 0.2, 0.3])
    d2 = _unit(np.cross(d1, [0.0, 0.0, 1.0]))
    assert _angle_deg(d1, d2) == pytest.approx(90.0)
    sources = [PointSource("Cs-137", 100 * UCI_TO_BQ, 2.0 * d) for d in (d1, d2)]
    hits, _ = _simulate(sources, 300.0, 51)
    res = image_dwell(hits, "Cs-137", GRID, CONFIG)
    assert len(res.peaks) >= 2, res.peaks
    top = res.peaks[:2]
    for d in (d1, d2):
        assert min(_angle_deg(p.direction, d) for p in top) < 5.0, (d, top)
    # each source owns a similar share of the counts
    assert all(p.fraction > 0.2 for p in top), top


def test_each_isotope_image_peaks_at_its_own_source():
    d_cs, d_co = _unit([1.0, -0.5, 0.3]), _unit([-0.5, 0.5, -0.6])
    sources = [
        PointSource("Cs-137", 100 * UCI_TO_BQ, 2.0 * d_cs),
        PointSource("Co-60", 100 * UCI_TO_BQ, 2.0 * d_co),
    ]
    hits, _ = _simulate(sources, 300.0, 61)
    cs = image_dwell(hits, "Cs-137", GRID, CONFIG)
    co = image_dwell(hits, "Co-60", GRID, CONFIG)
    assert _angle_deg(cs.peaks[0].direction, d_cs) < 5.0
    assert _angle_deg(co.peaks[0].direction, d_co) < 5.0
    # the other isotope's source is not a peak of this image
    assert all(_angle_deg(p.direction, d_co) > 20.0 for p in cs.peaks)
    assert all(_angle_deg(p.direction, d_cs) > 20.0 for p in co.peaks)
    assert len(co.window.intervals) == 2  # both Co-60 lines are imaged


@pytest.fixture(scope="module")
def cs_events():
    d = _unit([0.6, 0.3, 0.74])
    hits, truth = _simulate([PointSource("Cs-137", 500 * UCI_TO_BQ, 1.0 * d)], 120.0, 5)
    return d, hits, truth


def _correct_fraction(hits, truth, cones):
    """Cones whose first two interactions are the true first two, counting side-neighbour
    pixels that the imaging merges into one interaction as one (imaging.neighbours)."""
    starts, _ = event_slices(hits)
    order = truth[cones.event]["order"]
    group = side_neighbour_groups(hits, CONFIG.pixel_pitch_m, CONFIG.neighbour_merge_dz_m)
    g = np.where(order >= 0, group[starts[cones.event][:, None] + np.maximum(order, 0)], -1)
    later = (g != g[:, :1]) & (g >= 0)
    second = np.where(later.any(axis=1), g[np.arange(g.shape[0]), np.argmax(later, axis=1)], -1)
    return (group[cones.first_hit] == g[:, 0]) & (group[cones.second_hit] == second)


def test_sequencing_against_the_true_interaction_order(cs_events):
    _, hits, truth = cs_events
    window = window_for_isotope("Cs-137", CONFIG)
    cones, _ = build_cones(hits, window, CONFIG)
    assert len(cones) > 3000
    ok = _correct_fraction(hits, truth, cones)
    two = cones.hits == 2
    # a coin toss would give 50 % for two-hit and 1/6 or less for longer events
    assert ok[two].mean() > 0.65, ok[two].mean()
    assert ok[~two].mean() > 0.45, ok[~two].mean()
    rule, _ = build_cones(hits, window, CONFIG.with_(sequencing="largest_first"))
    ok_rule = _correct_fraction(hits, truth, rule)
    assert ok.mean() >= ok_rule.mean() - 0.01  # the likelihood contains the rule's physics
    # correctly sequenced cones contain the true direction within a few of their sigma
    d = truth["direction"][cones.event]
    arm = np.arccos(np.clip(np.einsum("ij,ij->i", cones.axis, d), -1, 1)) - cones.theta
    pulls = np.abs(arm[ok]) / cones.sigma[ok]
    assert 0.55 < np.median(pulls) < 0.85, np.median(pulls)  # Gaussian: 0.674 (MC: 0.71)


def test_analytic_sensitivity_within_10_percent_of_the_monte_carlo():
    dirs = np.array([_unit(v) for v in
                     ([0, 0, 1], [0, 0, -1], [1, 0, 0], [1, 1, 0], [1, 1, 1], [1, -2, 0.5],
                      [-0.3, 0.2, -1])])  # fmt: skip
    window = window_for_isotope("Cs-137", CONFIG)
    counts = []
    for k, d in enumerate(dirs):
        # far field: 5 m, no air, strong source; ~4000 imaged events per direction
        world = World(sources=[PointSource("Cs-137", 3.7e9, 5.0 * d)], air=None)
        hits, _ = CameraSimulator(world, 20 + k).simulate(np.eye(4), 12.0)
        cones, _ = build_cones(hits, window, CONFIG)
        counts.append(len(cones))
    counts = np.array(counts, float)
    assert counts.min() > 3000
    model = interaction_area_m2(dirs, 661.657)
    ratio = (counts / counts.mean()) / (model / model.mean())
    assert np.all(np.abs(ratio - 1.0) < 0.10), ratio
    # the bare projected area (4|wz| + 3|wx| + 3|wy|) would not pass
    from gamma_loc.sim.camera import crystal_projected_area_m2

    area = crystal_projected_area_m2(dirs)
    assert np.max(np.abs((counts / counts.mean()) / (area / area.mean()) - 1.0)) > 0.10


def _garbage_events(first_id: int) -> tuple[np.ndarray, dict[str, int]]:
    """Hand-made non-physical events and how many of each kind."""
    rows = []
    ev = first_id

    def add(hits_xyz_e):
        nonlocal ev
        for x, y, z, e in hits_xyz_e:
            rows.append((ev, 5.0, x, y, z, e, 0))
        ev += 1

    add([(np.nan, 0.0, 0.0, 300.0), (0.001, 0.0, 0.0, 361.0)])  # NaN position
    add([(0.0, 0.0, 0.0, np.inf), (0.001, 0.0, 0.0, 361.0)])  # infinite energy
    add([(0.5, 0.0, 0.0, 300.0), (0.001, 0.0, 0.0, 361.0)])  # 0.5 m outside the crystal
    add([(0.0, 0.0, 0.02, 300.0), (0.001, 0.0, 0.0, 361.0)])  # beyond the 7.5 mm half depth
    add([(0.0, 0.0, 0.0, -50.0), (0.001, 0.0, 0.0, 711.0)])  # negative energy
    add([(0.0, 0.0, 0.0, 9.0e5), (0.001, 0.0, 0.0, 361.0)])  # 900 MeV
    add([(0.0, 0.0, 0.0, 0.0), (0.001, 0.0, 0.0, 661.0)])  # zero energy
    add([(0.001 * (k % 9), 0.0, 0.0, 5.0) for k in range(130)])  # 130 hits (> 121)
    garbage = np.array(rows, dtype=HIT_DTYPE)
    expected = {
        "non_finite": 2,
        "outside_crystal": 2,
        "energy_out_of_range": 3,
        "too_many_hits": 1,
    }
    return garbage, expected


def test_garbage_events_are_rejected_counted_and_harmless(cs_events):
    d, hits, _ = cs_events
    hits = hits[hits["t"] < 30.0]
    clean = image_dwell(hits, "Cs-137", GRID, CONFIG)
    garbage, expected = _garbage_events(int(hits["event"].max()) + 1)
    # garbage in the middle of the stream, at an event boundary
    cut = int(event_slices(hits)[0][len(event_slices(hits)[0]) // 2])
    mixed = concat([hits[:cut], garbage, hits[cut:]])
    mixed["event"] = np.repeat(np.arange(event_slices(mixed)[0].size), event_slices(mixed)[1])
    dirty = image_dwell(mixed, "Cs-137", GRID, CONFIG)
    for reason, n in expected.items():
        assert dirty.dropped.get(reason, 0) - clean.dropped.get(reason, 0) == n, (
            reason,
            dirty.dropped,
        )
    assert dirty.garbage - clean.garbage == sum(expected.values())
    assert dirty.cones == clean.cones
    assert np.allclose(dirty.image, clean.image)
    assert _angle_deg(dirty.peaks[0].direction, d) < 5.0
    # nothing but garbage: an empty image, no crash, everything counted
    only = image_dwell(garbage, "Cs-137", GRID, CONFIG)
    assert only.cones == 0 and only.peaks == [] and only.garbage == sum(expected.values())
    assert np.all(only.image == 0)
