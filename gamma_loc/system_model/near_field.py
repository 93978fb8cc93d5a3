"""Near-field list-mode system model in world coordinates (numba).

For an event i (apex a_i, cone axis n_i, cone angle theta_i, width sigma_i, energy E_i, camera
rotation R_i) and a point x in the map, with d = x - a_i, r = |d|, u = d / r, c = u . n_i:

    t_i(x) = g_i(x) * K_i(c)
    g_i(x) = A(R_i^T u) exp(-mu_air r) / (4 pi r^2)                (expected events / s / Bq)
    A(w)   = f0 + f1 |w_z| + f2 w_z^2 + f3 |w_x w_y|               (effective area, m^2)
    K_i(c) = R_i(acos c - theta_i) KN(E_i, c)                     (ring kernel)
    R_i(d) = (1 - e) N(d; s1 sigma_i) + e N(d; s2 sigma_i)         (core + tail)

The ring profile has a tail: on the Monte Carlo camera the pulls (geometric minus kinematic angle,
over the imager's sigma) are a 1.2-sigma core holding ~78 % of the cones plus a ~7-sigma tail
(wrong sequences, incomplete absorption inside the window). A bare Gaussian leaves that fifth of
a source's cones to the flat background term, which biases fitted activities low and grows
satellite "sources" around real ones. Per event the kernel is stored as (a1, w1, a2, w2):
R = w1 exp(-a1 d^2) + w2 exp(-a2 d^2).

A(w) is the per-decay effective area for imaged events in the window (:mod:`area`; its
coefficients are calibrated on the Monte Carlo camera, :mod:`gamma_loc.system_model.response`).
g is computed in one place, :func:`point_geometry`, for the fit's kernels here and the 3D MLEM's
rows (:mod:`gamma_loc.mapping.mlem3d.mlem`, which takes the air term's series). Factors of
t_i that do not depend on x cancel in list-mode MLEM and in the point-source likelihood as long
as the background term uses the same kernel (:func:`background_density`), so K is left
unnormalised.

The sensitivity of x is the same geometry integrated along the trajectory (camera centre,
rotation, live seconds per sample): S(x) = sum_m w_m A(R_m^T u_m) exp(-mu r_m) / (4 pi r_m^2),
the expected number of imaged events per becquerel at x.

Gradients with respect to x are analytic (the fit's optimiser and its Fisher information use
them). Distances are clamped to ``r_min`` (a source cannot sit inside the camera). The kernels
take grouped arrays (:class:`EventArrays`, :class:`PoseSamples`) and the model's constants
(:class:`ModelConstants`) as numba-typed named tuples; :func:`event_values` and
:func:`trajectory_sensitivity` allocate the outputs and pick the serial or parallel build.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from gamma_loc.imaging.kinematics import ELECTRON_MASS_KEV
from gamma_loc.jit import serial_and_parallel
from gamma_loc.system_model.area import area_slope, camera_area
from gamma_loc.system_model.response import ResponseModel
from gamma_loc.system_model.settings import ModelSettings

FOUR_PI = 4.0 * math.pi
NO_BOXES = np.zeros((0, 7))


class ModelConstants(NamedTuple):
    """What the kernels need of the response and the settings (a numba-typed tuple)."""

    f: np.ndarray  # (4,) effective-area coefficients, m^2 per decay (:mod:`area`)
    mu: float  # air attenuation, 1/m
    r_min: float  # distances below this are clamped
    use_kn: bool  # Klein-Nishina factor in the ring kernel
    boxes: np.ndarray  # (B, 7) known attenuating boxes (:func:`scene_boxes`), often none

    @classmethod
    def of(
        cls,
        response: ResponseModel,
        settings: ModelSettings | None = None,
        boxes: np.ndarray = NO_BOXES,
    ) -> ModelConstants:
        s = settings or ModelSettings()
        return cls(
            np.ascontiguousarray(response.f, dtype=np.float64),
            float(response.mu_air_per_m),
            float(s.r_min_m),
            bool(s.klein_nishina),
            np.ascontiguousarray(boxes, dtype=np.float64).reshape(-1, 7),
        )


class EventArrays(NamedTuple):
    """Per-event constants of the list-mode data (contiguous float64)."""

    apex: np.ndarray  # (n, 3) m, map frame
    axis: np.ndarray  # (n, 3) unit, map frame
    theta: np.ndarray  # (n,) cone angle, rad
    kern: np.ndarray  # (n, 4) ring profile (a1, w1, a2, w2), :func:`kernel_table`
    energy: np.ndarray  # (n,) keV
    rot: np.ndarray  # (n, 3, 3) camera -> map


class PoseSamples(NamedTuple):
    """A trajectory's samples: camera positions (m, 3), rotations (m, 3, 3), live s (m,)."""

    positions: np.ndarray
    rotations: np.ndarray
    weights: np.ndarray


