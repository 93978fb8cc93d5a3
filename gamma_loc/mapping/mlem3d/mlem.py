"""Joint 3D list-mode MLEM in world voxels over all events of a mission, coarse to fine.

Elements: voxels j (centre c_j, edge h_j) plus one background element. With the near-field
system model of :mod:`gamma_loc.system_model.near_field` (core of the ring profile only, truncated
at ``cutoff_sigma``; the wide tail is left to the background element, which is consistent because
the background density is computed for the same truncated kernel):

    t_ij = g_i(c_j) * KN(E_i, c) * exp(-(acos c - theta_i)^2 / (2 s_ij^2)),
    s_ij^2 = (core sigma_i)^2 + h_j^2 / (12 r_ij^2)       (a voxel's own angular extent)
    s_j   = S(c_j), the trajectory-integrated sensitivity (expected imaged events per Bq)

    lambda_j <- lambda_j / s_j * sum_i t_ij / f_i,   f_i = sum_l t_il lambda_l + beta_i b
    b        <- b / T * sum_i beta_i / f_i

so lambda_j is the activity (Bq) in voxel j and b the background rate (events/s): the map is on
an absolute scale (within the share of a source's cones that the truncated core kernel claims).
The first iteration of a level computes t_ij one event at a time (numba, events split in chunks
that run in parallel, one back-projection buffer per chunk). When the level's (events x voxels)
float32 matrix fits in ``Mlem3dConfig.stored_rows_mb`` the rows are written into it whole and
the other iterations stream it (contiguous SIMD loops: an update's cones cover 50-70 % of the
room's voxels, so a dense row is smaller than an indexed sparse one); otherwise their non-zeros
are stored, or, over the budget, every iteration recomputes them.

Coarse to fine: start on a coarse grid over the bounds; after its iterations, split the voxels
that hold ``refine_mass`` of the source activity (at most ``max_refined``) into 8 children
carrying an eighth of the parent each, and iterate again; repeat for ``levels`` levels. The
result is an adaptive (octree-like) voxel set: fine where the sources are, coarse elsewhere.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, prange

from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.jit import serial_and_parallel
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.system_model.area import MIN_AREA_M2
from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.near_field import (
    FOUR_PI,
    background_density,
    kernel_table,
    klein_nishina_ratio,
    point_geometry,
)

_TINY = 1e-300


class MlemEvents(NamedTuple):
    """Per-event constants of the MLEM's rows (contiguous float64)."""

    apex: np.ndarray  # (n, 3)
    axis: np.ndarray  # (n, 3)
    cos_th: np.ndarray  # (n,) cone angle's cosine and sine
    sin_th: np.ndarray
    core_var: np.ndarray  # (n,) (core sigma)^2, rad^2
    energy: np.ndarray  # (n,) keV
    rot: np.ndarray  # (n, 3, 3) camera -> map
    beta: np.ndarray  # (n,) background density of the truncated core kernel


class MlemVoxels(NamedTuple):
    centres: np.ndarray  # (J, 3)
    half_var: np.ndarray  # (J,) h^2 / 12: a voxel's own extent, m^2
    hv_max: float  # half_var.max()


class MlemConstants(NamedTuple):
    f: np.ndarray  # (4,) effective-area coefficients
    mu: float  # air, 1/m
    r_min: float
    use_kn: bool
    cutoff: float  # of the core ring profile, sigma
    near_m: float  # see :class:`Mlem3dConfig`


class EmBuffers(NamedTuple):
    """Chunks of events (``bounds``) and each chunk's back projection and log-likelihood."""

    bounds: np.ndarray  # (chunks + 1,) int64
    back: np.ndarray  # (chunks, J)
    back_bg: np.ndarray  # (chunks,)
    logf: np.ndarray  # (chunks,)


