"""Point-source fitting on Monte Carlo list-mode data: K, positions, activities, covariances."""

from __future__ import annotations

import numpy as np
import pytest

from gamma_loc.estimation.apsl import FitConfig, fit_sources
from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.mapping.mlem3d.offline import data_from_dwells
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World

BOUNDS = np.array([[0.0, 0.0, 0.0], [5.0, 4.0, 2.5]])


pytestmark = pytest.mark.usefixtures("private_calibration_cache")


def _dwells(world: World, seed: int, n: int = 5, duration: float = 40.0):
    cam = CameraSimulator(world, seed)
    poses, parts = [], []
    for k, x in enumerate(np.linspace(0.8, 4.2, n)):
        pose = make_pose([x, 2.0, 0.5], rpy_to_matrix(0.0, 0.0, 0.7 * k))
        hits, _ = cam.simulate(pose, duration, 100.0 * k)
        poses.append(pose)
        parts.append(hits)
    return parts, poses, [duration] * n


@pytest.fixture(scope="module")
def two_sources():
    truth = [(np.array([1.0, 3.3, 1.2]), 150.0), (np.array([4.0, 0.7, 0.6]), 60.0)]
    world = World(
        sources=[PointSource("Cs-137", a * UCI_TO_BQ, p) for p, a in truth], background_cps=5.0
    )
    parts, poses, durations = _dwells(world, 21)
    data = data_from_dwells(parts, poses, durations, "Cs-137")
    return truth, data, fit_sources(data, BOUNDS, FitConfig(), isotope="Cs-137")


def test_two_sources_are_found_with_positions_and_activities(two_sources):
    truth, _data, res = two_sources
    assert res.k == 2, res.criterion_by_k
    # strongest (most expected counts) first: the 150 uCi one is also the nearer to the path
    (p1, a1), (p2, a2) = truth
    strong, weak = res.sources
    assert np.linalg.norm(strong.position - p1) < 0.10
    assert strong.activity_uci == pytest.approx(a1, rel=0.30)
    # the 60 uCi one, >= 1.3 m from every dwell, has ~150 of the ~800 cones: its position
    # sigma is 4-6 cm, so a fixed 10 cm bound (~2 sigma) failed on ~1 seed in 5 with either
    # camera model (point deposits: 8.8 / 4.3 / 8.6 / 7.1 cm on seeds 21-24). Bound it by its
    # own Fisher sigma (tighter than the 5 sigma of the covariance test) and a sanity cap.
    err = np.linalg.norm(weak.position - p2)
    assert err < min(3 * weak.position_sigma_m + 0.03, 0.25), (err, weak.position_sigma_m)
    assert abs(weak.activity_uci - a2) < 3 * weak.activity_sigma_uci + 0.15 * a2
    assert all(est.isotope == "Cs-137" for est in res.sources)
    assert res.background_cps > 0


def test_covariance_is_a_sane_uncertainty(two_sources):
    truth, _, res = two_sources
    for (p, a), est in zip(truth, res.sources, strict=True):
        cov = est.covariance
        np.testing.assert_allclose(cov, cov.T, atol=1e-12)
        assert np.linalg.eigvalsh(cov).min() > 0
        sig = est.position_sigma_m
        assert 0.002 < sig < 0.2
        # the true error is within a few sigma (plus a model-error allowance of 3 cm)
        assert np.linalg.norm(est.position - p) < 5 * sig + 0.03
        assert abs(est.activity_uci - a) < 5 * est.activity_sigma_uci + 0.15 * a


def test_criterion_stops_at_one_source_when_there_is_one():
    world = World(
        sources=[PointSource("Cs-137", 120 * UCI_TO_BQ, [2.5, 3.4, 1.4])], background_cps=5.0
    )
    parts, poses, durations = _dwells(world, 5, n=4)
    data = data_from_dwells(parts, poses, durations, "Cs-137")
    res = fit_sources(data, BOUNDS, FitConfig(), isotope="Cs-137")
    assert res.k == 1, res.criterion_by_k
    assert np.linalg.norm(res.sources[0].position - [2.5, 3.4, 1.4]) < 0.10
    # a background-only fit is worse by far: the criterion fell on the first source
    assert res.criterion_by_k[1] < res.criterion_by_k[0] - 100
    # AIC may only accept more sources, never fewer
    aic = fit_sources(data, BOUNDS, FitConfig(criterion="aic"), isotope="Cs-137")
    assert aic.k >= 1


def test_background_only_data_give_no_source():
    # 2000 cps: ~110 imaged cones in the Cs-137 window over the three dwells. (At 20 cps there
    # were 0-4, one for this seed, and a point on a single cone always beats a flat background:
    # that tested the criterion at n = 1, not the background model.)
    world = World(sources=[], background_cps=2000.0)
    parts, poses, durations = _dwells(world, 8, n=3, duration=30.0)
    data = data_from_dwells(parts, poses, durations, "Cs-137")
    res = fit_sources(data, BOUNDS, FitConfig(), isotope="Cs-137")
    assert res.k == 0
    assert res.background_cps == pytest.approx(data.n / data.live_s, rel=0.05)


def test_bad_fit_settings_are_refused():
    with pytest.raises(ValueError, match="criterion"):
        FitConfig(criterion="dic")
    with pytest.raises(ValueError):
        FitConfig(max_sources=0)


