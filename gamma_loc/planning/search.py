"""Greedy heading search (paper eq. 7, 12, 13): the next waypoint that maximises J.

Candidates are ``p + d (cos phi cos psi, cos phi sin psi, sin phi)`` (eq. 7). A global grid over
(psi, phi) finds the basin, then a shrinking local grid around the best few cells refines it. The
objective adds each candidate's FIM to the information accumulated at past dwells (DESIGN.md s.7):
``J = ln tr(A_R + FIM_R(c)) - ln tr((A_B + FIM_B(c))^-1)``. Infeasible candidates (outside the
bounds, whose straight path enters the stand-off sphere around the estimate or another known
source (a robot already inside one: whose path gets closer), or whose straight path crosses an
obstacle) score -inf. Everything is vectorised over candidates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gamma_loc.planning.environment import Environment, segment_distance_sq
from gamma_loc.planning.fisher import bearing_gradients, sym_entries

_HALF_PI = np.pi / 2


@dataclass(frozen=True)
class SearchSettings:
    n_azimuth: int = 72  # global grid over psi in [-pi, pi): 5 deg
    n_elevation: int = 37  # global grid over phi in [-pi/2, pi/2]: 5 deg (3D mode only)
    refine_iterations: int = 6  # local grid halvings: 5 deg / 2^6 < 0.1 deg
    refine_points: int = 5  # local grid is refine_points^2 (3D) or refine_points (planar)
    seeds: int = 3  # best grid cells refined independently (guards against a second basin)

    def __post_init__(self) -> None:
        if self.n_azimuth < 8 or self.n_elevation < 3:
            raise ValueError("heading grid needs n_azimuth >= 8 and n_elevation >= 3")
        if self.refine_points < 3 or self.refine_points % 2 == 0:
            raise ValueError("refine_points must be odd and >= 3")
        if self.refine_iterations < 0 or self.seeds < 1:
            raise ValueError("refine_iterations must be >= 0 and seeds >= 1")


@dataclass(frozen=True)
class Candidate:
    """The chosen waypoint of one heading search."""

    goal: np.ndarray  # (3,) map frame
    azimuth: float  # psi, rad
    elevation: float  # phi, rad
    step_m: float
    objective: float  # J at the goal
    evaluations: int  # candidates scored


@dataclass(frozen=True)
class SearchProblem:
    """Everything one decision needs; the FIM sums are about the current source estimate."""

    position: np.ndarray  # (3,) where the robot stands
    source: np.ndarray  # (3,) source estimate
    info_range: np.ndarray  # (3, 3) accumulated FIM_R of past dwells
    info_bearing: np.ndarray  # (3, 3) accumulated FIM_B of past dwells (+ prior)
    q0_dt: float  # Q0 * dt expected at the next dwell (photons at 1 m)
    sigma_b: float  # bearing sigma expected at the next dwell, rad
    environment: Environment
    standoff_m: float = 1.0
    planar: bool = False
    # other known sources (m, 3): the stand-off holds around them too, along the whole path (a
    # free-moving camera records on every leg; a camera that lingers beside a source it is not
    # serving makes the fit refuse that source there, and a robot has no business there either)
    keep_clear: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


def clear_of(position: np.ndarray, c: np.ndarray, point: np.ndarray, standoff_m: float):
    """Per candidate (N, 3): neither it nor the straight path to it enters the stand-off sphere
    around ``point``. A robot already inside it (the estimate moved towards it, e.g. a one-dwell
    map's ray fragment 1 m away) may take any path that gets no closer, so that it can leave
    instead of finding no feasible waypoint at any step."""
    here = position - point
    floor = min(standoff_m**2, float(here @ here))
    r = c - point
    ok = np.einsum("ni,ni->n", r, r) >= floor
    if ok.any():
        ok[ok] = segment_distance_sq(position, c[ok], point) >= floor * (1 - 1e-9)
    return ok


def headings_to_offsets(azimuth: np.ndarray, elevation: np.ndarray, step: float) -> np.ndarray:
    """Eq. 7 displacement for headings, shape (N, 3)."""
    ce = np.cos(elevation)
    return step * np.stack([ce * np.cos(azimuth), ce * np.sin(azimuth), np.sin(elevation)], axis=1)


def score(problem: SearchProblem, candidates: np.ndarray) -> np.ndarray:
    """J at candidate waypoints (N, 3); -inf where infeasible."""
    c = np.asarray(candidates, dtype=np.float64)
    r = c - problem.source
    norm2 = np.einsum("ni,ni->n", r, r)
    tr_r = np.trace(problem.info_range) + 4.0 * problem.q0_dt / np.maximum(norm2, 1e-12) ** 2

    g_az, g_el = bearing_gradients(r)
    w = 1.0 / problem.sigma_b**2
    a0, b0, c0, d0, e0, f0 = sym_entries(problem.info_bearing)
    a = a0 + w * (g_az[:, 0] ** 2 + g_el[:, 0] ** 2)
    b = b0 + w * (g_az[:, 1] ** 2 + g_el[:, 1] ** 2)
    cc = c0 + w * (g_el[:, 2] ** 2)  # g_az has no z component
    d = d0 + w * (g_az[:, 0] * g_az[:, 1] + g_el[:, 0] * g_el[:, 1])
    e = e0 + w * (g_el[:, 0] * g_el[:, 2])
    f = f0 + w * (g_el[:, 1] * g_el[:, 2])
    m00 = b * cc - f * f
    det = a * m00 - d * (d * cc - f * e) + e * (d * f - b * e)
    adj = m00 + (a * cc - e * e) + (a * b - d * d)

    ok = problem.environment.inside(c, planar=problem.planar)
    # The stand-off sphere is never entered, by the waypoint nor by the straight path to it (a
    # 4 m step must not hop across a 2 m circle), around the estimate and every other source.
    p = np.asarray(problem.position, dtype=np.float64)
    for point in (problem.source, *np.asarray(problem.keep_clear, float).reshape(-1, 3)):
        if ok.any():
            ok[ok] = clear_of(p, c[ok], point, problem.standoff_m)
    ok &= det > 0
    if problem.environment.obstacles and ok.any():
        ok[ok] = problem.environment.path_clear(problem.position, c[ok])
    with np.errstate(divide="ignore", invalid="ignore"):
        j = np.log(tr_r) - np.log(adj / det)
    return np.where(ok & np.isfinite(j), j, -np.inf)


def heading_grid(settings: SearchSettings, planar: bool) -> tuple[np.ndarray, np.ndarray]:
    az = -np.pi + np.arange(settings.n_azimuth) * (2 * np.pi / settings.n_azimuth)
    if planar:
        return az, np.zeros_like(az)
    el = np.linspace(-_HALF_PI, _HALF_PI, settings.n_elevation)
    aa, ee = np.meshgrid(az, el, indexing="ij")
    return aa.ravel(), ee.ravel()


def search_heading(
    problem: SearchProblem, step: float, settings: SearchSettings | None = None
) -> Candidate | None:
    """Eq. 13 for one step size: the best feasible heading, or None when none is feasible."""
    s = settings or SearchSettings()
    p = np.asarray(problem.position, dtype=np.float64)
    az, el = heading_grid(s, problem.planar)
    j = score(problem, p + headings_to_offsets(az, el, step))
    evaluations = len(j)
    if not np.isfinite(j).any():
        return None

    order = np.argsort(-j)[: s.seeds]
    order = order[np.isfinite(j[order])]
    best_az, best_el, best_j = az[order], el[order], j[order]
    span_az = 2 * np.pi / s.n_azimuth
    span_el = 0.0 if problem.planar else np.pi / (s.n_elevation - 1)
    offsets = np.linspace(-1.0, 1.0, s.refine_points)
    if problem.planar:
        dz_az, dz_el = offsets, np.zeros_like(offsets)
    else:
        oa, oe = np.meshgrid(offsets, offsets, indexing="ij")
        dz_az, dz_el = oa.ravel(), oe.ravel()

    for _ in range(s.refine_iterations):
        # One local grid per seed, all seeds scored in one batch.
        cand_az = (best_az[:, None] + span_az * dz_az[None, :]).ravel()
        cand_el = np.clip(best_el[:, None] + span_el * dz_el[None, :], -_HALF_PI, _HALF_PI).ravel()
        jj = score(problem, p + headings_to_offsets(cand_az, cand_el, step))
        evaluations += len(jj)
        jj = jj.reshape(len(best_az), -1)
        k = np.argmax(jj, axis=1)
        rows = np.arange(len(best_az))
        improved = jj[rows, k] > best_j
        best_az = np.where(improved, cand_az.reshape(jj.shape)[rows, k], best_az)
        best_el = np.where(improved, cand_el.reshape(jj.shape)[rows, k], best_el)
        best_j = np.where(improved, jj[rows, k], best_j)
        span_az /= 2
        span_el /= 2

    i = int(np.argmax(best_j))
    psi = float(np.angle(np.exp(1j * best_az[i])))  # wrap to [-pi, pi]
    phi = float(best_el[i])
    goal = p + headings_to_offsets(np.array([psi]), np.array([phi]), step)[0]
    return Candidate(goal, psi, phi, float(step), float(best_j[i]), evaluations)
