"""List-mode MLEM on the 4pi sky grid (numba, parallel over events).

System model: t_ij = exp(-(theta_ij - theta_i)^2 / (2 sigma_i^2)) * KN(E_i, theta_ij), where
theta_ij is the angle between event i's cone axis and pixel j's direction (the geometric
scattering angle if the photon came from j), theta_i the cone angle from the energies and
sigma_i its uncertainty; truncated at ``kernel_cutoff_sigma`` sigma. Factors constant in j (the
Gaussian's normalisation, the path inside the crystal after the first hit) cancel in list-mode
MLEM and are left out.

Storage: a cone's support on an equirectangular grid is, row by row, at most two runs of
consecutive columns (the dot product with the axis is unimodal in azimuth), so the sparse matrix
is kept as runs (first pixel, length) plus their values; the forward and back projections then
read the image contiguously, which vectorises.

Update (Wilderman et al. 1998): lambda_j <- lambda_j / s_j * sum_i t_ij / (sum_l t_il lambda_l).
It keeps sum_j s_j lambda_j = number of events, so the published image s_j lambda_j is expected
detected counts per pixel and sums to the imaged events (DESIGN.md section 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numba import njit, prange

from gamma_loc.imaging.cones import ConeSet
from gamma_loc.imaging.kinematics import ELECTRON_MASS_KEV
from gamma_loc.imaging.simd import LANES, at, axpy8, mul8
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.jit import serial_and_parallel

# Below this forward projection an event has no support in the current image (guard for 1/f).
TINY = 1e-30
# Every run's values are stored padded with zeros to a multiple of PAD, so that the projection
# loops run whole vectors and never a scalar remainder (1.6x faster on the real run lengths); the
# pad reads and writes up to PAD - 1 pixels past a run (into the next row, or the arrays' tail).
PAD = LANES  # also the block of the float32 passes (simd.py)


@njit(cache=True, inline="always")
def _padded(n):
    return (n + PAD - 1) // PAD * PAD


@dataclass
class SystemMatrix:
    """Sparse t_ij in runs: event i owns runs seg_ptr[i]:seg_ptr[i+1] and values val_ptr[i]:..."""

    grid: SkyGrid
    seg_ptr: np.ndarray  # (n + 1,) int64
    seg_pix: np.ndarray  # (runs,) int32 flat index of the run's first pixel
    seg_len: np.ndarray  # (runs,) int32, true length (values stored padded to PAD)
    val_ptr: np.ndarray  # (n + 1,) int64
    vals: np.ndarray  # (stored,) uint8 (VALUE_DTYPE), t_ij / scale_i, zero in the pads
    scale: np.ndarray  # (n,) float32, t_ij = vals * scale_i
    # float32 / uint16 values: first pixel of each block of PAD stored values (vals[PAD q :
    # PAD q + PAD] covers pixels blk_pix[q] + 0..PAD-1), event i's blocks val_ptr[i] // PAD
    # onwards; uint16 where the grid fits, else int32
    blk_pix: np.ndarray | None = None
    # Uint24 values: vals holds each value's high 16 bits, vals_lo its low 8
    vals_lo: np.ndarray | None = None

    @property
    def events(self) -> int:
        return int(self.seg_ptr.size - 1)

    @property
    def nnz(self) -> int:
        """Non-zero pattern size (pixels in the runs), pads not counted."""
        return int(self.seg_len.sum())

    @property
    def stored(self) -> int:
        return int(self.vals.size)

    def stored_values(self, a: int, b: int) -> np.ndarray:
        """Stored values a:b as float64 (in units of the event's scale)."""
        if self.vals_lo is None:
            return self.vals[a:b].astype(np.float64)
        return self.vals[a:b] * 256.0 + self.vals_lo[a:b]

    @property
    def pass_values(self):
        """What the block passes read: the values, or the (high, low) pair of Uint24."""
        return self.vals if self.vals_lo is None else (self.vals, self.vals_lo)

    def row_nnz(self) -> np.ndarray:
        return np.diff(self.val_ptr)

    def dense_row(self, i: int) -> np.ndarray:
        """Row i as a dense (rows * cols,) array (tests, debugging)."""
        out = np.zeros(self.grid.size, dtype=np.float64)
        p = self.val_ptr[i]
        for s in range(self.seg_ptr[i], self.seg_ptr[i + 1]):
            j0, n = self.seg_pix[s], self.seg_len[s]
            out[j0 : j0 + n] = self.stored_values(p, p + n) * float(self.scale[i])
            p += (n + PAD - 1) // PAD * PAD
        return out


@njit(cache=True, fastmath=True)
def _kn(e0: float, c: float) -> float:
    p = 1.0 / (1.0 + (e0 / ELECTRON_MASS_KEV) * (1.0 - c))
    return p * p * (p + 1.0 / p - (1.0 - c * c))


@njit(cache=True)
def _row_ranges(az, phi_a, rho_a, dmin, dmax, sin_el, cos_el, dphi, cols, out):
    """Column ranges (unwrapped, inclusive, one column of margin) that may hold the band
    dmin <= a.d <= dmax on one grid row. Writes up to two (start, end) pairs into ``out`` and
    returns (how many, simple): ``simple`` means each range holds one contiguous run, so trimming
    its ends finds it; otherwise (the band passes near the axis's own azimuth or its opposite)
    every column must be tested."""
    b = az * sin_el
    r = cos_el * rho_a
    if r < 1e-12:
        if dmin <= b <= dmax:
            out[0, 0] = 0
            out[0, 1] = cols - 1
            return 1, False
        return 0, True
    u_lo = (dmin - b) / r
    u_hi = (dmax - b) / r
    if u_lo > 1.0 or u_hi < -1.0:
        return 0, True
    d1 = math.acos(min(1.0, max(-1.0, u_hi)))  # smallest |azimuth offset| in the band
    d2 = math.acos(min(1.0, max(-1.0, u_lo)))  # largest
    if d1 <= dphi and d2 >= math.pi - dphi:
        out[0, 0] = 0
        out[0, 1] = cols - 1
        return 1, False
    if d1 <= dphi:
        lo_a, hi_a = phi_a - d2 - dphi, phi_a + d2 + dphi
        out[0, 0] = int(math.floor((lo_a + math.pi) / dphi - 0.5))
        out[0, 1] = int(math.ceil((hi_a + math.pi) / dphi - 0.5))
        return 1, d1 <= 0.0
    if d2 >= math.pi - dphi:
        lo_a, hi_a = phi_a + d1 - dphi, phi_a + 2 * math.pi - d1 + dphi
        out[0, 0] = int(math.floor((lo_a + math.pi) / dphi - 0.5))
        out[0, 1] = int(math.ceil((hi_a + math.pi) / dphi - 0.5))
        return 1, d2 >= math.pi
    out[0, 0] = int(math.floor((phi_a + d1 - dphi + math.pi) / dphi - 0.5))
    out[0, 1] = int(math.ceil((phi_a + d2 + dphi + math.pi) / dphi - 0.5))
    out[1, 0] = int(math.floor((phi_a - d2 - dphi + math.pi) / dphi - 0.5))
    out[1, 1] = int(math.ceil((phi_a - d1 + dphi + math.pi) / dphi - 0.5))
    return 2, True


TABLE_BINS = 512  # kernel lookup table per event, in cos(angle) space


@njit(cache=True)
def _emit(lo, hi, row, cols, cap, seg_pix, seg_len, s0, ns):
    """Record unwrapped columns lo..hi of a row as one or two runs (written while the event's
    run count is below ``cap``); returns the new run count."""
    if hi < lo:
        return ns
    lo_w = lo % cols
    n = hi - lo + 1
    first = min(n, cols - lo_w)
    if ns < cap:
        seg_pix[s0 + ns] = row * cols + lo_w
        seg_len[s0 + ns] = first
    ns += 1
    if n > first:
        if ns < cap:
            seg_pix[s0 + ns] = row * cols
            seg_len[s0 + ns] = n - first
        ns += 1
    return ns


@njit(cache=True)
def _stored(lo, hi, cols):
    """Stored (padded) values of the one or two runs that _emit makes of columns lo..hi."""
    if hi < lo:
        return 0
    n = hi - lo + 1
    first = min(n, cols - lo % cols)
    return _padded(first) + (_padded(n - first) if n > first else 0)


@njit(cache=True)
def _event_runs(i, axis, cos_t, sigma, cutoff, sin_el, cos_el, cos_az, sin_az, cols, cap,
                seg_pix, seg_len, s0):  # fmt: skip
    """Count the runs of event i and write the first ``cap`` of them at ``s0``; returns
    (runs, stored values)."""
    ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
    rho_a = math.sqrt(ax * ax + ay * ay)
    phi_a = math.atan2(ay, ax)
    th = math.acos(min(1.0, max(-1.0, cos_t[i])))
    dmax = math.cos(max(0.0, th - cutoff * sigma[i]))
    dmin = math.cos(min(math.pi, th + cutoff * sigma[i]))
    dphi = 2.0 * math.pi / cols
    ranges = np.empty((2, 2), dtype=np.int64)
    ns = 0
    nv = 0
    for r in range(sin_el.size):
        nr, simple = _row_ranges(az, phi_a, rho_a, dmin, dmax, sin_el[r], cos_el[r], dphi,
                                 cols, ranges)  # fmt: skip
        pa = cos_el[r] * ax
        pb = cos_el[r] * ay
        pc = sin_el[r] * az
        for k in range(nr):
            c0 = ranges[k, 0]
            c1 = ranges[k, 1]
            trim = simple
            if c1 - c0 >= cols:
                # the whole row: its one run may have a hole on the seam's side (trimming the
                # ends of [0, cols - 1] would keep the hole), so every column is tested
                c0 = 0
                c1 = cols - 1
                trim = False
            if trim:
                # one contiguous run inside [c0, c1]: trim both ends with the exact test
                while c0 <= c1:
                    cw = c0 % cols
                    dot = pa * cos_az[cw] + pb * sin_az[cw] + pc
                    if dmin <= dot <= dmax:
                        break
                    c0 += 1
                while c1 >= c0:
                    cw = c1 % cols
                    dot = pa * cos_az[cw] + pb * sin_az[cw] + pc
                    if dmin <= dot <= dmax:
                        break
                    c1 -= 1
                nv += _stored(c0, c1, cols)
                ns = _emit(c0, c1, r, cols, cap, seg_pix, seg_len, s0, ns)
                continue
            # unwrapped columns may be negative: an open run is a flag, not start >= 0 (a
            # sentinel start = -1 lost the columns left of the seam: 0.2 relative in faint pixels)
            start = 0
            running = False
            for cu in range(c0, c1 + 2):
                inside = False
                if cu <= c1:
                    cw = cu % cols
                    dot = pa * cos_az[cw] + pb * sin_az[cw] + pc
                    inside = dmin <= dot <= dmax
                if inside and not running:
                    start = cu
                    running = True
                elif not inside and running:
                    nv += _stored(start, cu - 1, cols)
                    ns = _emit(start, cu - 1, r, cols, cap, seg_pix, seg_len, s0, ns)
                    running = False
    return ns, nv


POLY_DEGREE = 10  # Chebyshev fit of an event's kernel in cos(angle), evaluated by Horner
POLY_TOLERANCE = 1e-3  # of the event's peak; worse fits fall back to the table


@njit(cache=True)
def _kernel(th, inv2s2, e0, dot, use_kn):
    dth = math.acos(min(1.0, max(-1.0, dot))) - th
    t = math.exp(-dth * dth * inv2s2)
    if use_kn:
        t *= _kn(e0, dot)
    return t


def _chebyshev_to_monomials_matrix(n: int) -> np.ndarray:
    """(n, n) matrix taking f, the values at the n Chebyshev nodes cos(pi (m + 0.5) / n), to the
    monomial coefficients (in x on [-1, 1]) of the interpolant through them. Built once here: a
    per-event conversion cost n^2 cosines (a third of the fit)."""
    m = np.arange(n)
    # Chebyshev coefficients c = dct @ f
    dct = 2.0 / n * np.cos(np.pi * np.outer(m, m + 0.5) / n)
    dct[0] *= 0.5
    # monomial coefficients of T_k, columns k: T_{k+1} = 2 x T_k - T_{k-1}
    t = np.zeros((n, n))
    t[0, 0] = 1.0
    if n > 1:
        t[1, 1] = 1.0
    for k in range(2, n):
        t[1:, k] = 2.0 * t[:-1, k - 1]
        t[:, k] -= t[:, k - 2]
    return np.ascontiguousarray(t @ dct)


@njit(cache=True)
def _to_monomials(f, mono, matrix):
    """``mono[:]`` = matrix @ f (see _chebyshev_to_monomials_matrix)."""
    n = f.size
    for j in range(n):
        acc = 0.0
        for m in range(n):
            acc += matrix[j, m] * f[m]
        mono[j] = acc


_POLY_MONOMIALS = _chebyshev_to_monomials_matrix(POLY_DEGREE + 1)


@njit(cache=True)
def _poly_fit(th, inv2s2, e0, dmin, dmax, use_kn, mono):
    """Monomial coefficients (in x = (dot - mid) / half) of a degree-(mono.size - 1) Chebyshev
    interpolant of the kernel on [dmin, dmax]; returns (max error found, largest value)."""
    degree = mono.size - 1
    n = degree + 1
    mid = 0.5 * (dmax + dmin)
    half = 0.5 * (dmax - dmin)
    f = np.empty(n)
    tmax = 0.0
    for m in range(n):
        f[m] = _kernel(th, inv2s2, e0, mid + half * math.cos(math.pi * (m + 0.5) / n), use_kn)
        tmax = max(tmax, f[m])
    _to_monomials(f, mono, _POLY_MONOMIALS)
    # check between the nodes, the peak included
    err = 0.0
    for q in range(4 * n + 1):
        x = -1.0 + 2.0 * q / (4 * n)
        exact = _kernel(th, inv2s2, e0, mid + half * x, use_kn)
        tmax = max(tmax, exact)
        v = mono[degree]
        for d in range(degree - 1, -1, -1):
            v = v * x + mono[d]
        err = max(err, abs(v - exact))
    c_th = math.cos(th)
    if dmin <= c_th <= dmax:
        tmax = max(tmax, _kernel(th, inv2s2, e0, c_th, use_kn))
    return err, tmax


@njit(cache=True)
def _poly_values(i, axis, seg_ptr, seg_pix, seg_len, val_ptr, vals, qmax, scale, cos_el, sin_el,
                 cos_az, sin_az, cols, mono, dmin, dmax, tmax):  # fmt: skip
    """Event i's values from its kernel polynomial (a loop without gathers: it vectorises)."""
    scale[i] = tmax / qmax
    q_per_t = qmax / tmax
    ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
    inv_half = 2.0 / (dmax - dmin)
    mid = 0.5 * (dmax + dmin)
    m = mono * q_per_t  # the polynomial in quantisation steps
    p = val_ptr[i]
    for s in range(seg_ptr[i], seg_ptr[i + 1]):
        j0 = seg_pix[s]
        n = seg_len[s]
        r = j0 // cols
        c0 = j0 - r * cols
        px = cos_el[r] * ax * inv_half
        py = cos_el[r] * ay * inv_half
        pz = (sin_el[r] * az - mid) * inv_half
        out = vals[p : p + n]
        ca = cos_az[c0 : c0 + n]
        sa = sin_az[c0 : c0 + n]
        for k in range(n):
            x = px * ca[k] + py * sa[k] + pz
            v = m[POLY_DEGREE]
            for d in range(POLY_DEGREE - 1, -1, -1):
                v = v * x + m[d]
            out[k] = min(qmax, max(0.0, v + 0.5))
        p += _padded(n)


@njit(cache=True)
def _event_values(i, axis, cos_t, sigma, energy, cutoff, use_kn, sin_el, cos_el, cos_az,
                  sin_az, cols, seg_ptr, seg_pix, seg_len, val_ptr, vals, qmax,
                  scale):  # fmt: skip
    """Kernel values of event i's runs, quantised to fractions of the event's largest value."""
    ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
    th = math.acos(min(1.0, max(-1.0, cos_t[i])))
    sg = sigma[i]
    dmax = math.cos(max(0.0, th - cutoff * sg))
    dmin = math.cos(min(math.pi, th + cutoff * sg))
    table = np.empty(TABLE_BINS + 2, dtype=np.float64)
    inv2s2 = 0.5 / (sg * sg)
    mono = np.empty(POLY_DEGREE + 1)
    err, tmax = _poly_fit(th, inv2s2, energy[i], dmin, dmax, use_kn, mono)
    if tmax > 0 and err <= POLY_TOLERANCE * tmax:
        _poly_values(i, axis, seg_ptr, seg_pix, seg_len, val_ptr, vals, qmax, scale, cos_el,
                     sin_el, cos_az, sin_az, cols, mono, dmin, dmax, tmax)  # fmt: skip
        return
    step = (dmax - dmin) / TABLE_BINS
    tmax = 0.0
    for k in range(TABLE_BINS + 1):
        dot = min(1.0, max(-1.0, dmin + k * step))
        dth = math.acos(dot) - th
        t = math.exp(-dth * dth * inv2s2)
        if use_kn:
            t *= _kn(energy[i], dot)
        table[k] = t
        tmax = max(tmax, t)
    table[TABLE_BINS + 1] = table[TABLE_BINS]
    scale[i] = tmax / qmax if tmax > 0 else 0.0
    q_per_t = qmax / tmax if tmax > 0 else 0.0
    inv_step = TABLE_BINS / max(dmax - dmin, 1e-300)
    tmax_bin = float(TABLE_BINS)
    edge = 16.0 * step
    # only a band reaching the axis or its opposite can hold pixels where the table is steep
    near_axis = dmax > 1.0 - edge or dmin < -1.0 + edge
    p = val_ptr[i]
    for s in range(seg_ptr[i], seg_ptr[i + 1]):
        j0 = seg_pix[s]
        n = seg_len[s]
        r = j0 // cols
        c0 = j0 - r * cols
        pa = cos_el[r] * ax
        pb = cos_el[r] * ay
        pc = sin_el[r] * az
        if not near_axis:
            out = vals[p : p + n]
            ca = cos_az[c0 : c0 + n]
            sa = sin_az[c0 : c0 + n]
            for k in range(n):
                u = min(max((pa * ca[k] + pb * sa[k] + pc - dmin) * inv_step, 0.0), tmax_bin)
                kb = int(u)
                t = table[kb] + (u - kb) * (table[kb + 1] - table[kb])
                out[k] = min(qmax, t * q_per_t + 0.5)
            p += _padded(n)
            continue
        for k in range(n):
            dot = pa * cos_az[c0 + k] + pb * sin_az[c0 + k] + pc
            if 1.0 - abs(dot) > edge:
                u = min(max((dot - dmin) * inv_step, 0.0), float(TABLE_BINS))
                kb = int(u)
                w = u - kb
                t = table[kb] + w * (table[kb + 1] - table[kb])
            else:
                # next to the axis (or its opposite) the angle is steep in dot: evaluate exactly
                dth = math.acos(min(1.0, max(-1.0, dot))) - th
                t = math.exp(-dth * dth * inv2s2)
                if use_kn:
                    t *= _kn(energy[i], dot)
            vals[p + k] = min(qmax, t * q_per_t + 0.5)
        p += _padded(n)


# Float32 ("exact") values: within ~1e-6 of the event's peak everywhere, so that the
# reconstruction equals the float reference model (bench and test: 1e-4 per pixel). A degree-16
# Chebyshev fit, in dot for bands away from the cone axis and in sqrt((1 -+ dot) / 2) (half-angle
# sine / cosine, in which the kernel stays smooth) for bands that reach near the axis or its
# opposite; events whose fit misses EXACT_TOLERANCE are evaluated pixel by pixel.
EXACT_DEGREE = 16
_EXACT_MONOMIALS = _chebyshev_to_monomials_matrix(EXACT_DEGREE + 1)
EXACT_TOLERANCE = 1e-6  # of the event's peak value
_NEAR_AXIS = 0.05  # 1 - |dot| below which a band is fitted in the half-angle variable


@njit(cache=True, inline="always")
def _dot_of(x, mode):
    if mode == 0:
        return x
    if mode == 1:
        return 1.0 - 2.0 * x * x
    return 2.0 * x * x - 1.0


@njit(cache=True)
def _fit_exact(th, inv2s2, e0, lo, hi, mode, use_kn, mono):
    """Degree-EXACT_DEGREE Chebyshev fit of the kernel in the variable of ``mode`` on [lo, hi]
    (monomials in (v - mid) / half); returns (max error found, largest value)."""
    n = EXACT_DEGREE + 1
    mid = 0.5 * (hi + lo)
    half = 0.5 * (hi - lo)
    f = np.empty(n)
    for m in range(n):
        v = mid + half * math.cos(math.pi * (m + 0.5) / n)
        f[m] = _kernel(th, inv2s2, e0, _dot_of(v, mode), use_kn)
    _to_monomials(f, mono, _EXACT_MONOMIALS)
    err = 0.0
    tmax = 0.0
    for q in range(8 * n + 1):
        x = -1.0 + 2.0 * q / (8 * n)
        exact = _kernel(th, inv2s2, e0, _dot_of(mid + half * x, mode), use_kn)
        tmax = max(tmax, exact)
        v = mono[EXACT_DEGREE]
        for d in range(EXACT_DEGREE - 1, -1, -1):
            v = v * x + mono[d]
        err = max(err, abs(v - exact))
    return err, tmax


@njit(cache=True, inline="always")
def _as_tuple(m):
    """The EXACT_DEGREE + 1 coefficients as a tuple: values in registers, not loads that the
    vectoriser must check against the stores of the value loop."""
    return (m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8], m[9], m[10], m[11], m[12],
            m[13], m[14], m[15], m[16])  # fmt: skip


