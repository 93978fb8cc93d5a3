"""``fit_update_10k_events``, ``fit_update_100k_events``: one update of the mission's estimate.

The update a mapper makes after a dwell (:func:`gamma_loc.estimation.update.fit_update`): the
previous fit and a map component as seeds, the search on a stratified subset of at most
``max_fit_events`` events, Fisher-scoring polish and covariance on all events. Issue 15's budget:
<= 2 s for 100k events.

Data: a 500 uCi-like point source seen from 8 stationary dwells 2-5 m away, with cones drawn
from the model's own kernel (each cone's half-angle is the angle to the source plus a Gaussian
error of its sigma, 3-6 deg; 10 % background cones point anywhere): any number of independent
events in a second, where the Monte Carlo camera takes minutes per thousand.

Reference on the same data and seeds: the fit as it was before (``apsl.refit``: activities by
EM, then a joint L-BFGS-B refinement of every parameter on all events, scipy). The note gives
the distance between the two estimates, the position sigma (Fisher, all events) and the one the
subset alone would give.
"""

from __future__ import annotations

import math

import numpy as np

from gamma_loc.estimation.apsl import refit
from gamma_loc.estimation.update import UpdateConfig, fit_update, stratified_subset
from gamma_loc.eval.bench import Benchmark, BenchResult, median_time
from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.imaging.world_cones import WorldCones
from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.response import load_response

TARGET_S = 2.0  # issue 15: a 100k-event mission updates within 2 s
SOURCE = np.array([7.0, 8.0, 6.0])
BOUNDS = np.array([[0.0, 0.0, 0.0], [15.0, 15.0, 15.0]])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def synthetic_data(n_events: int, seed: int = 0) -> ListModeData:
    """``n_events`` cones of a point source at :data:`SOURCE` from 8 dwells (see the module
    docstring), as the fit sees them."""
    rng = np.random.default_rng(seed)
    k = 8
    ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
    dist = np.linspace(2.0, 5.0, k)
    cams = SOURCE + np.stack([dist * np.cos(ang), dist * np.sin(ang), 0.3 * np.sin(ang)], 1)
    poses = [make_pose(c, rpy_to_matrix(0.0, 0.0, a)) for c, a in zip(cams, ang, strict=True)]
    # events per dwell as the sensitivity would have them (~1/r^2), every dwell 60 s
    w = 1.0 / dist**2
    which = rng.choice(k, n_events, p=w / w.sum())
    apex = cams[which] + rng.normal(0.0, 0.01, (n_events, 3))
    to_src = _unit(SOURCE - apex)
    background = rng.random(n_events) < 0.10
    to_src[background] = _unit(rng.normal(size=(int(background.sum()), 3)))
    sigma = np.deg2rad(rng.uniform(3.0, 6.0, n_events))
    theta = np.deg2rad(rng.uniform(25.0, 110.0, n_events))
    # an axis at angle theta (+ error) from the source direction, random azimuth about it
    helper = np.where(np.abs(to_src[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    e1 = _unit(np.cross(to_src, helper))
    e2 = np.cross(to_src, e1)
    phi = rng.uniform(0, 2 * np.pi, n_events)
    t_true = theta + rng.normal(0.0, 1.0, n_events) * sigma
    axis = np.cos(t_true)[:, None] * to_src + np.sin(t_true)[:, None] * (
        np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
    )
    rot = np.stack([poses[j][:3, :3] for j in which])
    cones = WorldCones(
        apex=apex,
        axis=_unit(axis),
        cos_theta=np.cos(theta),
        sigma=sigma,
        energy=np.full(n_events, 661.7),
        time=np.sort(rng.uniform(0, 480.0, n_events)),
        rotation=rot,
        camera=cams[which],
    )
    traj = Trajectory.from_poses(poses, [60.0] * k)
    return ListModeData(cones, traj, load_response("Cs-137"))


def _runner(n_events: int):
    def run(quick: bool) -> BenchResult:
        data = synthetic_data(n_events)
        previous = SOURCE + np.array([0.04, -0.03, 0.02])  # the last update's estimate
        seeds = SOURCE + np.array([[0.06, 0.05, -0.04]])  # the map's component
        cfg = UpdateConfig()
        res = fit_update(data, BOUNDS, seeds, previous[None, :], cfg)

        def ours():
            return fit_update(data, BOUNDS, seeds, previous[None, :], cfg)

        def reference():
            return refit(data, BOUNDS, previous[None, :])

        repeats = 3 if quick else 5
        t_ours = median_time(ours, repeats=repeats, warmup=1)
        t_ref = median_time(reference, repeats=1 if quick else 3, warmup=1)
        ref = reference()
        src = res.sources[0] if res.sources else None
        agree = (
            math.nan
            if src is None
            else float(np.linalg.norm(src.position - ref.sources[0].position))
        )
        sigma = math.nan if src is None else src.position_sigma_m
        sub_n = stratified_subset(data, cfg.max_fit_events).n
        note = (
            f"K={res.k}, {n_events} events (search on {sub_n}); agrees with the reference within "
            f"{agree * 1e3:.2f} mm; sigma {sigma * 1e3:.2f} mm (the subset alone: "
            f"{sigma * math.sqrt(n_events / sub_n) * 1e3:.2f} mm); error "
            f"{np.linalg.norm(src.position - SOURCE) * 1e3 if src else math.nan:.2f} mm"
        )
        return BenchResult(
            name=f"fit_update_{n_events // 1000}k_events",
            value=t_ours,
            unit="s",
            reference_value=t_ref,
            target=TARGET_S,
            note=note,
        )

    return run


BENCHMARKS = [
    Benchmark("fit_update_10k_events", _runner(10_000)),
    Benchmark("fit_update_100k_events", _runner(100_000)),
]