@njit(cache=True, fastmath=True)
def _event_row(i, ev, vox, k, idx, val):
    """t_ij of event i over all voxels into (idx, val); returns the count.

    g_i(c_j) is the system model's (:func:`point_geometry`, air by its second-order series,
    mu r < 0.2 in any room). The angular offset uses 2 (1 - cos(delta)) for delta^2 (cos delta
    from c and the cone's cos / sin: no acos), 1.6 % short at 25 deg, where the kernel is
    already ~3 sigma out."""
    ax, ay, az = ev.axis[i, 0], ev.axis[i, 1], ev.axis[i, 2]
    ct = ev.cos_th[i]
    st = ev.sin_th[i]
    v0 = ev.core_var[i]
    vmax = v0 + vox.hv_max / (k.near_m * k.near_m)
    band = k.cutoff * math.sqrt(vmax)
    th = math.atan2(st, ct)
    c_hi = math.cos(max(0.0, th - band))
    c_lo = math.cos(min(math.pi, th + band))
    cut2 = k.cutoff * k.cutoff
    rot = ev.rot[i]
    kn_k = ev.energy[i] / 510.99895
    px, py, pz = ev.apex[i, 0], ev.apex[i, 1], ev.apex[i, 2]
    centres = vox.centres
    nb = 0
    for j in range(centres.shape[0]):
        dx = centres[j, 0] - px
        dy = centres[j, 1] - py
        dz = centres[j, 2] - pz
        r2 = dx * dx + dy * dy + dz * dz
        if r2 < 1e-18:
            continue
        inv_r = 1.0 / math.sqrt(r2)
        c = (dx * ax + dy * ay + dz * az) * inv_r
        if c < c_lo or c > c_hi:
            continue
        rr = max(r2 * inv_r, k.r_min)
        var = v0 + vox.half_var[j] / (rr * rr)
        cos_delta = c * ct + math.sqrt(max(1.0 - c * c, 0.0)) * st
        q = 2.0 * (1.0 - cos_delta) / var
        if q > cut2:
            continue
        g, _, _, _, _, _ = point_geometry(
            rot, k.f, k.mu, dx * inv_r, dy * inv_r, dz * inv_r, rr, True
        )
        ring = math.exp(-0.5 * q) / math.sqrt(var)
        if k.use_kn:
            ring *= klein_nishina_ratio(kn_k, c)
        idx[nb] = j
        val[nb] = g * ring
        nb += 1
    return nb


@njit(cache=True, fastmath=True)
def _em_chunk(c, ev, vox, k, lam, lam_bg, buf):
    """Chunk c's events of :func:`_em_pass_py` (its own function: numba's parfor lowering lost
    the scalar sums ``bb`` and ``lf`` of a prange body written inline: they came out 0)."""
    nvox = vox.centres.shape[0]
    idx = np.empty(nvox, dtype=np.int32)
    val = np.empty(nvox, dtype=np.float64)
    b = buf.back[c]
    b[:] = 0.0
    bb = 0.0
    lf = 0.0
    for i in range(buf.bounds[c], buf.bounds[c + 1]):
        nb = _event_row(i, ev, vox, k, idx, val)
        fwd = ev.beta[i] * lam_bg
        for m in range(nb):
            fwd += val[m] * lam[idx[m]]
        if not (fwd > 1e-300):
            continue
        inv = 1.0 / fwd
        for m in range(nb):
            b[idx[m]] += val[m] * inv
        bb += ev.beta[i] * inv
        lf += math.log(fwd)
    buf.back_bg[c] = bb
    buf.logf[c] = lf


def _em_pass_py(ev, vox, k, lam, lam_bg, buf):
    """One MLEM iteration's projections: back[c] += t_ij / f_i over chunk c's events."""
    for c in prange(buf.bounds.size - 1):
        _em_chunk(c, ev, vox, k, lam, lam_bg, buf)


_em_pass = serial_and_parallel(_em_pass_py, nogil=True, fastmath=True)
PARALLEL_MIN_PAIRS = 2_000_000


class DenseVoxels(NamedTuple):
    """Voxel centres as three contiguous arrays (the vectorised rows read them in step)."""

    cx: np.ndarray  # (J,)
    cy: np.ndarray
    cz: np.ndarray
    half_var: np.ndarray  # (J,) h^2 / 12
    hv_max: float


# exp(x) on the kernel's range x = -q / 2 in [-cutoff^2 / 2, 0] with multiplies and adds only, so
# that the row loop vectorises (there is no SVML here: math.exp is a scalar libm call).
_EXP_C = tuple(np.float32(1.0 / math.factorial(n)) for n in range(9))


@njit(cache=True, fastmath=True, inline="always")
def _exp_neg(x):
    """exp(x) for float32 x in [-18, 0] (cutoff <= 6) as (Taylor_8(x / 32))^32 in float32:
    relative error < 2.4e-6 at the default cutoff (x >= -4.5), < 4.5e-6 over the range (measured
    on 2e6 points). Float32 keeps the row loop in 8 lanes: the float64 form it replaced
    ((Taylor_8(x / 64))^64, < 1e-13) ran in 4 lanes with two conversions per pair, a third of
    the row's cost; the rows' own float32 rounding is ~1e-4 at the band edge."""
    y = x * np.float32(1.0 / 32.0)
    c0, c1, c2, c3, c4, c5, c6, c7, c8 = _EXP_C
    p = c0 + y * (c1 + y * (c2 + y * (c3 + y * (c4 + y * (c5 + y * (c6 + y * (c7 + y * c8)))))))
    for _ in range(5):
        p = p * p
    return p


