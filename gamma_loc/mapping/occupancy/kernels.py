"""numba kernels that project a dwell's sky image into the voxel grid and apply Algorithm 1.

One fused pass over the grid: for each voxel, the direction from the camera (rotated into the
camera frame) picks the image value by bilinear interpolation exactly as
:meth:`gamma_loc.imaging.sky_grid.SkyGrid.sample` does, and the moving-average update of
Algorithm 1 is applied in place. The grid is float32 and its centres are precomputed per axis
(voxel (i, j, k) sits at (xs[i], ys[j], zs[k])), so no (N, 3) centre array is ever built.

Speed: there is no SVML in this environment, so ``math.atan2`` is a scalar libm call. A
6-term odd minimax polynomial for atan (max error 1.7e-6 rad, i.e. 1e-4 deg, far below any
pixel) lets LLVM vectorise the geometry; that is 4x faster than libm atan2 here.

:func:`reference_update` is the plain-numpy version of the same update (the benchmark's
reference, and the tests' oracle for the kernel).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange

from gamma_loc.imaging.sky_grid import SkyGrid

_HALF_PI = np.float32(math.pi / 2)
_PI = np.float32(math.pi)
# atan(a) ~ a * P(a^2) on [0, 1]; coefficients fitted (IRLS towards minimax) to max |err| 1.7e-6.
_A1 = np.float32(0.99997716)
_A3 = np.float32(-0.33262117)
_A5 = np.float32(0.19352911)
_A7 = np.float32(-0.1163966)
_A9 = np.float32(0.0526137)
_A11 = np.float32(-0.01170564)
_TINY = np.float32(1e-30)
PLANES_PER_CHUNK = 4  # x-planes a thread takes at a time (150 planes on the 15 m grid)


@njit(inline="always", fastmath=True, cache=True)
def fast_atan2(y, x):
    """atan2(y, x) in float32 to 1.7e-6 rad, branch-free so that loops vectorise."""
    ax = abs(x)
    ay = abs(y)
    big = max(ax, ay)
    small = min(ax, ay)
    a = small / max(big, _TINY)
    s = a * a
    r = a * (_A1 + s * (_A3 + s * (_A5 + s * (_A7 + s * (_A9 + s * _A11)))))
    r = _HALF_PI - r if ay > ax else r
    r = _PI - r if x < 0 else r
    return -r if y < 0 else r


@njit(inline="always", fastmath=True, cache=True)
def _sample(image, cx, cy, cz, row_scale, col_scale):
    """Bilinear image value at camera-frame direction (cx, cy, cz), as SkyGrid.sample does.

    Row coordinate from the colatitude (pi/2 - elevation = atan2(rho, z)), column from the
    azimuth; rows clamp at the poles, columns wrap around.
    """
    rows, cols = image.shape
    rho = math.sqrt(cx * cx + cy * cy)
    fr = fast_atan2(rho, cz) * row_scale - np.float32(0.5)
    fc = (fast_atan2(cy, cx) + _PI) * col_scale - np.float32(0.5)
    r0 = int(np.floor(fr))
    c0 = int(np.floor(fc))
    wr = fr - np.float32(r0)
    wc = fc - np.float32(c0)
    r0c = min(max(r0, 0), rows - 1)
    r1c = min(max(r0 + 1, 0), rows - 1)
    # fc lies in [-0.5, cols - 0.5], so one conditional wrap replaces an integer modulo.
    c0w = c0 + cols if c0 < 0 else c0
    c0w = c0w - cols if c0w >= cols else c0w
    c1w = c0w + 1
    c1w = 0 if c1w >= cols else c1w
    one = np.float32(1.0)
    top = (one - wc) * image[r0c, c0w] + wc * image[r0c, c1w]
    bottom = (one - wc) * image[r1c, c0w] + wc * image[r1c, c1w]
    return (one - wr) * top + wr * bottom


@njit(cache=True)
def _padded(image):
    """``image`` with the clamp and the wrap of SkyGrid.sample built in: a copy of row 0 above,
    of the last row below, and of column 0 on the right, so that the four bilinear taps of a
    sample are ``base``, ``base + 1``, ``base + width`` and ``base + width + 1`` of one flat
    index (one int32 per voxel instead of four)."""
    rows, cols = image.shape
    out = np.empty((rows + 2, cols + 1), dtype=np.float32)
    for r in range(rows + 2):
        src = min(max(r - 1, 0), rows - 1)
        for c in range(cols):
            out[r, c] = image[src, c]
        out[r, cols] = image[src, 0]
    return out


@njit(inline="always", fastmath=True, cache=True, error_model="numpy")
def _line_taps(base, wr, wc, bx, by, bz, r02, r12, r22, zs, cz, rows, cols, row_scale, col_scale):
    """The bilinear taps of every voxel on one z-line, as SkyGrid.sample places them: the flat
    index of tap (r0, c0) in the padded image (:func:`_padded`) in ``base`` and the weights.
    Geometry and index maths only, no loads from the image, so this loop runs in SIMD lanes.
    ``np.floor`` keeps float32 (``math.floor`` returns int64, and int64 <-> float conversions
    have no AVX2 instruction: with it this loop took twice as long)."""
    half = np.float32(0.5)
    one = np.float32(1.0)
    width = cols + 1
    for k in range(zs.size):
        dz = zs[k] - cz
        cx = bx + r02 * dz
        cy = by + r12 * dz
        cz_ = bz + r22 * dz
        rho = math.sqrt(cx * cx + cy * cy)
        fr = fast_atan2(rho, cz_) * row_scale - half
        fc = (fast_atan2(cy, cx) + _PI) * col_scale - half
        r0f = np.floor(fr)
        c0f = np.floor(fc)
        wr[k] = fr - r0f
        wc[k] = fc - c0f
        # rows clamp at the poles (padded rows -1 and `rows`); fc lies in [-0.5, cols - 0.5],
        # so columns wrap once (padded column `cols` is column 0)
        r0 = min(max(np.int32(r0f), -1), rows - 1)
        c0 = np.int32(c0f)
        c0w = c0 + cols if c0 < 0 else c0
        c0w = c0w - cols if c0w >= cols else c0w
        base[k] = (r0 + 1) * width + c0w
    return one


@njit(fastmath=True, cache=True)
def _update_plane(prob, i, xs, ys, zs, rot_t, cam, padded, threshold, alpha_pos, alpha_neg):
    """Algorithm 1 on the x-plane i (see :func:`project_update`); returns its positives."""
    nz = zs.size
    rows = padded.shape[0] - 2
    cols = padded.shape[1] - 1
    width = cols + 1
    flat = padded.ravel()
    row_scale = np.float32(rows / math.pi)
    col_scale = np.float32(cols / (2.0 * math.pi))
    base = np.empty(nz, dtype=np.int32)
    wr = np.empty(nz, dtype=np.float32)
    wc = np.empty(nz, dtype=np.float32)
    one = np.float32(1.0)
    dx = xs[i] - cam[0]
    positives = 0
    for j in range(ys.size):
        dy = ys[j] - cam[1]
        bx = rot_t[0, 0] * dx + rot_t[0, 1] * dy
        by = rot_t[1, 0] * dx + rot_t[1, 1] * dy
        bz = rot_t[2, 0] * dx + rot_t[2, 1] * dy
        _line_taps(base, wr, wc, bx, by, bz, rot_t[0, 2], rot_t[1, 2], rot_t[2, 2], zs, cam[2],
                   np.int32(rows), np.int32(cols), row_scale, col_scale)  # fmt: skip
        line = prob[i, j]
        for k in range(nz):
            b = base[k]
            w = wc[k]
            top = (one - w) * flat[b] + w * flat[b + 1]
            bottom = (one - w) * flat[b + width] + w * flat[b + width + 1]
            p = (one - wr[k]) * top + wr[k] * bottom
            m = line[k]
            positive = p >= threshold
            line[k] = m + (alpha_pos if positive else alpha_neg) * (p - m)
            positives += positive
    return positives


@njit(parallel=True, fastmath=True, cache=True)
def project_update(prob, xs, ys, zs, rot_t, cam, p_image, threshold, alpha_pos, alpha_neg):
    """Algorithm 1 lines 6-12 in place on ``prob`` (nx, ny, nz) float32.

    p_image: the dwell's occupancy image p = lambda / max(lambda) (eq. 2), float32 (rows, cols).
    rot_t: R^T of the camera pose (map -> camera rotation), float32 (3, 3); cam: camera
    position in the map frame, float32 (3,). A voxel whose projected p >= threshold is a
    positive measurement (weight alpha_pos = alpha_c), otherwise negative (alpha_neg = alpha_t).
    Returns the number of positive voxels.

    Per z-line of voxels two loops: the directions' image coordinates (vectorised,
    :func:`_line_taps`), then the four gathers and the update.
    """
    padded = _padded(p_image)
    positives = 0
    for i in prange(prob.shape[0]):
        positives += _update_plane(
            prob, i, xs, ys, zs, rot_t, cam, padded, threshold, alpha_pos, alpha_neg
        )
    return positives


def update_in_chunks(*args) -> int:
    """:func:`project_update` with dynamic chunks of PLANES_PER_CHUNK planes: on a shared
    machine one thread may get less of a core, and with static halves the update would wait
    for it (set from Python: a chunk size set inside the kernel would keep numba from caching
    it)."""
    with numba.parallel_chunksize(PLANES_PER_CHUNK):
        return int(project_update(*args))


@njit(parallel=True, fastmath=True, cache=True)
def project_image(out, xs, ys, zs, rot_t, cam, image):
    """The image value seen by every voxel (the projection alone), written into ``out``."""
    nx, ny, nz = out.shape
    rows, cols = image.shape
    row_scale = np.float32(rows / math.pi)
    col_scale = np.float32(cols / (2.0 * math.pi))
    for i in prange(nx):
        dx = xs[i] - cam[0]
        for j in range(ny):
            dy = ys[j] - cam[1]
            bx = rot_t[0, 0] * dx + rot_t[0, 1] * dy
            by = rot_t[1, 0] * dx + rot_t[1, 1] * dy
            bz = rot_t[2, 0] * dx + rot_t[2, 1] * dy
            for k in range(nz):
                dz = zs[k] - cam[2]
                out[i, j, k] = _sample(
                    image,
                    bx + rot_t[0, 2] * dz,
                    by + rot_t[1, 2] * dz,
                    bz + rot_t[2, 2] * dz,
                    row_scale,
                    col_scale,
                )


def reference_update(
    prob: np.ndarray,
    axes: tuple[np.ndarray, np.ndarray, np.ndarray],
    camera_pose: np.ndarray,
    p_image: np.ndarray,
    threshold: float,
    alpha_pos: float,
    alpha_neg: float,
    slab: int = 16,
) -> int:
    """Plain-numpy Algorithm 1 update (same maths, libm trig, SkyGrid.sample), in place.

    Works in slabs of ``slab`` x-planes so that the temporaries stay ~100 MB on a 3.4 M grid.
    """
    grid = SkyGrid.for_image(p_image)
    xs, ys, zs = (np.asarray(a, dtype=np.float64) for a in axes)
    rot = np.asarray(camera_pose, dtype=np.float64)[:3, :3]
    cam = np.asarray(camera_pose, dtype=np.float64)[:3, 3]
    positives = 0
    for start in range(0, xs.size, slab):
        gx, gy, gz = np.meshgrid(xs[start : start + slab], ys, zs, indexing="ij")
        rel = np.stack([gx - cam[0], gy - cam[1], gz - cam[2]], axis=-1)
        p = grid.sample(p_image, rel @ rot)  # rel @ R == (R^T rel^T)^T: camera-frame directions
        m = prob[start : start + slab]
        positive = p >= threshold
        alpha = np.where(positive, alpha_pos, alpha_neg)
        m += (alpha * (p - m)).astype(prob.dtype)
        positives += int(positive.sum())
    return positives