@njit(cache=True, fastmath=True)
def klein_nishina_ratio(k, c):
    """Klein-Nishina up to a constant (2 at c = 1) for k = E / m_e c^2 and c = cos(theta)."""
    p = 1.0 / (1.0 + k * (1.0 - c))
    return p * p * p + p - p * p * (1.0 - c * c)


@njit(cache=True, fastmath=True)
def _kn_and_slope(e0, c):
    """Klein-Nishina (up to a constant, 2 at c = 1) and its derivative in c = cos(theta)."""
    k = e0 / ELECTRON_MASS_KEV
    p = 1.0 / (1.0 + k * (1.0 - c))
    dp = k * p * p
    s2 = 1.0 - c * c
    kn = klein_nishina_ratio(k, c)
    dkn = 3.0 * p * p * dp + dp - 2.0 * p * dp * s2 + 2.0 * p * p * c
    return kn, dkn


@njit(cache=True, fastmath=True)
def radial_term(mu, r, series):
    """exp(-mu r) / (4 pi r^2). With ``series`` the exponential is its second-order series
    (the 3D MLEM's inner loop: mu r < 0.2 in any room, 0.1 % off at 0.2)."""
    if series:
        mr = mu * r
        air = 1.0 - mr + 0.5 * mr * mr
    else:
        air = math.exp(-mu * r)
    return air / (FOUR_PI * r * r)


@njit(cache=True, fastmath=True)
def point_geometry(rot, f, mu, ux, uy, uz, r, series):
    """g = A(R^T u) exp(-mu r) / (4 pi r^2) for the unit vector u and the (clamped) distance r
    (see the module doc); returns (g, area, radial, wx, wy, wz). The one implementation of g:
    the fit's kernels (:func:`geometry_term`) and the 3D MLEM's rows use it."""
    area, wx, wy, wz = camera_area(rot, ux, uy, uz, f)
    radial = radial_term(mu, r, series)
    return area * radial, area, radial, wx, wy, wz


@njit(cache=True, fastmath=True)
def geometry_term(dx, dy, dz, rot, model, want_grad, grad):
    """g for d = x - apex (see module doc); writes dg/dx into ``grad`` when ``want_grad``.

    Returns (g, r, ux, uy, uz)."""
    r_true = math.sqrt(dx * dx + dy * dy + dz * dz)
    if r_true > 1e-12:
        ux, uy, uz = dx / r_true, dy / r_true, dz / r_true
    else:
        ux, uy, uz = 0.0, 0.0, 1.0
    r_min = model.r_min
    mu = model.mu
    r = max(r_true, r_min)
    g, area, radial, wx, wy, wz = point_geometry(rot, model.f, mu, ux, uy, uz, r, False)
    if want_grad:
        # dA/dw, turned to the map (dA/du = R dA/dw); project out the radial part, divide by r
        sx, sy, sz = area_slope(model.f, wx, wy, wz)
        qx = rot[0, 0] * sx + rot[0, 1] * sy + rot[0, 2] * sz
        qy = rot[1, 0] * sx + rot[1, 1] * sy + rot[1, 2] * sz
        qz = rot[2, 0] * sx + rot[2, 1] * sy + rot[2, 2] * sz
        qu = qx * ux + qy * uy + qz * uz
        dr = radial * (-mu - 2.0 / r) * area if r_true >= r_min else 0.0
        grad[0] = (qx - qu * ux) / r * radial + dr * ux
        grad[1] = (qy - qu * uy) / r * radial + dr * uy
        grad[2] = (qz - qu * uz) / r * radial + dr * uz
    return g, r, ux, uy, uz


@njit(cache=True, fastmath=True)
def ring_term(c, theta_i, kern, e0, use_kn):
    """(K, dK/dc) of the ring kernel at c = cos(geometric angle); ``kern`` = (a1, w1, a2, w2)."""
    c = min(1.0, max(-1.0, c))
    th = math.acos(c)
    delta = th - theta_i
    d2 = delta * delta
    g1 = kern[1] * math.exp(-d2 * kern[0])
    g2 = kern[3] * math.exp(-d2 * kern[2])
    gauss = g1 + g2
    sin_t = math.sqrt(max(1.0 - c * c, 1e-18))
    # d R / dc = dR/dtheta * dtheta/dc, dtheta/dc = -1 / sin
    dgauss = 2.0 * delta * (g1 * kern[0] + g2 * kern[2]) / sin_t
    if use_kn:
        kn, dkn = _kn_and_slope(e0, c)
        return gauss * kn, dgauss * kn + gauss * dkn
    return gauss, dgauss