# error_model="numpy": a float division may not raise ZeroDivisionError, which would be an exit
# from the loop that keeps LLVM from vectorising it
@njit(cache=True, fastmath=True, error_model="numpy")
def _dense_row(i, ev, vox, k, lam, t):
    """t_ij of event i over every voxel into ``t`` (0 outside the kernel's support) and the
    forward projection sum_j t_ij lam_j. The same model and the same support tests as
    :func:`_event_row`, written without branches and with every constant of the event in a
    local (so that LLVM sees no aliasing) so that the loop runs in SIMD lanes; g is
    :func:`point_geometry`'s formula (area of R^T u, air series, 1 / 4 pi r^2) spelled out."""
    ax, ay, az = ev.axis[i, 0], ev.axis[i, 1], ev.axis[i, 2]
    ct = ev.cos_th[i]
    st = ev.sin_th[i]
    v0 = ev.core_var[i]
    vmax = v0 + vox.hv_max / (k.near_m * k.near_m)
    band = k.cutoff * math.sqrt(vmax)
    th = math.atan2(st, ct)
    c_hi = math.cos(max(0.0, th - band))
    c_lo = math.cos(min(math.pi, th + band))
    cut2 = k.cutoff * k.cutoff
    rot = ev.rot[i]
    r00, r01, r02 = rot[0, 0], rot[0, 1], rot[0, 2]
    r10, r11, r12 = rot[1, 0], rot[1, 1], rot[1, 2]
    r20, r21, r22 = rot[2, 0], rot[2, 1], rot[2, 2]
    f0, f1, f2, f3 = k.f[0], k.f[1], k.f[2], k.f[3]
    mu = k.mu
    r_min = k.r_min
    kn_k = ev.energy[i] / 510.99895
    use_kn = k.use_kn
    px, py, pz = ev.apex[i, 0], ev.apex[i, 1], ev.apex[i, 2]
    cx, cy, cz, hv = vox.cx, vox.cy, vox.cz, vox.half_var
    f32 = np.float32
    ax, ay, az, ct, st, v0 = f32(ax), f32(ay), f32(az), f32(ct), f32(st), f32(v0)
    r00, r01, r02, r10, r11, r12 = f32(r00), f32(r01), f32(r02), f32(r10), f32(r11), f32(r12)
    r20, r21, r22 = f32(r20), f32(r21), f32(r22)
    f0, f1, f2, f3 = f32(f0), f32(f1), f32(f2), f32(f3)
    mu, kn_k, c_lo, c_hi, cut2 = f32(mu), f32(kn_k), f32(c_lo), f32(c_hi), f32(cut2)
    px, py, pz = f32(px), f32(py), f32(pz)
    inv_rmin2 = f32(1.0 / (r_min * r_min))
    r_min = f32(r_min)
    one, half, zero = f32(1.0), f32(0.5), f32(0.0)
    g_norm = f32(1.0 / FOUR_PI)
    min_area = f32(MIN_AREA_M2)
    tiny = f32(1e-30)
    for j in range(cx.size):
        dx = cx[j] - px
        dy = cy[j] - py
        dz = cz[j] - pz
        r2 = max(dx * dx + dy * dy + dz * dz, tiny)
        inv_r = one / math.sqrt(r2)
        ux = dx * inv_r
        uy = dy * inv_r
        uz = dz * inv_r
        c = ux * ax + uy * ay + uz * az
        r = r2 * inv_r
        near = r < r_min
        rr = r_min if near else r
        inv_rr2 = inv_rmin2 if near else inv_r * inv_r
        inv_var = one / (v0 + hv[j] * inv_rr2)
        # 1 - cos(delta) = |(c, s) - (cos theta, sin theta)|^2 / 2: no cancellation near the
        # cone in float32 (the cosine's own form loses ~1e-7 absolute, 7e-6 of q)
        dc = c - ct
        ds = math.sqrt(max(one - c * c, zero)) - st
        q = (dc * dc + ds * ds) * inv_var
        keep = (r2 >= f32(1e-18)) & (c >= c_lo) & (c <= c_hi) & (q <= cut2)
        wx = r00 * ux + r10 * uy + r20 * uz
        wy = r01 * ux + r11 * uy + r21 * uz
        wz = r02 * ux + r12 * uy + r22 * uz
        area = max(f0 + f1 * abs(wz) + f2 * wz * wz + f3 * abs(wx * wy), min_area)
        mr = mu * rr
        g = area * (one - mr + half * mr * mr) * inv_rr2 * g_norm
        p = one / (one + kn_k * (one - c))
        kn = p * p * p + p - p * p * (one - c * c) if use_kn else one  # klein_nishina_ratio
        ring = _exp_neg(-half * min(q, cut2)) * math.sqrt(inv_var) * kn
        t[j] = g * ring if keep else zero
    fwd = 0.0  # a second loop: a reduction in the loop above would keep it scalar
    for j in range(cx.size):
        fwd += t[j] * lam[j]
    return fwd