@njit(cache=True, inline="always")
def _horner(x, c):
    """Degree-16 polynomial c[0] + c[1] x + ... by Horner, written out: a loop over a tuple's
    index is not unrolled (a stack copy and a scalar loop), which stopped the vector loop."""
    v = c[16] * x + c[15]
    v = (((v * x + c[14]) * x + c[13]) * x + c[12]) * x + c[11]
    v = (((v * x + c[10]) * x + c[9]) * x + c[8]) * x + c[7]
    v = (((v * x + c[6]) * x + c[5]) * x + c[4]) * x + c[3]
    return ((v * x + c[2]) * x + c[1]) * x + c[0]


@njit(cache=True, fastmath=True)
def _poly_run(out, ca, sa, a, b, c, coef):
    """out[k] = max(0, poly(a ca[k] + b sa[k] + c)): the polynomial in dot, mapped to [-1, 1]."""
    for k in range(out.size):
        out[k] = max(0.0, _horner(a * ca[k] + b * sa[k] + c, coef))


@njit(cache=True, fastmath=True)
def _poly_sqrt_run(out, ca, sa, pa, pb, pc, sa_c, sb_c, mid, inv_half, coef):
    """out[k] = max(0, poly(x)), x the half-angle variable sqrt(sa_c + sb_c dot) mapped."""
    for k in range(out.size):
        dot = pa * ca[k] + pb * sa[k] + pc
        x = (math.sqrt(max(0.0, sa_c + sb_c * dot)) - mid) * inv_half
        out[k] = max(0.0, _horner(x, coef))


