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
Nothing is stored: every iteration recomputes t_ij, one event at a time, keeping its support in a
scratch buffer between the forward and the back projection (numba, events split in chunks that
run in parallel, one back-projection buffer per chunk).

Coarse to fine: start on a coarse grid over the bounds; after its iterations, split the voxels
that hold ``refine_mass`` of the source activity (at most ``max_refined``) into 8 children
carrying an eighth of the parent each, and iterate again; repeat for ``levels`` levels. The
result is an adaptive (octree-like) voxel set: fine where the sources are, coarse elsewhere.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np
from numba import njit, prange

from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.near_field import background_density, kernel_table

_TINY = 1e-300


@njit(cache=True, fastmath=True)
def _event_row(
    i,
    apex,
    axis,
    cos_th,
    sin_th,
    core_var,
    energy,
    rot,
    centres,
    half_var,
    hv_max,
    f,
    mu,
    r_min,
    cutoff,
    use_kn,
    near_m,
    idx,
    val,
):
    """t_ij of event i over all voxels into (idx, val); returns the count.

    The angular offset uses 2 (1 - cos(delta)) for delta^2 (cos delta from c and the cone's
    cos / sin: no acos), 1.6 % short at 25 deg, where the kernel is already ~3 sigma out; the
    attenuation exp(-mu r) uses its second-order series (mu r < 0.2 in any room)."""
    ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
    ct = cos_th[i]
    st = sin_th[i]
    v0 = core_var[i]
    vmax = v0 + hv_max / (near_m * near_m)
    band = cutoff * math.sqrt(vmax)
    th = math.atan2(st, ct)
    c_hi = math.cos(max(0.0, th - band))
    c_lo = math.cos(min(math.pi, th + band))
    cut2 = cutoff * cutoff
    r00, r01, r02 = rot[i, 0, 0], rot[i, 0, 1], rot[i, 0, 2]
    r10, r11, r12 = rot[i, 1, 0], rot[i, 1, 1], rot[i, 1, 2]
    r20, r21, r22 = rot[i, 2, 0], rot[i, 2, 1], rot[i, 2, 2]
    kn_k = energy[i] / 510.99895
    px, py, pz = apex[i, 0], apex[i, 1], apex[i, 2]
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
        r = r2 * inv_r
        rr = max(r, r_min)
        var = v0 + half_var[j] / (rr * rr)
        cos_delta = c * ct + math.sqrt(max(1.0 - c * c, 0.0)) * st
        q = 2.0 * (1.0 - cos_delta) / var
        if q > cut2:
            continue
        ux, uy, uz = dx * inv_r, dy * inv_r, dz * inv_r
        wx = r00 * ux + r10 * uy + r20 * uz
        wy = r01 * ux + r11 * uy + r21 * uz
        wz = r02 * ux + r12 * uy + r22 * uz
        area = f[0] + f[1] * abs(wz) + f[2] * wz * wz + f[3] * abs(wx * wy)
        mr = mu * rr
        radial = (1.0 - mr + 0.5 * mr * mr) / (12.566370614359172 * rr * rr)
        k = math.exp(-0.5 * q) / math.sqrt(var)
        if use_kn:
            p = 1.0 / (1.0 + kn_k * (1.0 - c))
            k *= p * p * (p + 1.0 / p - (1.0 - c * c))
        idx[nb] = j
        val[nb] = max(area, 1e-12) * radial * k
        nb += 1
    return nb