def _behind_a_lead_brick():
    """(source, brick, data, poses): 150 uCi Cs-137 that a 10 cm lead brick (0.3 % at
    662 keV) hides from some of five dwells (MC seed 12)."""
    from gamma_loc.sim.world import Box

    src = np.array([2.5, 3.3, 1.0])
    brick = Box([1.2, 2.6, 0.5], [2.3, 2.7, 1.6], "lead")
    world = World(
        sources=[PointSource("Cs-137", 150 * UCI_TO_BQ, src)],
        obstacles=[brick],
        background_cps=5.0,
    )
    parts, poses, durations = _dwells(world, 12, n=5)
    return src, brick, data_from_dwells(parts, poses, durations, "Cs-137"), poses


def test_a_known_scene_removes_the_attenuation_bias():
    """A lead brick hides the source from half of the dwells: the attenuation-free model reads
    that as a weaker or displaced source, the model with the known brick does not."""
    src, brick, data, _ = _behind_a_lead_brick()
    plain = fit_sources(data, BOUNDS, FitConfig(max_sources=1), isotope="Cs-137")
    scene = fit_sources(
        data.with_scene([brick]), BOUNDS, FitConfig(max_sources=1), isotope="Cs-137"
    )
    assert scene.k == 1
    assert np.linalg.norm(scene.sources[0].position - src) < 0.10
    assert scene.sources[0].activity_uci == pytest.approx(150.0, rel=0.25)
    # the plain model explains the hidden dwells with far less activity
    assert plain.sources[0].activity_uci < 0.8 * scene.sources[0].activity_uci


def test_dwell_factors_do_not_read_a_blocked_dwell_as_distance():
    """The same lead brick, fit without knowing it: with per-dwell transmission factors the
    blocked dwells' missing counts are not read as distance (the position rests on the cones),
    the plain model's estimate is pulled off; the factors of the blocked dwells come out near
    0, those of the open dwells near 1."""
    from gamma_loc.estimation.dwell_factors import event_groups, profile_factors
    from gamma_loc.estimation.update import UpdateConfig, fit_update

    src, brick, data, poses = _behind_a_lead_brick()
    seed = np.array([[2.0, 3.0, 1.0]])
    one = FitConfig(max_sources=1)
    plain = fit_update(data, BOUNDS, seed, config=UpdateConfig(fit=one), isotope="Cs-137")
    free = fit_update(
        data, BOUNDS, seed, config=UpdateConfig(fit=one, dwell_factors=True), isotope="Cs-137"
    )
    assert free.k == 1
    err_free = np.linalg.norm(free.sources[0].position - src)
    err_plain = np.linalg.norm(plain.sources[0].position - src) if plain.k else np.inf
    assert err_free < 0.10
    assert err_free < 0.5 * err_plain  # seeds 12-14: 0.05-0.06 m against 0.14-0.18 m
    # the free source's activity is the unblocked one (the plain model's is far lower)
    assert free.sources[0].activity_uci == pytest.approx(150.0, rel=0.3)
    # which dwells the brick hides: the line from the camera (z = 0.5) to the source crosses
    # the brick's footprint
    cam = np.array([p[:3, 3] for p in poses])
    hidden = []
    for c in cam:
        u = np.linspace(0.0, 1.0, 400)[:, None]
        line = c + u * (src - c)
        inside = np.all((line >= brick.min) & (line <= brick.max), axis=1)
        hidden.append(bool(inside.any()))
    assert any(hidden) and not all(hidden)
    f = profile_factors(
        data,
        event_groups(data),
        free.sources[0].position[None],
        np.array([free.sources[0].activity_uci * UCI_TO_BQ]),
        free.background_cps,
    )[:, 0]
    assert f[np.array(hidden)].max() < 0.2
    assert f[~np.array(hidden)].min() > 0.6


def test_dwell_factors_report_no_unlocalised_source():
    """With free per-dwell factors a "source" seen by a few dwells can soak up the residuals of
    a strong one far away (its range unconstrained): on the fit benchmark's data (one source,
    8 dwells, 10 % background cones) the discovery scan finds such a point ~8 m off, at the
    bounds; the localisation guard (position sigma <= 0.5 m) refuses it."""
    from dataclasses import replace

    from gamma_loc.estimation.update import UpdateConfig, fit_update
    from gamma_loc.eval.bench.fit_update import BOUNDS as CUBE
    from gamma_loc.eval.bench.fit_update import SOURCE, synthetic_data

    data = synthetic_data(10_000)
    seeds = SOURCE + np.array([[0.06, 0.05, -0.04]])
    cfg = UpdateConfig(dwell_factors=True, discover_spacing_m=1.0)
    guarded = fit_update(data, CUBE, seeds, config=cfg)
    assert guarded.k == 1
    assert np.linalg.norm(guarded.sources[0].position - SOURCE) < 0.03
    loose = fit_update(data, CUBE, seeds, config=replace(cfg, factor_max_sigma_m=0.0))
    assert loose.k == 2  # the guard is what refuses it
    far = min(loose.sources, key=lambda s: s.expected_counts)
    assert np.linalg.norm(far.position - SOURCE) > 3.0
    assert far.position_sigma_m > 0.5