class StoredRows(NamedTuple):
    """The non-zero t_ij of every event, event i's in ``[offsets[i], offsets[i + 1])``."""

    offsets: np.ndarray  # (n + 1,) int64
    idx: np.ndarray  # (nnz,) int32 voxel index
    val: np.ndarray  # (nnz,) float32 t_ij, exactly as :func:`_dense_row` computed it


# _dense_pass modes besides 0: count each row's non-zeros, store them (sparse), or keep each
# row whole as row i of a dense (n, J) matrix
COUNT, STORE, MATRIX = 1, 2, 3


@njit(cache=True, fastmath=True, error_model="numpy")
def _dense_chunk(c, ev, vox, k, lam, lam_bg, buf, mode, nnz, rows, matrix):
    """Chunk c's events of :func:`_dense_pass_py` (its own function: see :func:`_em_chunk`)."""
    nvox = vox.cx.size
    scratch = np.empty(nvox, dtype=np.float32)
    packed_idx = np.empty(nvox, dtype=np.int32)
    packed_val = np.empty(nvox, dtype=np.float32)
    b = buf.back[c]
    b[:] = 0.0
    bb = 0.0
    lf = 0.0
    for i in range(buf.bounds[c], buf.bounds[c + 1]):
        t = matrix[i] if mode == MATRIX else scratch  # MATRIX: the row is written in place
        fwd = ev.beta[i] * lam_bg + _dense_row(i, ev, vox, k, lam, t)
        if mode == COUNT:
            count = 0
            for j in range(nvox):
                count += t[j] != 0.0
            nnz[i] = count
        elif mode == STORE:
            # branch-free packing (a write per voxel, the cursor moves on non-zeros only)
            o = 0
            for j in range(nvox):
                packed_idx[o] = j
                packed_val[o] = t[j]
                o += t[j] != 0.0
            start = rows.offsets[i]
            rows.idx[start : start + o] = packed_idx[:o]
            rows.val[start : start + o] = packed_val[:o]
        if not (fwd > 1e-300):
            continue
        inv = 1.0 / fwd
        for j in range(nvox):
            b[j] += t[j] * inv
        bb += ev.beta[i] * inv
        lf += math.log(fwd)
    buf.back_bg[c] = bb
    buf.logf[c] = lf


def _dense_pass_py(ev, vox, k, lam, lam_bg, buf, mode, nnz, rows, matrix):
    """One MLEM iteration's projections (:func:`_dense_row` per event): back[c] += t_ij / f_i
    over chunk c's events. ``mode`` COUNT also writes each event's number of non-zero t_ij into
    ``nnz``; STORE also writes them into ``rows`` (offsets from a COUNT pass); MATRIX writes
    event i's row into ``matrix[i]``."""
    for c in prange(buf.bounds.size - 1):
        _dense_chunk(c, ev, vox, k, lam, lam_bg, buf, mode, nnz, rows, matrix)


_dense_pass = serial_and_parallel(_dense_pass_py, nogil=True, fastmath=True, error_model="numpy")


@njit(cache=True, fastmath=True, error_model="numpy")
def _stored_chunk(c, beta, rows, lam, lam_bg, buf):
    """Chunk c's events of :func:`_stored_pass_py`."""
    offsets, idx, val = rows.offsets, rows.idx, rows.val
    b = buf.back[c]
    b[:] = 0.0
    bb = 0.0
    lf = 0.0
    for i in range(buf.bounds[c], buf.bounds[c + 1]):
        fwd = beta[i] * lam_bg
        for m in range(offsets[i], offsets[i + 1]):
            fwd += val[m] * lam[idx[m]]
        if not (fwd > 1e-300):
            continue
        inv = 1.0 / fwd
        for m in range(offsets[i], offsets[i + 1]):
            b[idx[m]] += val[m] * inv
        bb += beta[i] * inv
        lf += math.log(fwd)
    buf.back_bg[c] = bb
    buf.logf[c] = lf


def _stored_pass_py(beta, rows, lam, lam_bg, buf):
    """:func:`_dense_pass_py` over stored rows: the same sums over the non-zero t_ij only."""
    for c in prange(buf.bounds.size - 1):
        _stored_chunk(c, beta, rows, lam, lam_bg, buf)