def _em_pass_py(
    apex,
    axis,
    cos_th,
    sin_th,
    core_var,
    energy,
    rot,
    beta,
    centres,
    half_var,
    f,
    mu,
    r_min,
    cutoff,
    use_kn,
    near_m,
    lam,
    lam_bg,
    bounds,
    back,
    back_bg,
    logf,
):
    """One MLEM iteration's projections: back[c] += t_ij / f_i over chunk c's events."""
    nvox = centres.shape[0]
    hv_max = half_var.max()
    for c in prange(bounds.size - 1):
        idx = np.empty(nvox, dtype=np.int32)
        val = np.empty(nvox, dtype=np.float64)
        b = back[c]
        b[:] = 0.0
        bb = 0.0
        lf = 0.0
        for i in range(bounds[c], bounds[c + 1]):
            nb = _event_row(
                i,
                apex,
                axis,
                cos_th,
                sin_th,
                core_var,
                energy,
                rot,
                centres,
                half_var,
                hv_max,
                f,
                mu,
                r_min,
                cutoff,
                use_kn,
                near_m,
                idx,
                val,
            )
            fwd = beta[i] * lam_bg
            for k in range(nb):
                fwd += val[k] * lam[idx[k]]
            if not (fwd > 1e-300):
                continue
            inv = 1.0 / fwd
            for k in range(nb):
                b[idx[k]] += val[k] * inv
            bb += beta[i] * inv
            lf += math.log(fwd)
        back_bg[c] = bb
        logf[c] = lf


_em_pass = {
    True: njit(cache=True, nogil=True, fastmath=True, parallel=True)(_em_pass_py),
    False: njit(cache=True, nogil=True, fastmath=True)(_em_pass_py),
}
PARALLEL_MIN_PAIRS = 2_000_000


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

    def __post_init__(self) -> None:
        if not (0.01 <= self.coarse_voxel_m <= 5.0 and 0 <= self.levels <= 6):
            raise ValueError("coarse_voxel_m must be in [0.01, 5] m and levels in [0, 6]")
        if self.coarse_iterations < 1 or self.fine_iterations < 1:
            raise ValueError("iterations must be >= 1")
        if not (0 < self.refine_mass <= 1 and self.max_refined >= 1):
            raise ValueError("refine_mass must be in (0, 1] and max_refined >= 1")
        if not 1.0 <= self.cutoff_sigma <= 6.0:
            raise ValueError("cutoff_sigma must be in [1, 6]")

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


class Mlem3d:
    """3D list-mode MLEM of one window's data; see the module docstring."""

    def __init__(
        self, data: ListModeData, bounds: np.ndarray, config: Mlem3dConfig | None = None
    ) -> None:
        self.data = data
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

    def _iterate(
        self, vox: VoxelSet, lam: np.ndarray, lam_bg: float, iterations: int, trace: list[float]
    ) -> tuple[np.ndarray, float, np.ndarray]:
        d = self.data
        cfg = self.config
        sens = d.sensitivity(vox.centres)
        sens = np.where(sens > 0, sens, 0.0)
        inv_s = np.where(sens > 0, 1.0 / np.maximum(sens, _TINY), 0.0)
        live = max(d.live_s, 1e-9)
        half_var = np.ascontiguousarray(vox.size**2 / 12.0)
        n = d.n
        parallel = n * len(vox) >= PARALLEL_MIN_PAIRS and numba.get_num_threads() > 1
        chunks = max(1, min(n, 4 * numba.get_num_threads())) if parallel else 1
        bounds = np.linspace(0, n, chunks + 1).astype(np.int64)
        back = np.zeros((chunks, len(vox)))
        back_bg = np.zeros(chunks)
        logf = np.zeros(chunks)
        em = _em_pass[parallel]
        lam = np.ascontiguousarray(lam, dtype=np.float64)
        for _ in range(int(iterations)):
            em(
                d.apex,
                d.axis,
                self.cos_th,
                self.sin_th,
                self.core_var,
                d.energy,
                d.rot,
                self.beta,
                vox.centres,
                half_var,
                d.f,
                d.mu,
                d.settings.r_min_m,
                cfg.cutoff_sigma,
                d.settings.klein_nishina,
                cfg.near_m,
                lam,
                lam_bg,
                bounds,
                back,
                back_bg,
                logf,
            )
            trace.append(float(logf.sum() - sens @ lam - lam_bg * live))
            lam = lam * back.sum(axis=0) * inv_s
            lam_bg = lam_bg * float(back_bg.sum()) / live
            lam[~np.isfinite(lam)] = 0.0
        return lam, float(lam_bg), sens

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
        lam, lam_bg, sens = self._iterate(vox, lam, lam_bg, cfg.coarse_iterations, trace)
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
            t0 = time.perf_counter()
            lam, lam_bg, sens = self._iterate(vox, lam, lam_bg, cfg.fine_iterations, trace)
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