@njit(cache=True)
def _exact_values(i, axis, cos_t, sigma, energy, cutoff, use_kn, sin_el, cos_el, cos_az,
                  sin_az, cols, seg_ptr, seg_pix, seg_len, vals, p0):  # fmt: skip
    """Float32 kernel values of event i's runs (see EXACT_DEGREE), written from vals[p0]."""
    ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
    th = math.acos(min(1.0, max(-1.0, cos_t[i])))
    sg = sigma[i]
    dmax = math.cos(max(0.0, th - cutoff * sg))
    dmin = math.cos(min(math.pi, th + cutoff * sg))
    inv2s2 = 0.5 / (sg * sg)
    e0 = energy[i]
    # the band's variable: dot itself, or the half-angle sine (near +axis) / cosine (near -axis)
    near_pos = dmax > 1.0 - _NEAR_AXIS
    near_neg = dmin < -1.0 + _NEAR_AXIS
    mode = 0
    lo, hi = dmin, dmax
    sa_c, sb_c = 0.0, 0.0  # v = sqrt(max(0, sa_c + sb_c * dot)) in modes 1, 2
    if near_pos and not near_neg:
        mode = 1
        sa_c, sb_c = 0.5, -0.5
        lo, hi = math.sqrt(max(0.0, 0.5 - 0.5 * dmax)), math.sqrt(max(0.0, 0.5 - 0.5 * dmin))
    elif near_neg and not near_pos:
        mode = 2
        sa_c, sb_c = 0.5, 0.5
        lo, hi = math.sqrt(max(0.0, 0.5 + 0.5 * dmin)), math.sqrt(max(0.0, 0.5 + 0.5 * dmax))
    mono = np.empty(EXACT_DEGREE + 1)
    fitted = False
    if hi > lo and not (near_pos and near_neg):
        err, tmax = _fit_exact(th, inv2s2, e0, lo, hi, mode, use_kn, mono)
        fitted = tmax > 0 and err <= EXACT_TOLERANCE * tmax
    inv_half = 2.0 / (hi - lo) if hi > lo else 0.0
    mid = 0.5 * (hi + lo)
    coef = _as_tuple(mono)
    p = p0
    for s in range(seg_ptr[i], seg_ptr[i + 1]):
        j0 = seg_pix[s]
        n = seg_len[s]
        r = j0 // cols
        c0 = j0 - r * cols
        pa = cos_el[r] * ax
        pb = cos_el[r] * ay
        pc = sin_el[r] * az
        out = vals[p : p + n]
        ca = cos_az[c0 : c0 + n]
        sa = sin_az[c0 : c0 + n]
        if not fitted:
            for k in range(n):
                out[k] = _kernel(th, inv2s2, e0, pa * ca[k] + pb * sa[k] + pc, use_kn)
        elif mode == 0:
            _poly_run(out, ca, sa, pa * inv_half, pb * inv_half, (pc - mid) * inv_half, coef)
        else:
            _poly_sqrt_run(out, ca, sa, pa, pb, pc, sa_c, sb_c, mid, inv_half, coef)
        p += _padded(n)


