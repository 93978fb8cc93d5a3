"""Issue 18's kernels against their references, and ``gamma-loc bench``'s machine line and
``--compare``: the vectorised 3D MLEM rows reconstruct today's (scalar) image, the bench
compares against a saved run and rejects a bad one in one line."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from ros_harness import run_cli

from gamma_loc.cli.bench import change, load_saved, machine
from gamma_loc.errors import CliError
from gamma_loc.eval.bench import BenchResult
from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.mapping.mlem3d.mlem import Mlem3dConfig, reconstruct
from gamma_loc.mapping.mlem3d.offline import data_from_dwells
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World

BOUNDS = np.array([[0.0, 0.0, 0.0], [5.0, 4.0, 2.5]])


pytestmark = pytest.mark.usefixtures("private_calibration_cache")


@pytest.fixture(scope="module")
def hits_and_poses():
    world = World(
        sources=[PointSource("Cs-137", 150 * UCI_TO_BQ, np.array([3.1, 3.2, 1.1]))],
        background_cps=5.0,
    )
    cam = CameraSimulator(world, 31)
    poses, parts = [], []
    for k, x in enumerate(np.linspace(0.8, 4.2, 5)):
        pose = make_pose([x, 1.5, 0.5], rpy_to_matrix(0.0, 0.0, 0.5 * k))
        parts.append(cam.simulate(pose, 40.0, 100.0 * k)[0])
        poses.append(pose)
    return parts, poses


@pytest.mark.parametrize("klein_nishina", [True, False])
def test_vector_rows_reconstruct_the_scalar_image(hits_and_poses, klein_nishina):
    parts, poses = hits_and_poses
    data = data_from_dwells(parts, poses, [40.0] * 5, "Cs-137")
    # the row kernels' other branch (the response is calibrated with Klein-Nishina on: the
    # MLEM only reads the flag, so flipping it after loading exercises both paths)
    data.settings = replace(data.settings, klein_nishina=klein_nishina)
    ours = reconstruct(data, BOUNDS, Mlem3dConfig(kernel="vector"))
    ref = reconstruct(data, BOUNDS, Mlem3dConfig(kernel="scalar"))
    _assert_same_image(ours, ref)  # the same refinements: the voxel sets follow the images
    assert ours.background_cps == pytest.approx(ref.background_cps, rel=1e-4)
    trace = np.asarray(ref.log_likelihood)  # it crosses zero: relative to its scale
    assert np.allclose(ours.log_likelihood, trace, rtol=1e-6, atol=1e-6 * np.abs(trace).max())


def _assert_same_image(ours, ref) -> None:
    """The same voxel set, every voxel holding 1e-4 of the peak within 1e-4 relative (below
    that MLEM's near-zero voxels differ in their float rounding only), the same total."""
    assert np.array_equal(ours.voxels.centres, ref.voxels.centres)
    a, b = ours.activity_bq, ref.activity_bq
    held = b > 1e-4 * b.max()
    assert held.sum() > 100
    assert np.max(np.abs(a - b)[held] / b[held]) <= 1e-4
    assert a.sum() == pytest.approx(b.sum(), rel=1e-6)


@pytest.mark.parametrize(
    ("parallel", "stored_mb", "stored_format", "reader"),
    [
        (False, 512.0, "dense", "_matrix_pass"),
        (True, 512.0, "dense", "_matrix_pass"),
        (True, 512.0, "sparse", "_stored_pass"),
        (True, 1e-6, "dense", None),
    ],
)
def test_stored_rows_and_two_threads_reconstruct_todays_image(
    hits_and_poses, monkeypatch, parallel, stored_mb, stored_format, reader
):
    """Rows kept whole in a dense matrix or stored sparse (or, over the budget, recomputed), on
    one thread or on every thread, give the image of the recomputed rows on one thread (the
    reconstruction before the stored rows). The parallel path once lost its chunks' scalar sums
    (background and log-likelihood came out 0): this is the test that catches it. ``reader``:
    the pass that must have read the stored rows (counted, so that a silent fall-back to
    recomputing cannot pass)."""
    from gamma_loc.mapping.mlem3d import mlem

    parts, poses = hits_and_poses
    data = data_from_dwells(parts, poses, [40.0] * 5, "Cs-137")
    monkeypatch.setattr(mlem, "PARALLEL_MIN_PAIRS", 10**15)
    ref = reconstruct(data, BOUNDS, Mlem3dConfig(stored_rows_mb=0.0))
    if parallel:
        assert mlem.numba.get_num_threads() > 1, "the parallel path needs two numba threads"
        monkeypatch.setattr(mlem, "PARALLEL_MIN_PAIRS", 0)
    calls = {"_matrix_pass": 0, "_stored_pass": 0}
    for name in calls:
        builds = getattr(mlem, name)

        def counted(*args, _name=name, _build=builds[parallel]):
            calls[_name] += 1
            return _build(*args)

        monkeypatch.setattr(mlem, name, {parallel: counted})
    cfg = Mlem3dConfig(stored_rows_mb=stored_mb, stored_format=stored_format)
    ours = reconstruct(data, BOUNDS, cfg)
    _assert_same_image(ours, ref)
    assert ours.background_cps == pytest.approx(ref.background_cps, rel=1e-6)
    # ln L sums log f_i over float32 rows: a build of the same rows compiled in another order of
    # operations moves it by ~1e-9 relative (seen in a cold-cache CI run); lost chunk sums, the
    # bug this guards, move it by orders of magnitude
    assert np.allclose(ours.log_likelihood, ref.log_likelihood, rtol=1e-6)
    iterations = cfg.coarse_iterations + cfg.fine_iterations * (len(ours.levels) - 1)
    readers = {"_matrix_pass": 1, "_stored_pass": 2}  # the passes that compute the rows
    for name, count in calls.items():
        expected = iterations - readers[name] * len(ours.levels) if name == reader else 0
        assert count == expected, name


def test_background_density_equals_its_numpy_quadrature():
    """The numba quadrature of :func:`background_density` against the numpy form it replaced
    (the same 64 Gauss-Legendre nodes), with the tail on and off (the 3D MLEM's core kernel)."""
    from gamma_loc.imaging.kinematics import klein_nishina
    from gamma_loc.system_model.near_field import background_density, kernel_table

    rng = np.random.default_rng(8)
    theta = rng.uniform(0.05, 3.1, 500)
    sigma = rng.uniform(0.02, 0.3, 500)
    energy = rng.choice([356.0, 662.0, 1332.0], 500)
    x, w = np.polynomial.legendre.leggauss(64)

    def integral(a, weight, lo, hi, use_kn):
        half = 0.5 * (hi - lo)
        th = lo[:, None] + half[:, None] * (x[None, :] + 1.0)
        k = weight[:, None] * np.exp(-((th - theta[:, None]) ** 2) * a[:, None])
        if use_kn:
            k = k * klein_nishina(energy[:, None], np.cos(th))
        return 0.5 * (k * np.sin(th) * w[None, :]).sum(axis=1) * half

    for tail_weight in (0.22, 0.0):
        kern = kernel_table(sigma, 1.2, 7.0, tail_weight)
        width = 1.0 / np.sqrt(2.0 * kern[:, 0])
        lo = np.clip(theta - 6.0 * width, 0.0, np.pi)
        hi = np.clip(theta + 6.0 * width, 0.0, np.pi)
        for use_kn in (True, False):
            ref = integral(kern[:, 0], kern[:, 1], lo, hi, use_kn) + integral(
                kern[:, 2], kern[:, 3], 0.0 * theta, 0.0 * theta + np.pi, use_kn
            )
            ours = background_density(theta, kern, energy, use_kn)
            assert np.max(np.abs(ours - ref) / ref) < 1e-12


def test_kernel_name_is_checked():
    with pytest.raises(ValueError, match="kernel"):
        Mlem3dConfig(kernel="gpu")
    with pytest.raises(ValueError, match="stored_format"):
        Mlem3dConfig(stored_format="csr")


def _row(name: str, value: float, unit: str = "s") -> BenchResult:
    return BenchResult(name=name, value=value, unit=unit, reference_value=1.0)


def test_compare_reads_a_saved_run_and_reports_the_change(tmp_path):
    saved = tmp_path / "run.json"
    doc = {"benchmarks": [_row("a", 2.0).as_dict(), _row("b", 100.0, "1/s").as_dict()]}
    saved.write_text(json.dumps(doc))
    rows = load_saved(str(saved))
    assert change(_row("a", 0.5), rows["a"]) == "x4.00 faster (was 2)"
    assert change(_row("b", 50.0, "1/s"), rows["b"]) == "x0.50 slower (was 100)"
    assert change(_row("a", 1.0, "ms"), rows["a"]).startswith("unit s -> ms")


def test_machine_reports_cores_and_load():
    m = machine()
    assert m["cores"] >= 1 and len(m["load_average"]) == 3 and m["numba_threads"] >= 1


@pytest.mark.parametrize("content", ["{not json", json.dumps({"benchmarks": [{"name": "a"}]})])
def test_compare_with_a_bad_file_is_one_line_exit_2(tmp_path, content):
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    res = run_cli(["bench", "--only", "planner_decision", "--compare", str(bad)])
    assert res.returncode == 2
    assert str(bad) in res.stderr and res.stderr.strip().count("\n") == 0
    with pytest.raises(CliError, match=r"bad\.json"):
        load_saved(str(bad))


def test_merged_trajectory_keeps_the_sensitivity(hits_and_poses):
    """A stop-and-go trajectory sampled every 0.25 s: runs of samples that stand still (to
    1e-6 m, with sub-micron jitter) become one sample; S(x) changes by < 1e-5 relative."""
    from gamma_loc.geometry.trajectory import Trajectory
    from gamma_loc.mapping.mlem3d.mlem import merged_trajectory, with_merged_trajectory

    parts, poses = hits_and_poses
    data = data_from_dwells(parts, poses, [40.0] * 5, "Cs-137")
    rng = np.random.default_rng(4)
    reps = 160  # 40 s of each dwell at 0.25 s
    positions = np.repeat(data.trajectory.positions, reps, axis=0)
    positions += rng.uniform(-4e-7, 4e-7, positions.shape)  # odometry rounding
    moving = np.linspace(0.0, 1.0, 40)[:, None] * np.array([[0.5, 0.0, 0.0]]) + [1.0, 2.0, 0.5]
    positions = np.concatenate([positions, moving])
    rotations = np.concatenate(
        [np.repeat(data.trajectory.rotations, reps, axis=0), np.repeat(np.eye(3)[None], 40, 0)]
    )
    data.trajectory = Trajectory(positions, rotations, np.full(len(positions), 0.25))
    merged = merged_trajectory(data.trajectory)
    assert len(merged) == 5 + 40  # each dwell one sample, every moving sample its own
    assert merged.weights.sum() == pytest.approx(data.trajectory.weights.sum(), rel=1e-12)
    points = np.random.default_rng(5).uniform(BOUNDS[0], BOUNDS[1], (500, 3))
    s_all = data.sensitivity(points)
    s_merged = with_merged_trajectory(data).sensitivity(points)
    assert np.max(np.abs(s_merged - s_all) / s_all) < 1e-5


def test_float32_exp_of_the_vector_rows_holds_5e_6_over_the_kernels_range():
    """The 3D rows' float32 exp (``_exp_neg``) against numpy's float64 exp on [-18, 0] (cutoff
    <= 6 sigma): the documented 4.5e-6 bound, and 2.4e-6 on the default cutoff's range."""
    from gamma_loc.mapping.mlem3d.mlem import _exp_neg

    x = np.concatenate([np.linspace(-18.0, 0.0, 20_001), [-4.5, -1e-7, 0.0]]).astype(np.float32)
    ours = np.array([_exp_neg(v) for v in x], dtype=np.float64)
    err = np.abs(ours / np.exp(x.astype(np.float64)) - 1.0)
    assert err.max() < 4.5e-6
    assert err[x >= -4.5].max() < 2.4e-6