_stored_pass = serial_and_parallel(_stored_pass_py, nogil=True, fastmath=True, error_model="numpy")


@njit(cache=True, fastmath=True, error_model="numpy")
def _matrix_chunk(c, beta, matrix, lam, lam_bg, buf):
    """Chunk c's events of :func:`_matrix_pass_py`: contiguous rows, so both loops run in SIMD
    lanes without gathers or scatters (the zeros cost a lane each, not a branch)."""
    nvox = matrix.shape[1]
    b = buf.back[c]
    b[:] = 0.0
    bb = 0.0
    lf = 0.0
    for i in range(buf.bounds[c], buf.bounds[c + 1]):
        t = matrix[i]
        s = 0.0
        for j in range(nvox):
            s += t[j] * lam[j]
        fwd = beta[i] * lam_bg + s
        if not (fwd > 1e-300):
            continue
        inv = 1.0 / fwd
        for j in range(nvox):
            b[j] += t[j] * inv
        bb += beta[i] * inv
        lf += math.log(fwd)
    buf.back_bg[c] = bb
    buf.logf[c] = lf


def _matrix_pass_py(beta, matrix, lam, lam_bg, buf):
    """:func:`_dense_pass_py` over the rows kept whole in ``matrix`` (n, J) float32."""
    for c in prange(buf.bounds.size - 1):
        _matrix_chunk(c, beta, matrix, lam, lam_bg, buf)


_matrix_pass = serial_and_parallel(_matrix_pass_py, nogil=True, fastmath=True, error_model="numpy")
_NO_ROWS = StoredRows(np.zeros(1, np.int64), np.zeros(0, np.int32), np.zeros(0, np.float32))
_NO_NNZ = np.zeros(0, np.int64)
_NO_MATRIX = np.zeros((0, 0), np.float32)
STORED_BYTES_PER_PAIR = 8  # int32 index + float32 value
MATRIX_BYTES_PER_PAIR = 4  # float32, zeros included


@dataclass(frozen=True)
class Mlem3dConfig:
    coarse_voxel_m: float = 0.5
    levels: int = 3  # refinements after the coarse grid: 0.5 -> 0.25 -> 0.125 -> 0.0625 m
    coarse_iterations: int = 20
    fine_iterations: int = 15  # per refinement level
    refine_mass: float = 0.8  # split the voxels holding this share of the source activity
    max_refined: int = 150  # at most this many voxels split per level
    cutoff_sigma: float = 3.0  # of the core ring profile
    near_m: float = 0.3  # voxels closer than this to an apex may be clipped by the quick test
    # rows: "vector" (branch-free, SIMD, docs/performance.md) or "scalar" (the original loop,
    # kept as the reference the vector rows are tested against)
    kernel: str = "vector"
    # the vector rows of a level are stored (exact) when they fit in this many MB: whole, as a
    # dense (events x voxels) float32 matrix written by the level's first iteration, or, when
    # that does not fit (or ``stored_format`` is "sparse"), their non-zeros from the second
    # iteration on; larger problems recompute the rows every iteration
    stored_rows_mb: float = 512.0
    stored_format: str = "dense"  # "dense" (matrix if it fits, else sparse) or "sparse"

    def __post_init__(self) -> None:
        if not (0.01 <= self.coarse_voxel_m <= 5.0 and 0 <= self.levels <= 6):
            raise ValueError("coarse_voxel_m must be in [0.01, 5] m and levels in [0, 6]")
        if self.coarse_iterations < 1 or self.fine_iterations < 1:
            raise ValueError("iterations must be >= 1")
        if not (0 < self.refine_mass <= 1 and self.max_refined >= 1):
            raise ValueError("refine_mass must be in (0, 1] and max_refined >= 1")
        if not 1.0 <= self.cutoff_sigma <= 6.0:
            raise ValueError("cutoff_sigma must be in [1, 6]")
        if not 0.0 <= self.stored_rows_mb <= 1e6:
            raise ValueError("stored_rows_mb must be in [0, 1e6]")
        if self.kernel not in ("vector", "scalar"):
            raise ValueError(f"kernel must be 'vector' or 'scalar', got {self.kernel!r}")
        if self.stored_format not in ("dense", "sparse"):
            raise ValueError(
                f"stored_format must be 'dense' or 'sparse', got {self.stored_format!r}"
            )

    @property
    def final_voxel_m(self) -> float:
        return self.coarse_voxel_m / 2**self.levels


