"""``planner_decision`` benchmark: one full planner decision (DESIGN.md s.8 target <= 20 ms).

A decision = accumulate the FIMs of 12 past dwells about the estimate, choose the adaptive step,
search the heading on the 72 x 37 global grid, refine three seeds over six halvings. Ours scores
candidates with closed-form 3x3 cofactors; the reference runs the same search with straightforward
numpy (per-candidate 3x3 matrices, ``np.linalg.inv``, ``np.trace``) on the same data.
"""

from __future__ import annotations

import numpy as np

from gamma_loc.eval.bench import Benchmark, BenchResult, median_time
from gamma_loc.planning.environment import Environment
from gamma_loc.planning.mission import DwellObservation, Mission, MissionConfig, SourceEstimate
from gamma_loc.planning.search import SearchSettings, headings_to_offsets

TARGET_S = 0.020
_SOURCE = np.array([7.5, 7.5, 7.5])
_Q0 = 626.0


def _mission() -> Mission:
    env = Environment.from_bounds([[0, 0, 0], [15, 15, 15]])
    mission = Mission(MissionConfig(env, q0=_Q0), start_time=0.0)
    rng = np.random.default_rng(42)
    p = np.array([1.5, 2.0, 3.0])
    for k in range(12):
        u = _SOURCE - p
        mission.add_dwell(DwellObservation(p.copy(), 40.0 * k, 40.0 * k + 30.0, 500, u))
        p = np.clip(p + rng.normal(0, 0.7, 3) + 0.1 * u, 0.5, 14.5)
    mission.set_estimates([SourceEstimate(_SOURCE + 0.1, 0.4)])
    return mission


def _reference_decision(mission: Mission, position: np.ndarray) -> np.ndarray:
    """The same decision in plain numpy: general 3x3 algebra per candidate."""
    cfg = mission.config
    s = np.asarray(mission.estimate.position)
    past = np.array([d.position for d in mission.dwells])
    dts = np.array([d.duration for d in mission.dwells])

    def fims(r, q0_dt):
        n2 = np.sum(r * r, axis=1)
        rho2 = r[:, 0] ** 2 + r[:, 1] ** 2
        rho = np.sqrt(rho2)
        fr = 4 * q0_dt[:, None, None] * np.einsum("ni,nj->nij", r, r) / (n2**3)[:, None, None]
        g_az = np.stack([r[:, 1], -r[:, 0], np.zeros(len(r))], 1) / rho2[:, None]
        g_el = np.stack([r[:, 0] * r[:, 2], r[:, 1] * r[:, 2], -rho2], 1) / (rho * n2)[:, None]
        fb = (np.einsum("ni,nj->nij", g_az, g_az) + np.einsum("ni,nj->nij", g_el, g_el)) / (
            cfg.sigma_b**2
        )
        return fr, fb

    fr_k, fb_k = fims(past - s, _Q0 * dts)
    a_r = fr_k.sum(0)
    a_b = fb_k.sum(0) + np.eye(3) * cfg.bearing_prior
    step = cfg.step.choose(len(mission.decisions), a_r, a_b).step_m
    env = cfg.environment
    lo = np.asarray(env.lo) + env.margin
    hi = np.asarray(env.hi) - env.margin
    q0_dt = _Q0 * mission.next_dwell_s()

    def j_of(az, el):
        c = position + headings_to_offsets(az, el, step)
        fr, fb = fims(c - s, np.full(len(c), q0_dt))
        jj = np.log(np.trace(a_r + fr, axis1=1, axis2=2)) - np.log(
            np.trace(np.linalg.inv(a_b + fb), axis1=1, axis2=2)
        )
        ok = np.all((c >= lo) & (c <= hi), axis=1)
        ok &= np.sum((c - s) ** 2, axis=1) >= cfg.standoff_m**2
        return np.where(ok, jj, -np.inf)

    st = SearchSettings()
    az, el = np.meshgrid(
        -np.pi + np.arange(st.n_azimuth) * 2 * np.pi / st.n_azimuth,
        np.linspace(-np.pi / 2, np.pi / 2, st.n_elevation),
        indexing="ij",
    )
    az, el = az.ravel(), el.ravel()
    j = j_of(az, el)
    seeds = np.argsort(-j)[: st.seeds]
    best = []
    for i in seeds:
        ba, be, bj = az[i], el[i], j[i]
        sa, se = 2 * np.pi / st.n_azimuth, np.pi / (st.n_elevation - 1)
        off = np.linspace(-1, 1, st.refine_points)
        for _ in range(st.refine_iterations):
            oa, oe = np.meshgrid(off, off, indexing="ij")
            ca = ba + sa * oa.ravel()
            ce = np.clip(be + se * oe.ravel(), -np.pi / 2, np.pi / 2)
            jj = j_of(ca, ce)
            k = int(np.argmax(jj))
            if jj[k] > bj:
                ba, be, bj = ca[k], ce[k], jj[k]
            sa, se = sa / 2, se / 2
        best.append((bj, ba, be))
    bj, ba, be = max(best)
    return position + headings_to_offsets(np.array([ba]), np.array([be]), step)[0]


def _run(quick: bool) -> BenchResult:
    mission = _mission()
    position = mission.dwells[-1].position.copy()

    def ours():
        # decide() appends to the mission; time it on a fresh copy of the decision list.
        mission.decisions.clear()
        return mission.decide(480.0, position).goal

    repeats = 5 if quick else 30
    t_ours = median_time(ours, repeats=repeats, warmup=2)

    def reference():
        mission.decisions.clear()  # the same decision index t as ours
        return _reference_decision(mission, position)

    t_ref = median_time(reference, repeats=repeats, warmup=1)
    goal_ours = ours()
    goal_ref = reference()
    agree = float(np.linalg.norm(goal_ours - goal_ref))
    return BenchResult(
        name="planner_decision",
        value=t_ours,
        unit="s",
        reference_value=t_ref,
        target=TARGET_S,
        note=f"12 past dwells, 3D grid 72x37 + 3x6 refinements; goals agree within {agree:.1e} m",
    )


BENCHMARKS = [Benchmark("planner_decision", _run)]