@njit(cache=True, inline="always")
def _runs_of(i, axis, cos_t, sigma, cutoff, sin_el, cos_el, cos_az, sin_az, cols, seg_ptr,
             seg_pix, seg_len, tmp_pix, tmp_len, cap):  # fmt: skip
    """Event i's runs into place: copied from the count pass's scratch rows, or found again
    where the event had more than ``cap`` runs."""
    s0 = seg_ptr[i]
    ns = seg_ptr[i + 1] - s0
    if ns <= cap:
        seg_pix[s0 : s0 + ns] = tmp_pix[i * cap : i * cap + ns]
        seg_len[s0 : s0 + ns] = tmp_len[i * cap : i * cap + ns]
    else:
        _event_runs(i, axis, cos_t, sigma, cutoff, sin_el, cos_el, cos_az, sin_az, cols, ns,
                    seg_pix, seg_len, s0)  # fmt: skip


@njit(cache=True, inline="always")
def _event_blocks(i, seg_ptr, seg_pix, seg_len, val_ptr, blk_pix):
    """blk_pix of event i: first pixel of each block of PAD stored values (see SystemMatrix)."""
    q = val_ptr[i] // PAD
    for s in range(seg_ptr[i], seg_ptr[i + 1]):
        j0 = seg_pix[s]
        for k in range(_padded(seg_len[s]) // PAD):
            blk_pix[q] = j0 + PAD * k
            q += 1


def _fill_exact_py(axis, cos_t, sigma, energy, cutoff, use_kn, sin_el, cos_el, cos_az, sin_az,
                   cols, seg_ptr, val_ptr, seg_pix, seg_len, vals, blk_pix, tmp_pix, tmp_len,
                   cap):  # fmt: skip
    for i in prange(cos_t.size):
        _runs_of(i, axis, cos_t, sigma, cutoff, sin_el, cos_el, cos_az, sin_az, cols, seg_ptr,
                 seg_pix, seg_len, tmp_pix, tmp_len, cap)  # fmt: skip
        _exact_values(i, axis, cos_t, sigma, energy, cutoff, use_kn, sin_el, cos_el, cos_az,
                      sin_az, cols, seg_ptr, seg_pix, seg_len, vals, val_ptr[i])  # fmt: skip
        _event_blocks(i, seg_ptr, seg_pix, seg_len, val_ptr, blk_pix)


@njit(cache=True, inline="always")
def _quantise24(exact, high, low, p0):
    """_quantise to 24-bit words (high 16 bits in ``high``, low 8 in ``low``). Rounded in
    float32 and int32, which vectorise (float64 to unsigned did not: +0.07 CPU-s per build): at
    most 1.5 steps off, 9e-8 of the peak, float32's own rounding there."""
    peak = np.float32(0.0)
    for k in range(exact.size):
        peak = max(peak, exact[k])
    if not (peak > 0.0):
        for k in range(exact.size):
            high[p0 + k] = 0
            low[p0 + k] = 0
        return 0.0
    per = np.float32(UINT24_MAX) / peak
    for k in range(exact.size):
        word = min(np.int32(exact[k] * per + np.float32(0.5)), np.int32(UINT24_MAX))
        high[p0 + k] = np.uint16(word >> 8)
        low[p0 + k] = np.uint8(word & 255)
    return float(peak) / UINT24_MAX


@njit(cache=True, inline="always")
def _quantise(exact, vals, p0, qmax):
    """vals[p0 : p0 + exact.size] = exact in steps of its largest value / qmax, rounded;
    returns the step (the event's scale)."""
    peak = np.float32(0.0)
    for k in range(exact.size):
        peak = max(peak, exact[k])
    if not (peak > 0.0):
        return 0.0
    per = np.float32(qmax) / peak
    for k in range(exact.size):
        vals[p0 + k] = np.uint16(min(np.float32(qmax), exact[k] * per + np.float32(0.5)))
    return peak / qmax


@njit(cache=True, inline="always")
def _event_row(i, axis, cos_t, sigma, energy, cutoff, use_kn, sin_el, cos_el, cos_az, sin_az,
               cols, seg_ptr, val_ptr, seg_pix, seg_len, tmp_pix, tmp_len, cap):  # fmt: skip
    """Event i's runs put in place and its float32 values (a row in L1, zero in the pads), for
    the quantised fills to store."""
    _runs_of(i, axis, cos_t, sigma, cutoff, sin_el, cos_el, cos_az, sin_az, cols, seg_ptr,
             seg_pix, seg_len, tmp_pix, tmp_len, cap)  # fmt: skip
    exact = np.zeros(val_ptr[i + 1] - val_ptr[i], dtype=np.float32)
    _exact_values(i, axis, cos_t, sigma, energy, cutoff, use_kn, sin_el, cos_el, cos_az, sin_az,
                  cols, seg_ptr, seg_pix, seg_len, exact, 0)  # fmt: skip
    return exact


def _fill_exact_q16_py(axis, cos_t, sigma, energy, cutoff, use_kn, sin_el, cos_el, cos_az,
                       sin_az, cols, seg_ptr, val_ptr, seg_pix, seg_len, vals, scale, blk_pix,
                       tmp_pix, tmp_len, cap):  # fmt: skip
    """_fill_exact_py into uint16 values: each event's float32 values (a row in L1, zero in the
    pads) quantised to 1/65535 of its largest one."""
    qmax = 65535.0
    for i in prange(cos_t.size):
        exact = _event_row(i, axis, cos_t, sigma, energy, cutoff, use_kn, sin_el, cos_el, cos_az,
                           sin_az, cols, seg_ptr, val_ptr, seg_pix, seg_len, tmp_pix, tmp_len,
                           cap)  # fmt: skip
        scale[i] = _quantise(exact, vals, val_ptr[i], qmax)
        _event_blocks(i, seg_ptr, seg_pix, seg_len, val_ptr, blk_pix)


def _fill_exact_q24_py(axis, cos_t, sigma, energy, cutoff, use_kn, sin_el, cos_el, cos_az,
                       sin_az, cols, seg_ptr, val_ptr, seg_pix, seg_len, high, low, scale,
                       blk_pix, tmp_pix, tmp_len, cap):  # fmt: skip
    """_fill_exact_q16_py into 24-bit words (Uint24)."""
    for i in prange(cos_t.size):
        exact = _event_row(i, axis, cos_t, sigma, energy, cutoff, use_kn, sin_el, cos_el, cos_az,
                           sin_az, cols, seg_ptr, val_ptr, seg_pix, seg_len, tmp_pix, tmp_len,
                           cap)  # fmt: skip
        scale[i] = _quantise24(exact, high, low, val_ptr[i])
        _event_blocks(i, seg_ptr, seg_pix, seg_len, val_ptr, blk_pix)


_fill_exact = serial_and_parallel(_fill_exact_py, nogil=True)
_fill_exact_q16 = serial_and_parallel(_fill_exact_q16_py, nogil=True)
_fill_exact_q24 = serial_and_parallel(_fill_exact_q24_py, nogil=True)


def _count_all_py(axis, cos_t, sigma, cutoff, sin_el, cos_el, cos_az, sin_az, cols, nseg, nval,
                  tmp_pix, tmp_len, cap):  # fmt: skip
    """Runs and stored values per event; the first ``cap`` runs of event i go to scratch rows
    tmp_*[i cap : (i + 1) cap], so that the fill does not find them again (the run finder
    was a third of the build, twice)."""
    for i in prange(cos_t.size):
        ns, nv = _event_runs(i, axis, cos_t, sigma, cutoff, sin_el, cos_el, cos_az, sin_az,
                             cols, cap, tmp_pix, tmp_len, i * cap)  # fmt: skip
        nseg[i] = ns
        nval[i] = nv


def _fill_all_py(axis, cos_t, sigma, energy, cutoff, use_kn, sin_el, cos_el, cos_az, sin_az,
              cols, seg_ptr, val_ptr, seg_pix, seg_len, vals, qmax, scale, tmp_pix, tmp_len,
              cap):  # fmt: skip
    for i in prange(cos_t.size):
        _runs_of(i, axis, cos_t, sigma, cutoff, sin_el, cos_el, cos_az, sin_az, cols, seg_ptr,
                 seg_pix, seg_len, tmp_pix, tmp_len, cap)  # fmt: skip
        _event_values(i, axis, cos_t, sigma, energy, cutoff, use_kn, sin_el, cos_el, cos_az,
                      sin_az, cols, seg_ptr, seg_pix, seg_len, val_ptr, vals, qmax,
                      scale)  # fmt: skip


_count_all = serial_and_parallel(_count_all_py, nogil=True)
_fill_all = serial_and_parallel(_fill_all_py, nogil=True)
PARALLEL_MIN_CONES = 1000
# scratch for the count pass's runs: RUNS_PER_ROW x rows per event (the benchmark's cones have
# at most 258 on 90 rows, ~105 on average; an event with more is found again in the fill)
RUNS_PER_ROW = 3
SCRATCH_RUNS_BYTES = 256_000_000
# events handed out in chunks of this many (cones differ in cost up to ~10x; on a shared machine a
# thread that gets less of a core takes fewer chunks)
BUILD_CHUNK = 64


# Stored precision of t_ij. uint8 (0.4 % steps of the event's peak, Chebyshev values good to
# 1e-3 of it): 1/4 of the traffic, but the image differs from the float model by ~2e-3 (median)
# and up to 0.2 relative in faint pixels. float32 (EXACT_DEGREE fits): the image equals the float
# model to ~3e-6, and its passes run over blocks of PAD values (simd.py): 0.86 CPU-s for 30
# iterations against 1.23 for loops per run (docs/performance.md); uint8 keeps the run loops.
# Uint24 (the default): the float32 values as 24-bit words per event, read in the same blocks:
# 3/4 of the stream, the image within ~2e-6 of float32's.


class Uint24:
    """``value_dtype`` of 24-bit stored values: each event's float32 values in steps of
    1/(2^24 - 1) of its largest (a uint16 high and a uint8 low array, read as one word per value
    in the block passes, exact in float32). 3/4 of float32's stream, and the image stays within
    ~1e-6 of float32's (its steps are float32's own rounding near the peak)."""


UINT24_MAX = (1 << 24) - 1
# Uint24 by default: 30 iterations 0.735 against 0.815 CPU-s, build 0.366 against 0.382 (A/B,
# 5 pairs, load 9); the image within 2e-6 of float32's on the benchmark's cones
VALUE_DTYPE = Uint24
VALUE_DTYPES = (np.uint8, np.uint16, Uint24, np.float32)
# uint16 (an option): the float32 values quantised to 1/65535 of each event's largest, read in
# the same blocks (half the values' stream): 30
# iterations 0.71 against 0.84 CPU-s, build 0.37 against 0.47 (load 8). Not the default: the
# 30 iterations carry the same rounding into every update, and the image misses 1e-4 relative
# of the float model (4.5e-5 on the benchmark's cones, 3.9e-4 on test_imaging_core's).
SMALL_BLOCK_PIXELS = True  # uint16 block pixels where the grid fits (either value type)


def build_system_matrix(
    cones: ConeSet,
    grid: SkyGrid,
    cutoff_sigma: float = 2.0,
    klein_nishina: bool = True,
    value_dtype: type = VALUE_DTYPE,
) -> SystemMatrix:
    """t_ij of the cones on the grid (see module doc); ``value_dtype`` one of VALUE_DTYPES."""
    if value_dtype not in VALUE_DTYPES:
        raise ValueError(f"value_dtype {value_dtype} is not one of {VALUE_DTYPES}")
    n = len(cones)
    sin_el = np.sin(grid.elevation)
    cos_el = np.cos(grid.elevation)
    cos_az = np.cos(grid.azimuth)
    sin_az = np.sin(grid.azimuth)
    axis = np.ascontiguousarray(cones.axis, dtype=np.float64)
    cos_t = np.ascontiguousarray(cones.cos_theta, dtype=np.float64)
    sigma = np.ascontiguousarray(np.maximum(cones.sigma, 1e-4), dtype=np.float64)
    energy = np.ascontiguousarray(cones.energy, dtype=np.float64)
    cutoff = float(cutoff_sigma)
    nseg = np.zeros(n, dtype=np.int64)
    nval = np.zeros(n, dtype=np.int64)
    geo = (sin_el, cos_el, cos_az, sin_az, grid.cols)
    parallel = n >= PARALLEL_MIN_CONES and numba.get_num_threads() > 1
    # scratch rows for the runs the count pass finds (none past SCRATCH_RUNS_BYTES: then the
    # fill finds them again)
    cap = RUNS_PER_ROW * grid.rows
    if n * cap * 8 > SCRATCH_RUNS_BYTES:
        cap = 0
    tmp_pix = np.empty(max(1, n * cap), dtype=np.int32)
    tmp_len = np.empty(max(1, n * cap), dtype=np.int32)
    if n:
        with numba.parallel_chunksize(BUILD_CHUNK):
            _count_all[parallel](axis, cos_t, sigma, cutoff, *geo, nseg, nval, tmp_pix, tmp_len,
                                 cap)  # fmt: skip
    seg_ptr = np.zeros(n + 1, dtype=np.int64)
    val_ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(nseg, out=seg_ptr[1:])
    np.cumsum(nval, out=val_ptr[1:])
    seg_pix = np.zeros(seg_ptr[-1], dtype=np.int32)
    seg_len = np.zeros(seg_ptr[-1], dtype=np.int32)
    vals = np.zeros(val_ptr[-1], dtype=np.uint16 if value_dtype is Uint24 else value_dtype)
    scale = np.zeros(n, dtype=np.float64)
    # block pixels as uint16 where the grid (and its pad) fits: 5 % less to read per pass
    small = SMALL_BLOCK_PIXELS and grid.size + PAD <= np.iinfo(np.uint16).max
    if value_dtype is np.float32:
        blk_pix = np.empty(vals.size // PAD, dtype=np.uint16 if small else np.int32)
        if n:
            with numba.parallel_chunksize(BUILD_CHUNK):
                _fill_exact[parallel](axis, cos_t, sigma, energy, cutoff, bool(klein_nishina),
                                      *geo, seg_ptr, val_ptr, seg_pix, seg_len, vals, blk_pix,
                                      tmp_pix, tmp_len, cap)  # fmt: skip
        ones = np.ones(n, dtype=np.float32)
        return SystemMatrix(grid, seg_ptr, seg_pix, seg_len, val_ptr, vals, ones, blk_pix)
    if value_dtype is Uint24:
        low = np.empty(vals.size, dtype=np.uint8)
        blk_pix = np.empty(vals.size // PAD, dtype=np.uint16 if small else np.int32)
        if n:
            with numba.parallel_chunksize(BUILD_CHUNK):
                _fill_exact_q24[parallel](axis, cos_t, sigma, energy, cutoff,
                                          bool(klein_nishina), *geo, seg_ptr, val_ptr, seg_pix,
                                          seg_len, vals, low, scale, blk_pix, tmp_pix, tmp_len,
                                          cap)  # fmt: skip
        return SystemMatrix(grid, seg_ptr, seg_pix, seg_len, val_ptr, vals,
                            scale.astype(np.float32), blk_pix, low)  # fmt: skip
    if value_dtype is np.uint16:
        blk_pix = np.empty(vals.size // PAD, dtype=np.uint16 if small else np.int32)
        if n:
            with numba.parallel_chunksize(BUILD_CHUNK):
                _fill_exact_q16[parallel](axis, cos_t, sigma, energy, cutoff,
                                          bool(klein_nishina), *geo, seg_ptr, val_ptr, seg_pix,
                                          seg_len, vals, scale, blk_pix, tmp_pix, tmp_len,
                                          cap)  # fmt: skip
        return SystemMatrix(grid, seg_ptr, seg_pix, seg_len, val_ptr, vals,
                            scale.astype(np.float32), blk_pix)  # fmt: skip
    qmax = float(np.iinfo(value_dtype).max)
    if n:
        _fill_all[parallel](axis, cos_t, sigma, energy, cutoff, bool(klein_nishina), *geo, seg_ptr,
                  val_ptr, seg_pix, seg_len, vals, qmax, scale, tmp_pix, tmp_len, cap)  # fmt: skip
    return SystemMatrix(grid, seg_ptr, seg_pix, seg_len, val_ptr, vals, scale.astype(np.float32))


@njit(cache=True, fastmath=True)
def _forward_row(i, lam, seg_ptr, seg_pix, seg_len, val_ptr, vals):
    """sum_j q_ij lam_j of event i (in units of the event's scale)."""
    f = np.float32(0.0)
    p = val_ptr[i]
    for s in range(seg_ptr[i], seg_ptr[i + 1]):
        j0 = seg_pix[s]
        n = _padded(seg_len[s])
        lv = lam[j0 : j0 + n]
        vv = vals[p : p + n]
        for k in range(n):
            f += np.float32(np.int32(vv[k])) * lv[k]
        p += n
    return f


def _em_pass_py(lam, active, seg_ptr, seg_pix, seg_len, val_ptr, vals, bounds, back):
    """One EM back projection: back[c] = sum over chunk c's events of t_i / (t_i . lam).

    The event's scale cancels in t_ij / sum_l t_il lam_l, so the raw stored values are used.
    ``lam`` and ``back`` rows hold PAD extra pixels at the end for the pads of the last row.
    Events whose forward projection vanishes are switched off in ``active``."""
    for c in prange(bounds.size - 1):
        b = back[c]
        b[:] = 0.0
        for i in range(bounds[c], bounds[c + 1]):
            if not active[i]:
                continue
            f = _forward_row(i, lam, seg_ptr, seg_pix, seg_len, val_ptr, vals)
            if not (f > TINY):
                active[i] = False
                continue
            w = np.float32(1.0) / f
            p = val_ptr[i]
            for s in range(seg_ptr[i], seg_ptr[i + 1]):
                j0 = seg_pix[s]
                n = _padded(seg_len[s])
                bv = b[j0 : j0 + n]
                vv = vals[p : p + n]
                for k in range(n):
                    bv[k] += np.float32(np.int32(vv[k])) * w
                p += n


def _em_pass_float_py(lam, active, val_ptr, blk_pix, vals, bounds, back, scratch_len):
    """_em_pass_py for float32 values in blocks of PAD (see SystemMatrix.blk_pix): an event's
    forward projection, then its back projection while its values are still in L1; one back
    array per chunk of events, summed in _update. One 8-wide multiply / multiply-add per block
    (simd.py): a loop over an event's blocks has one exit per event, where a loop per run (~36
    values) paid vector epilogues and a mispredicted exit per run (40 % more CPU). The forward
    products go to a scratch row summed once per event (a sum chained block to block is
    latency-bound)."""
    for c in prange(bounds.size - 1):
        b = back[c]
        b[:] = 0.0
        prod = np.empty(scratch_len, dtype=np.float32)
        for i in range(bounds[c], bounds[c + 1]):
            if not active[i]:
                continue
            q0 = val_ptr[i] // PAD
            q1 = val_ptr[i + 1] // PAD
            for q in range(q0, q1):
                mul8(prod, PAD * (q - q0), vals, PAD * q, lam, at(blk_pix, q))
            f = np.float32(0.0)
            for k in range(PAD * (q1 - q0)):
                f += prod[k]
            if not (f > TINY):
                active[i] = False
                continue
            w = np.float32(1.0) / f
            for q in range(q0, q1):
                axpy8(b, at(blk_pix, q), vals, PAD * q, w)


# Waking the second thread costs milliseconds on a busy machine: small problems run serially.
# (serial_and_parallel: two plain builds of one function would share one numba cache entry.)
_em_pass = serial_and_parallel(_em_pass_py, nogil=True, fastmath=True)
_em_pass_float = serial_and_parallel(_em_pass_float_py, nogil=True, fastmath=True)
PARALLEL_MIN_NNZ = 4_000_000
CHUNKS_PER_THREAD = 4
DYNAMIC_CHUNKS = True


@njit(cache=True, nogil=True, fastmath=True)
def _update(lam, back, inv_s, image, s):
    """lam <- lam * sum_c back[c] / s; returns sum |delta(s lam)|."""
    npix = lam.size
    nchunk = back.shape[0]
    change = 0.0
    for j in range(npix):
        acc = np.float32(0.0)
        for c in range(nchunk):
            acc += back[c, j]
        new = lam[j] * acc * inv_s[j]
        if not math.isfinite(new):
            new = 0.0
        lam[j] = new
        img = new * s[j]
        change += abs(img - image[j])
        image[j] = img
    return change


@dataclass
class MlemResult:
    lam: np.ndarray  # (rows * cols,) emission estimate per pixel (arbitrary scale of s)
    image: np.ndarray  # (rows, cols) float32 expected counts s_j lambda_j, sums to events used
    iterations: int
    events_used: int
    no_support: int  # events dropped because their forward projection vanished
    active: np.ndarray  # (n,) bool, events that stayed in


def _chunk_bounds(row_nnz: np.ndarray, chunks: int) -> np.ndarray:
    """Split events into ``chunks`` contiguous groups of about equal work."""
    n = row_nnz.size
    cum = np.cumsum(row_nnz, dtype=np.float64)
    total = cum[-1] if n else 0.0
    if total <= 0:
        return np.linspace(0, n, chunks + 1).astype(np.int64)
    targets = total * np.arange(1, chunks) / chunks
    inner = np.searchsorted(cum, targets)
    return np.concatenate([[0], inner, [n]]).astype(np.int64)


def mlem(
    system: SystemMatrix,
    sensitivity: np.ndarray,
    iterations: int = 30,
    tolerance: float = 0.0,
    initial: np.ndarray | None = None,
) -> MlemResult:
    """Run list-mode MLEM. ``sensitivity`` (rows * cols,) s_j >= 0 (pixels with s_j = 0 stay 0).

    Stops after ``iterations`` or when sum |delta image| / events < ``tolerance``."""
    grid = system.grid
    npix = grid.size
    s = np.ascontiguousarray(sensitivity, dtype=np.float32).reshape(-1)
    if s.size != npix:
        raise ValueError(f"sensitivity has {s.size} pixels, grid has {npix}")
    s = np.where(np.isfinite(s) & (s > 0), s, 0).astype(np.float32)
    with np.errstate(divide="ignore"):
        inv_s = np.where(s > 0, 1.0 / s, 0.0).astype(np.float32)
    n = system.events
    row_nnz = system.row_nnz()
    active = row_nnz > 0
    if not active.any() or s.sum() <= 0:
        img = np.zeros(grid.shape, dtype=np.float32)
        return MlemResult(np.zeros(npix, np.float32), img, 0, 0, int(n), active)
    lam = np.zeros(npix + PAD, dtype=np.float32)  # the tail is the last row's pad: stays 0
    if initial is None:
        # uniform per steradian (not per pixel): the multiplicative updates keep the ratios of
        # pixels that no event tells apart, such as the tiny pixels next to a pole
        omega = grid.solid_angles
        lam[:npix] = np.where(s > 0, omega * active.sum() / float((s * omega).sum()), 0.0)
    else:
        lam[:npix] = np.asarray(initial, dtype=np.float32).reshape(-1)
    s = np.concatenate([s, np.zeros(PAD, np.float32)])
    inv_s = np.concatenate([inv_s, np.zeros(PAD, np.float32)])
    image = (lam * s).astype(np.float32)
    parallel = system.nnz >= PARALLEL_MIN_NNZ and numba.get_num_threads() > 1
    if system.blk_pix is not None:
        scratch_len = int(row_nnz.max())

        def em_pass(lam, active, seg_ptr, seg_pix, seg_len, val_ptr, vals, bounds, back):
            _em_pass_float[parallel](lam, active, val_ptr, system.blk_pix, system.pass_values,
                                     bounds, back, scratch_len)  # fmt: skip
    else:
        em_pass = _em_pass[parallel]
    chunks = max(1, min(n, CHUNKS_PER_THREAD * numba.get_num_threads())) if parallel else 1
    bounds = _chunk_bounds(row_nnz, chunks)
    back = np.zeros((bounds.size - 1, npix + PAD), dtype=np.float32)
    done = 0
    for _ in range(int(iterations)):
        # chunks handed out one at a time: on a shared machine a thread that gets less of a
        # core takes fewer chunks instead of holding up the pass
        with numba.parallel_chunksize(1 if DYNAMIC_CHUNKS else 0):
            em_pass(lam, active, system.seg_ptr, system.seg_pix, system.seg_len,
                    system.val_ptr, system.vals, bounds, back)  # fmt: skip
        used = int(active.sum())
        if used == 0:
            lam[:] = 0.0
            image[:] = 0.0
            done += 1
            break
        change = _update(lam, back, inv_s, image, s)
        done += 1
        if tolerance > 0 and change / used < tolerance:
            break
    used = int(active.sum())
    image = image[:npix].reshape(grid.shape)
    return MlemResult(lam[:npix], image, done, used, int(n - used), active)