@dataclass
class VoxelSet:
    centres: np.ndarray  # (J, 3) m
    size: np.ndarray  # (J,) edge, m

    def __len__(self) -> int:
        return int(self.size.size)

    @classmethod
    def grid(cls, bounds: np.ndarray, voxel: float) -> VoxelSet:
        b = np.asarray(bounds, dtype=np.float64).reshape(2, 3)
        n = np.maximum(1, np.ceil((b[1] - b[0]) / voxel - 1e-9)).astype(int)
        axes = [b[0, a] + voxel * (np.arange(n[a]) + 0.5) for a in range(3)]
        g = np.meshgrid(*axes, indexing="ij")
        c = np.stack([x.ravel() for x in g], axis=1)
        return cls(c, np.full(len(c), float(voxel)))

    def split(self, which: np.ndarray) -> tuple[VoxelSet, np.ndarray]:
        """Replace voxels ``which`` by their 8 children; returns (new set, parent of each)."""
        which = np.asarray(which, dtype=np.int64)
        keep = np.ones(len(self), dtype=bool)
        keep[which] = False
        offs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
        kids = self.centres[which][:, None, :] + 0.25 * self.size[which][:, None, None] * offs
        kid_size = np.repeat(0.5 * self.size[which], 8)
        centres = np.concatenate([self.centres[keep], kids.reshape(-1, 3)])
        size = np.concatenate([self.size[keep], kid_size])
        parent = np.concatenate([np.flatnonzero(keep), np.repeat(which, 8)])
        return VoxelSet(np.ascontiguousarray(centres), size), parent


@dataclass
class Mlem3dResult:
    voxels: VoxelSet
    activity_bq: np.ndarray  # (J,) per voxel
    sensitivity: np.ndarray  # (J,) expected imaged events per Bq
    background_cps: float
    log_likelihood: list[float]  # per iteration (up to a constant)
    levels: list[dict] = field(default_factory=list)  # per level: voxels, iterations, seconds
    isotope: str = ""

    @property
    def total_activity_uci(self) -> float:
        return float(self.activity_bq.sum() / UCI_TO_BQ)

    def density_bq_per_m3(self) -> np.ndarray:
        return self.activity_bq / self.voxels.size**3


MERGE_TOL = 1e-6  # m, and per rotation-matrix entry: see :func:`merged_trajectory`


@njit(cache=True)
def _run_starts(positions, rotations, tol):
    """Indices where a new run of :func:`merged_trajectory` starts."""
    n = positions.shape[0]
    starts = np.empty(n, dtype=np.int64)
    starts[0] = 0
    count = 1
    a = 0
    for s in range(1, n):
        far = False
        for c in range(3):
            far |= abs(positions[s, c] - positions[a, c]) > tol
        for c in range(9):
            far |= abs(rotations[s, c] - rotations[a, c]) > tol
        if far:
            starts[count] = s
            count += 1
            a = s
    return starts[:count].copy()


def merged_trajectory(tr: Trajectory, tol: float = MERGE_TOL) -> Trajectory:
    """``tr`` with each run of consecutive samples that lie within ``tol`` of the run's first
    (position in m, every rotation-matrix entry) as one sample of their summed weight.

    A mission samples its pose every 0.25 s, and a stop-and-go robot stands still for most
    of them (the mission of the node-graph test: 869 samples, 156 after merging). S(x) is
    a sum over samples, so the sensitivity costs proportionally less; a sample moved by
    1e-6 m changes S by ~1e-6 relative at 1 m."""
    n = len(tr.weights)
    if n < 2:
        return tr
    first = _run_starts(
        np.ascontiguousarray(tr.positions, dtype=np.float64),
        np.ascontiguousarray(tr.rotations, dtype=np.float64).reshape(n, 9),
        float(tol),
    )
    if first.size == n:
        return tr
    weights = np.add.reduceat(tr.weights, first)
    return Trajectory(tr.positions[first], tr.rotations[first], weights)


def with_merged_trajectory(data: ListModeData) -> ListModeData:
    """The same data (a shallow copy) with :func:`merged_trajectory`."""
    merged = merged_trajectory(data.trajectory)
    if merged is data.trajectory:
        return data
    out = copy.copy(data)
    out.trajectory = merged
    return out


