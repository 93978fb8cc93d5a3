"""The system model, the fit's kernels and the 3D MLEM against stored reference values.

The reference (``test/data/system_model_reference.npz``) holds fixed synthetic list-mode data
(cones of a point source plus random ones, seen from five camera poses) and what the kernels
gave on it when it was written: event values and gradients, sensitivities, the background
density, the scan's gains, the likelihood, the Fisher information, a 3D MLEM reconstruction and a
point-source fit. A refactoring of the kernels must give the same numbers (to 1e-12 relative;
the fit, which goes through an optimiser, to 1e-6). Regenerate only for a deliberate change of
the model: ``python test/test_system_model_reference.py --write``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from gamma_loc.estimation.apsl import FitConfig, fit_sources
from gamma_loc.estimation.likelihood import fisher_information, log_likelihood
from gamma_loc.estimation.scan import scan_gain
from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.imaging.world_cones import WorldCones
from gamma_loc.mapping.mlem3d.mlem import Mlem3dConfig, reconstruct
from gamma_loc.sim.world import Box
from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.response import ResponseModel

REFERENCE = Path(__file__).resolve().parent / "data" / "system_model_reference.npz"
SOURCE = np.array([1.5, 0.8, 0.6])
BOUNDS = np.array([[-1.0, -1.0, -0.5], [3.0, 3.0, 1.5]])
RESPONSE = ResponseModel("Cs-137", (2.28e-5, 5.47e-6, -3.27e-6, 1.30e-6), 0.0093, 661.657, 0.85)
# The scalar rows: the stored values predate the vectorised rows, which agree to ~1e-5
# (test_perf_kernels), not to this test's 1e-12.
MLEM = Mlem3dConfig(
    coarse_voxel_m=0.5, levels=2, coarse_iterations=6, fine_iterations=4, kernel="scalar"
)


def _make_inputs(n: int = 400, seed: int = 7) -> dict[str, np.ndarray]:
    """Cones of a source at SOURCE (70 %) and random cones, from five poses."""
    rng = np.random.default_rng(seed)
    poses = [
        make_pose(p, rpy_to_matrix(*rng.uniform(-3, 3, 3)))
        for p in ([0, 0, 0.5], [2.5, 0, 0.5], [2.5, 2.5, 0.5], [0, 2.5, 0.5], [1.2, -0.8, 1.0])
    ]
    which = rng.integers(0, len(poses), n)
    rot = np.array([poses[k][:3, :3] for k in which])
    apex = np.array([poses[k][:3, 3] for k in which]) + rng.uniform(-0.01, 0.01, (n, 3))
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    sigma = rng.uniform(0.05, 0.15, n)
    u = SOURCE - apex
    u /= np.linalg.norm(u, axis=1)[:, None]
    true_theta = np.arccos(np.clip((u * axis).sum(axis=1), -1, 1))
    from_source = rng.random(n) < 0.7
    theta = np.where(
        from_source, true_theta + sigma * rng.normal(size=n), rng.uniform(0.2, 2.8, n)
    )
    return {
        "apex": apex,
        "axis": axis,
        "cos_theta": np.cos(np.clip(theta, 0.0, np.pi)),
        "sigma": sigma,
        "energy": rng.uniform(600.0, 662.0, n),
        "rotation": rot,
        "positions": np.array([p[:3, 3] for p in poses]),
        "rotations": np.array([p[:3, :3] for p in poses]),
        "weights": rng.uniform(10.0, 30.0, len(poses)),
        "points": np.array([[1.4, 0.9, 0.5], [-0.5, 2.0, 1.2], [2.2, 2.2, 0.1], [0.3, 0.2, 0.6]]),
        "candidates": rng.uniform(BOUNDS[0], BOUNDS[1], (40, 3)),
    }


def _data(inp: dict[str, np.ndarray]) -> ListModeData:
    n = len(inp["sigma"])
    cones = WorldCones(
        inp["apex"],
        inp["axis"],
        inp["cos_theta"],
        inp["sigma"],
        inp["energy"],
        np.zeros(n),
        inp["rotation"],
        inp["apex"].copy(),
    )
    traj = Trajectory(inp["positions"], inp["rotations"], inp["weights"])
    return ListModeData(cones, traj, RESPONSE)


def _outputs(inp: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    data = _data(inp)
    pts = inp["points"]
    t, dt = data.values(pts, want_grad=True)
    s, ds = data.sensitivity(pts, want_grad=True)
    scene = data.with_scene([Box([0.8, 0.2, 0.0], [1.1, 1.4, 1.2], "concrete")])
    ts = scene.values(pts)
    ss = scene.sensitivity(pts)
    a = np.array([60.0, 5.0]) * 3.7e4
    lam = data.beta * 0.3 + t[:, :2] @ a
    gain, act = scan_gain(data, inp["candidates"], lam)
    ll = log_likelihood(data, pts[:2], a, 0.3)
    info = fisher_information(data, pts[:2], a, 0.3)
    rec = reconstruct(data, BOUNDS, MLEM, "Cs-137")
    fit = fit_sources(data, BOUNDS, FitConfig(max_sources=2))
    return {
        "values": t,
        "values_grad": dt,
        "sensitivity": s,
        "sensitivity_grad": ds,
        "scene_values": ts,
        "scene_sensitivity": ss,
        "beta": data.beta,
        "scan_gain": gain,
        "scan_activity": act,
        "log_likelihood": np.array([ll]),
        "fisher": info,
        "mlem_centres": rec.voxels.centres,
        "mlem_activity": rec.activity_bq,
        "mlem_sensitivity": rec.sensitivity,
        "mlem_trace": np.array(rec.log_likelihood),
        "mlem_background": np.array([rec.background_cps]),
        "fit_positions": np.array([src.position for src in fit.sources]).reshape(-1, 3),
        "fit_activity": np.array([src.activity_uci for src in fit.sources]),
    }


INPUT_KEYS = tuple(_make_inputs(4).keys())
LOOSE = {"fit_positions", "fit_activity"}  # through L-BFGS-B


@pytest.fixture(scope="module")
def stored():
    ref = np.load(REFERENCE)
    inp = {k: ref[f"in_{k}"] for k in INPUT_KEYS}
    return inp, {k[4:]: ref[k] for k in ref.files if k.startswith("out_")}


def test_the_reference_data_have_a_source_the_fit_finds(stored):
    _, ref = stored
    assert len(ref["fit_positions"]) >= 1
    assert np.linalg.norm(ref["fit_positions"][0] - SOURCE) < 0.2


def test_kernels_give_the_stored_values(stored):
    inp, ref = stored
    out = _outputs(inp)
    assert set(out) == set(ref)
    for key, want in ref.items():
        got = out[key]
        assert got.shape == want.shape, key
        if key in LOOSE:
            np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6, err_msg=key)
        else:
            scale = float(np.abs(want).max()) if want.size else 0.0
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14 * scale, err_msg=key)


def _write() -> None:
    inp = _make_inputs()
    out = _outputs(inp)
    REFERENCE.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        REFERENCE,
        **{f"in_{k}": v for k, v in inp.items()},
        **{f"out_{k}": v for k, v in out.items()},
    )
    print(f"wrote {REFERENCE}: " + ", ".join(f"{k} {v.shape}" for k, v in out.items()))


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python test/test_system_model_reference.py --write")
    _write()