@njit(cache=True, fastmath=True)
def path_transmission(p, q, boxes):
    """exp(-sum_b mu_b chord_b) along the segment p -> q (3,); ``boxes`` rows (lo xyz, hi xyz,
    mu/m).

    Attenuation by a known scene is optional (no rows: 1). Its derivative is left out of the
    gradients: the transmission changes little as a source moves, except across a box's edge."""
    nb = boxes.shape[0]
    if nb == 0:
        return 1.0
    d0 = q[0] - p[0]
    d1 = q[1] - p[1]
    d2 = q[2] - p[2]
    length = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    optical = 0.0
    for b in range(nb):
        t_lo = 0.0
        t_hi = 1.0
        inside = True
        for a in range(3):
            d = d0 if a == 0 else (d1 if a == 1 else d2)
            lo = boxes[b, a]
            hi = boxes[b, 3 + a]
            if abs(d) < 1e-300:
                if p[a] < lo or p[a] > hi:
                    inside = False
                    break
                continue
            t1 = (lo - p[a]) / d
            t2 = (hi - p[a]) / d
            if t1 > t2:
                t1, t2 = t2, t1
            t_lo = max(t_lo, t1)
            t_hi = min(t_hi, t2)
            if t_hi <= t_lo:
                inside = False
                break
        if inside:
            optical += boxes[b, 6] * (t_hi - t_lo) * length
    return math.exp(-optical)


@njit(cache=True, fastmath=True)
def seen_geometry(p, q, rot, model, want_grad, grad):
    """:func:`geometry_term` of a point q (3,) seen from p (3,) (an apex or a camera position),
    times the known boxes' transmission along p -> q (also applied to ``grad``)."""
    g, r, ux, uy, uz = geometry_term(
        q[0] - p[0], q[1] - p[1], q[2] - p[2], rot, model, want_grad, grad
    )
    if model.boxes.shape[0]:
        tr = path_transmission(p, q, model.boxes)
        g *= tr
        if want_grad:
            grad *= tr
    return g, r, ux, uy, uz


def _event_point_values(events, points, model, want_grad, t_out, grad_out):
    """t_out[i, k] = t_i(points[k]); grad_out[i, k] = dt_i/dx at points[k] (if want_grad)."""
    apex, axis = events.apex, events.axis
    for i in prange(events.theta.size):
        g3 = np.zeros(3)
        ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
        for k in range(points.shape[0]):
            g, r, ux, uy, uz = seen_geometry(
                apex[i], points[k], events.rot[i], model, want_grad, g3
            )
            c = ux * ax + uy * ay + uz * az
            kv, dk = ring_term(c, events.theta[i], events.kern[i], events.energy[i], model.use_kn)
            t_out[i, k] = g * kv
            if want_grad:
                # dc/dx = (n - c u) / r
                gx = (ax - c * ux) / r
                gy = (ay - c * uy) / r
                gz = (az - c * uz) / r
                grad_out[i, k, 0] = g3[0] * kv + g * dk * gx
                grad_out[i, k, 1] = g3[1] * kv + g * dk * gy
                grad_out[i, k, 2] = g3[2] * kv + g * dk * gz


def _trajectory_sensitivity(poses, points, model, want_grad, out, grad_out):
    """out[k] = S(points[k]) (expected imaged events per Bq); grad_out[k] = dS/dx."""
    weights = poses.weights
    for k in prange(points.shape[0]):
        g3 = np.zeros(3)
        acc = 0.0
        gx = 0.0
        gy = 0.0
        gz = 0.0
        for s in range(weights.size):
            w = weights[s]
            if w <= 0:
                continue
            g, _, _, _, _ = seen_geometry(
                poses.positions[s], points[k], poses.rotations[s], model, want_grad, g3
            )
            acc += w * g
            if want_grad:
                gx += w * g3[0]
                gy += w * g3[1]
                gz += w * g3[2]
        out[k] = acc
        if want_grad:
            grad_out[k, 0] = gx
            grad_out[k, 1] = gy
            grad_out[k, 2] = gz


PARALLEL_MIN_PAIRS = 200_000
_epv = serial_and_parallel(_event_point_values, fastmath=True)
_ts = serial_and_parallel(_trajectory_sensitivity, fastmath=True)


def _points(points: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))


def event_values(
    events: EventArrays, points: np.ndarray, model: ModelConstants, want_grad: bool = False
):
    """t (n, K) of every event at points (K, 3), and dt/dx (n, K, 3) if ``want_grad``
    (parallel for large problems only)."""
    pts = _points(points)
    n = events.theta.size
    t = np.zeros((n, len(pts)))
    grad = np.zeros((n, len(pts), 3) if want_grad else (1, 1, 3))
    if n and len(pts):
        big = n * len(pts) >= PARALLEL_MIN_PAIRS
        _epv[big](events, pts, model, bool(want_grad), t, grad)
    return (t, grad) if want_grad else t