class Mlem3d:
    """3D list-mode MLEM of one window's data; see the module docstring."""

    def __init__(
        self, data: ListModeData, bounds: np.ndarray, config: Mlem3dConfig | None = None
    ) -> None:
        self.data = with_merged_trajectory(data)
        self.bounds = np.asarray(bounds, dtype=np.float64).reshape(2, 3)
        self.config = config or Mlem3dConfig()
        s = data.settings
        self.core_var = np.ascontiguousarray((s.sigma_scale * data.sigma) ** 2)
        self.cos_th = np.ascontiguousarray(np.cos(data.theta))
        self.sin_th = np.ascontiguousarray(np.sin(data.theta))
        core = kernel_table(data.sigma, s.sigma_scale, s.tail_scale, 0.0)
        # background density of the truncated core kernel, on the 1/sqrt(var) scale of _event_row
        beta = background_density(data.theta, core, data.energy, s.klein_nishina)
        self.beta = np.ascontiguousarray(beta)
        self.events = MlemEvents(
            data.apex,
            data.axis,
            self.cos_th,
            self.sin_th,
            self.core_var,
            data.energy,
            data.rot,
            self.beta,
        )
        self.constants = MlemConstants(
            np.ascontiguousarray(data.response.f, dtype=np.float64),
            float(data.response.mu_air_per_m),
            float(s.r_min_m),
            bool(s.klein_nishina),
            float(self.config.cutoff_sigma),
            float(self.config.near_m),
        )

    def _iterate(
        self,
        vox: VoxelSet,
        lam: np.ndarray,
        lam_bg: float,
        iterations: int,
        trace: list[float],
        sens: np.ndarray | None = None,
    ) -> tuple[np.ndarray, float, np.ndarray]:
        """``iterations`` MLEM iterations on ``vox``; ``sens``: S(c_j) if known already."""
        d = self.data
        sens = d.sensitivity(vox.centres) if sens is None else sens
        sens = np.where(sens > 0, sens, 0.0)
        inv_s = np.where(sens > 0, 1.0 / np.maximum(sens, _TINY), 0.0)
        live = max(d.live_s, 1e-9)
        half_var = np.ascontiguousarray(vox.size**2 / 12.0)
        hv_max = float(half_var.max())
        if self.config.kernel == "vector":
            c = vox.centres
            voxels = DenseVoxels(
                *(np.ascontiguousarray(c[:, a], dtype=np.float32) for a in range(3)),
                half_var.astype(np.float32),
                hv_max,
            )
        else:
            voxels = MlemVoxels(vox.centres, half_var, hv_max)
        n = d.n
        parallel = n * len(vox) >= PARALLEL_MIN_PAIRS and numba.get_num_threads() > 1
        chunks = max(1, min(n, 4 * numba.get_num_threads())) if parallel else 1
        buf = EmBuffers(
            np.linspace(0, n, chunks + 1).astype(np.int64),
            np.zeros((chunks, len(vox))),
            np.zeros(chunks),
            np.zeros(chunks),
        )
        lam = np.ascontiguousarray(lam, dtype=np.float64)
        passes = self._passes(voxels, buf, parallel, int(iterations))
        for em in passes:
            em(lam, lam_bg)
            trace.append(float(buf.logf.sum() - sens @ lam - lam_bg * live))
            lam = lam * buf.back.sum(axis=0) * inv_s
            lam_bg = lam_bg * float(buf.back_bg.sum()) / live
            lam[~np.isfinite(lam)] = 0.0
        return lam, float(lam_bg), sens

    def _passes(self, voxels, buf: EmBuffers, parallel: bool, iterations: int):
        """The projections of each iteration, as callables of (lam, lam_bg).

        Vector rows: if the level's (events x voxels) float32 matrix fits in
        ``stored_rows_mb``, the first iteration writes every row into it and the rest read it
        back (the same t_ij, zeros included: streaming SIMD, no index). Otherwise the first
        iteration counts each row's non-zeros; if they fit, the second stores them and the rest
        read them back; otherwise every iteration recomputes them."""
        ev, k = self.events, self.constants
        if self.config.kernel == "scalar":
            em = _em_pass[parallel]
            for _ in range(iterations):
                yield lambda lam, lam_bg: em(ev, voxels, k, lam, lam_bg, buf)
            return
        dense = _dense_pass[parallel]
        budget = self.config.stored_rows_mb * 1e6
        n, nvox = self.data.n, voxels.cx.size
        whole = n * nvox * MATRIX_BYTES_PER_PAIR <= budget and iterations >= 2
        if self.config.stored_format == "dense" and whole:
            matrix = np.empty((n, nvox), np.float32)
            yield lambda lam, lam_bg: dense(ev, voxels, k, lam, lam_bg, buf, MATRIX, _NO_NNZ,
                                            _NO_ROWS, matrix)  # fmt: skip
            stored = _matrix_pass[parallel]
            for _ in range(iterations - 1):
                yield lambda lam, lam_bg: stored(self.beta, matrix, lam, lam_bg, buf)
            return
        if iterations < 3 or self.config.stored_rows_mb <= 0:
            for _ in range(iterations):
                yield lambda lam, lam_bg: dense(ev, voxels, k, lam, lam_bg, buf, 0, _NO_NNZ,
                                                _NO_ROWS, _NO_MATRIX)  # fmt: skip
            return
        nnz = np.zeros(n, dtype=np.int64)
        yield lambda lam, lam_bg: dense(ev, voxels, k, lam, lam_bg, buf, COUNT, nnz, _NO_ROWS,
                                        _NO_MATRIX)  # fmt: skip
        total = int(nnz.sum())
        if total * STORED_BYTES_PER_PAIR > budget:
            for _ in range(iterations - 1):
                yield lambda lam, lam_bg: dense(ev, voxels, k, lam, lam_bg, buf, 0, _NO_NNZ,
                                                _NO_ROWS, _NO_MATRIX)  # fmt: skip
            return
        offsets = np.zeros(nnz.size + 1, dtype=np.int64)
        np.cumsum(nnz, out=offsets[1:])
        rows = StoredRows(offsets, np.empty(total, np.int32), np.empty(total, np.float32))
        yield lambda lam, lam_bg: dense(ev, voxels, k, lam, lam_bg, buf, STORE, _NO_NNZ, rows,
                                        _NO_MATRIX)  # fmt: skip
        stored = _stored_pass[parallel]
        for _ in range(iterations - 2):
            yield lambda lam, lam_bg: stored(self.beta, rows, lam, lam_bg, buf)

    def run(self, isotope: str = "") -> Mlem3dResult:
        cfg = self.config
        d = self.data
        vox = VoxelSet.grid(self.bounds, cfg.coarse_voxel_m)
        trace: list[float] = []
        levels = []
        live = max(d.live_s, 1e-9)
        if d.n == 0:
            return Mlem3dResult(
                vox, np.zeros(len(vox)), d.sensitivity(vox.centres), 0.0, [], [], isotope
            )
        sens0 = d.sensitivity(vox.centres)
        # start: half of the events from a uniform activity, half from the background
        lam = np.where(sens0 > 0, 0.5 * d.n / max(float(sens0.sum()), _TINY), 0.0)
        lam_bg = 0.5 * d.n / live
        t0 = time.perf_counter()
        lam, lam_bg, sens = self._iterate(vox, lam, lam_bg, cfg.coarse_iterations, trace, sens0)
        levels.append(
            {
                "voxels": len(vox),
                "voxel_m": cfg.coarse_voxel_m,
                "iterations": cfg.coarse_iterations,
                "seconds": time.perf_counter() - t0,
            }
        )
        for level in range(cfg.levels):
            which = self._to_refine(vox, lam)
            if which.size == 0:
                break
            vox, parent = vox.split(which)
            share = np.where(np.isin(parent, which), 1.0 / 8.0, 1.0)
            lam = lam[parent] * share
            # S(c_j) of the voxels kept is known: only the children's is new
            kept = len(vox) - 8 * which.size
            sens = np.concatenate([sens[parent[:kept]], d.sensitivity(vox.centres[kept:])])
            t0 = time.perf_counter()
            lam, lam_bg, sens = self._iterate(vox, lam, lam_bg, cfg.fine_iterations, trace, sens)
            levels.append(
                {
                    "voxels": len(vox),
                    "voxel_m": cfg.coarse_voxel_m / 2 ** (level + 1),
                    "iterations": cfg.fine_iterations,
                    "seconds": time.perf_counter() - t0,
                }
            )
        return Mlem3dResult(vox, lam, sens, lam_bg, trace, levels, isotope)

    def _to_refine(self, vox: VoxelSet, lam: np.ndarray) -> np.ndarray:
        """The largest-activity voxels holding ``refine_mass`` of the total (capped), among
        those still coarser than the final voxel."""
        cfg = self.config
        total = float(lam.sum())
        if total <= 0:
            return np.zeros(0, dtype=np.int64)
        order = np.argsort(-lam)
        cum = np.cumsum(lam[order]) / total
        k = int(np.searchsorted(cum, cfg.refine_mass) + 1)
        chosen = order[: min(k, cfg.max_refined)]
        final = cfg.final_voxel_m * 1.0001
        return chosen[(vox.size[chosen] > final) & (lam[chosen] > 0)]


def reconstruct(
    data: ListModeData, bounds: np.ndarray, config: Mlem3dConfig | None = None, isotope: str = ""
) -> Mlem3dResult:
    """:class:`Mlem3d` in one call."""
    return Mlem3d(data, bounds, config).run(isotope)