def trajectory_sensitivity(
    poses: PoseSamples, points: np.ndarray, model: ModelConstants, want_grad: bool = False
):
    """S (K,) expected imaged events per Bq at points (K, 3) along the trajectory ``poses``
    (a :class:`PoseSamples` or a :class:`~gamma_loc.geometry.trajectory.Trajectory`), and
    dS/dx (K, 3) if ``want_grad`` (parallel for large problems only)."""
    samples = PoseSamples(poses.positions, poses.rotations, poses.weights)
    pts = _points(points)
    out = np.zeros(len(pts))
    grad = np.zeros((len(pts), 3) if want_grad else (1, 3))
    if len(pts) and samples.weights.size:
        big = samples.weights.size * len(pts) >= PARALLEL_MIN_PAIRS
        _ts[big](samples, pts, model, bool(want_grad), out, grad)
    return (out, grad) if want_grad else out


def scene_boxes(obstacles, line_kev: float) -> np.ndarray:
    """(B, 7) rows for :func:`path_transmission` from boxes with ``min``, ``max`` and a
    ``material`` (``gamma_loc.sim.world.Box``), at one line energy."""
    rows = []
    for o in obstacles:
        mu_b = float(o.material.linear_attenuation(np.array([line_kev]))[0])
        rows.append([*np.asarray(o.min, float), *np.asarray(o.max, float), mu_b])
    return np.ascontiguousarray(np.array(rows, dtype=np.float64).reshape(-1, 7))


def kernel_table(
    sigma: np.ndarray,
    core: float,
    tail: float,
    tail_weight: float,
    extra_var: np.ndarray | float = 0.0,
) -> np.ndarray:
    """Per-event (a1, w1, a2, w2) of the core + tail ring profile (see module doc).

    ``extra_var`` (rad^2) widens both components (a voxel's own angular extent in the 3D MLEM).
    Weights are normalised per component (1 / width), so the core and the tail keep their shares.
    """
    s = np.asarray(sigma, dtype=np.float64)
    v1 = (core * s) ** 2 + extra_var
    v2 = (tail * s) ** 2 + extra_var
    out = np.empty((s.size, 4))
    out[:, 0] = 0.5 / v1
    out[:, 1] = (1.0 - tail_weight) / np.sqrt(v1)
    out[:, 2] = 0.5 / v2
    out[:, 3] = tail_weight / np.sqrt(v2)
    return np.ascontiguousarray(out)


@njit(cache=True, fastmath=True)
def _ring_integrals(theta, kern, energy, use_kn, x, w):
    """beta_i of :func:`background_density`: Gauss-Legendre nodes ``x`` and weights ``w`` on the
    core's window (theta_i +- 6 widths, clipped to [0, pi]) and on [0, pi] for the tail (skipped
    where its weight is 0: the 3D MLEM's truncated core kernel)."""
    out = np.empty(theta.size)
    for i in range(theta.size):
        k_e = energy[i] / ELECTRON_MASS_KEV
        width = 1.0 / math.sqrt(2.0 * kern[i, 0])
        lo = min(max(theta[i] - 6.0 * width, 0.0), math.pi)
        hi = min(max(theta[i] + 6.0 * width, 0.0), math.pi)
        total = 0.0
        for part in range(2):
            a, weight = kern[i, 2 * part], kern[i, 2 * part + 1]
            if part == 1:
                lo, hi = 0.0, math.pi
                if weight == 0.0:
                    continue
            half = 0.5 * (hi - lo)
            acc = 0.0
            for m in range(x.size):
                th = lo + half * (x[m] + 1.0)
                d = th - theta[i]
                v = weight * math.exp(-d * d * a)
                if use_kn:
                    v *= klein_nishina_ratio(k_e, min(max(math.cos(th), -1.0), 1.0))
                acc += v * math.sin(th) * w[m]
            # (1/4pi) * int 2 pi sin(th) K dth = 0.5 * int sin(th) K dth
            total += 0.5 * acc * half
        out[i] = total
    return out


def background_density(
    theta: np.ndarray, kern: np.ndarray, energy: np.ndarray, use_kn: bool = True, nodes: int = 64
) -> np.ndarray:
    """beta_i = (1 / 4 pi) * integral of K_i over all directions: the kernel's value for an
    isotropic background, on the same (unnormalised) scale as t_i. The narrow core and the
    wide tail are integrated separately (Gauss-Legendre around theta_i, and over [0, pi])."""
    theta = np.ascontiguousarray(theta, dtype=np.float64)
    if theta.size == 0:
        return np.zeros(0)
    x, w = np.polynomial.legendre.leggauss(nodes)
    energy = np.ascontiguousarray(np.broadcast_to(energy, theta.shape), dtype=np.float64)
    kern = np.ascontiguousarray(kern, dtype=np.float64)
    return _ring_integrals(theta, kern, energy, bool(use_kn), x, w)
