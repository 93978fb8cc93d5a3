"""Plain-numpy photon transport and response: the benchmark's reference and a cross-check.

Same photon physics and tables as :mod:`gamma_loc.sim.transport` (photoelectric with K
fluorescence, Klein-Nishina Compton, Rayleigh, pair production; pixel merge, depth and energy
blur, threshold) in the *point-deposit* model (no electron transport: it matches the kernel run
with ``TransportOptions(electrons=False)``), written as array operations over the photons still
alive, one interaction step at a time. It draws its random numbers from numpy, so it agrees with
the kernel in distribution only.
"""

from __future__ import annotations

import numpy as np

from gamma_loc.physics.compton import MC2_KEV, sample_kn_cos_theta
from gamma_loc.sim import transport as tr


def _rotate(d: np.ndarray, cos_t: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Turn unit vectors d (n, 3) by polar angle acos(cos_t) and azimuth phi."""
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t**2))
    dx, dy, dz = d.T
    t = np.sqrt(np.maximum(1e-300, 1.0 - dz * dz))
    cp, sp = np.cos(phi), np.sin(phi)
    out = np.empty_like(d)
    out[:, 0] = dx * cos_t + sin_t * (dx * dz * cp - dy * sp) / t
    out[:, 1] = dy * cos_t + sin_t * (dy * dz * cp + dx * sp) / t
    out[:, 2] = dz * cos_t - sin_t * cp * t
    polar = np.abs(dz) > 0.99999999
    if polar.any():
        s = np.sign(dz[polar])
        out[polar, 0] = sin_t[polar] * cp[polar]
        out[polar, 1] = sin_t[polar] * sp[polar]
        out[polar, 2] = s * cos_t[polar]
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _isotropic(rng: np.random.Generator, n: int) -> np.ndarray:
    c = 2.0 * rng.random(n) - 1.0
    phi = 2.0 * np.pi * rng.random(n)
    s = np.sqrt(1.0 - c * c)
    return np.stack([s * np.cos(phi), s * np.sin(phi), c], axis=1)


def _rayleigh_cos(e: np.ndarray, x0: float, rng: np.random.Generator) -> np.ndarray:
    lam = tr.HC_KEV_ANGSTROM / e
    umax = 1.0 / (lam * lam * x0 * x0)
    tail = (1.0 + umax) ** -3.0
    out = np.empty(e.size)
    todo = np.arange(e.size)
    while todo.size:
        r = rng.random(todo.size)
        u = (1.0 - r * (1.0 - tail[todo])) ** (-1.0 / 3.0) - 1.0
        c = np.maximum(1.0 - 2.0 * u * x0 * x0 * lam[todo] ** 2, -1.0)
        ok = rng.random(todo.size) * 2.0 <= 1.0 + c * c
        out[todo[ok]] = c[ok]
        todo = todo[~ok]
    return out


def _entry(p: np.ndarray, d: np.ndarray, h: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-h - p) / d
        t2 = (h - p) / d
    lo = np.where(d == 0, np.where(np.abs(p) <= h, -np.inf, np.inf), np.minimum(t1, t2))
    hi = np.where(d == 0, np.where(np.abs(p) <= h, np.inf, -np.inf), np.maximum(t1, t2))
    t_lo, t_hi = lo.max(axis=1), hi.min(axis=1)
    return np.where((t_hi >= t_lo) & (t_hi > 0), np.maximum(t_lo, 0.0), -1.0)


def _exit(p: np.ndarray, d: np.ndarray, h: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d > 0, (h - p) / d, np.where(d < 0, (-h - p) / d, np.inf))
    return np.maximum(t.min(axis=1), 0.0)


def transport_point_source(
    n: int,
    src: np.ndarray,
    cos_alpha: float,
    energy_keV: float,
    rng: np.random.Generator,
    tables,
    resp: np.ndarray,
) -> dict[str, np.ndarray]:
    """Transport ``n`` photons of one energy from ``src`` into the cone, then the response.

    Returns per-event arrays: ``photon`` (index), ``n_hits``, ``energy`` (measured sum, keV) and
    per-hit ``hit_event``, ``hit_energy``, ``hit_pixel``; plus ``entered`` (count).
    """
    table, ln_e0, inv_dln, fl_frac, fl = tables[:5]  # (the electron tables are not used)
    fl_edge, fl_ka, fl_kb, fl_pkb = fl[tr.FL_EDGE], fl[tr.FL_KA], fl[tr.FL_KB], fl[tr.FL_PKB]
    fl_prob = fl[tr.FL_PK] * fl[tr.FL_YIELD]
    h = np.array([resp[tr.R_HX], resp[tr.R_HY], resp[tr.R_HZ]])
    src = np.asarray(src, dtype=float)
    axis = -src / np.linalg.norm(src)
    ct = 1.0 - rng.random(n) * (1.0 - cos_alpha)
    d = _rotate(np.broadcast_to(axis, (n, 3)).copy(), ct, 2.0 * np.pi * rng.random(n))
    t = _entry(np.broadcast_to(src, (n, 3)), d, h)
    inside = t >= 0
    photon = np.flatnonzero(inside)
    pos = src + t[inside, None] * d[inside]
    d = d[inside]
    e = np.full(photon.size, float(energy_keV))
    path = np.zeros(photon.size)
    n_grid = table.shape[1]
    deposits: list[tuple[np.ndarray, ...]] = []  # (photon, x, y, z, energy, path)
    while photon.size:
        f = np.clip((np.log(np.maximum(e, tr.E_CUTOFF_KEV)) - ln_e0) * inv_dln, 0, None)
        i = np.minimum(f.astype(np.int64), n_grid - 2)
        u = f - i
        mu = table[:, i] + u * (table[:, i + 1] - table[:, i])  # (4, m)
        mu_t = mu.sum(axis=0)
        s = -np.log(1.0 - rng.random(photon.size)) / mu_t
        stays = s < _exit(pos, d, h)
        mu = mu[:, stays]
        photon, pos, d, e, path, s, mu_t, i, u = (
            a[stays] for a in (photon, pos, d, e, path, s, mu_t, i, u)
        )
        pos = pos + s[:, None] * d
        path = path + s
        r = rng.random(photon.size) * mu_t
        is_photo = r < mu[0]
        is_compton = ~is_photo & (r < mu[0] + mu[2])
        is_rayleigh = ~is_photo & ~is_compton & (r < mu[0] + mu[2] + mu[1])
        is_pair = ~(is_photo | is_compton | is_rayleigh)
        dep = np.zeros(photon.size)
        new = []  # secondaries: (photon, pos, dir, energy, path)
        # photoelectric with K fluorescence
        k = np.flatnonzero(is_photo)
        dep[k] = e[k]
        if k.size and fl_edge.size:
            frac = fl_frac[:, i[k]] + u[k] * (fl_frac[:, i[k] + 1] - fl_frac[:, i[k]])
            el = (rng.random(k.size)[None, :] >= np.cumsum(frac, axis=0)).sum(axis=0)
            el = np.minimum(el, fl_edge.size - 1)
            fluor = (e[k] > fl_edge[el]) & (rng.random(k.size) < fl_prob[el])
            kf = k[fluor]
            ex = np.where(
                rng.random(kf.size) < fl_pkb[el[fluor]], fl_kb[el[fluor]], fl_ka[el[fluor]]
            )
            dep[kf] -= ex
            new.append((photon[kf], pos[kf], _isotropic(rng, kf.size), ex, path[kf]))
        # Compton
        k = np.flatnonzero(is_compton)
        c = sample_kn_cos_theta(e[k], rng)
        e2 = e[k] / (1.0 + (e[k] / MC2_KEV) * (1.0 - c))
        dep[k] = e[k] - e2
        d[k] = _rotate(d[k], c, 2.0 * np.pi * rng.random(k.size))
        e[k] = e2
        # Rayleigh
        k = np.flatnonzero(is_rayleigh)
        d[k] = _rotate(
            d[k], _rayleigh_cos(e[k], resp[tr.R_X0], rng), 2.0 * np.pi * rng.random(k.size)
        )
        # pair production
        k = np.flatnonzero(is_pair)
        above = e[k] > 2 * MC2_KEV
        dep[k] = np.where(above, e[k] - 2 * MC2_KEV, e[k])
        ka = k[above]
        if ka.size:
            w = _isotropic(rng, ka.size)
            for sign in (1.0, -1.0):
                new.append((photon[ka], pos[ka], sign * w, np.full(ka.size, MC2_KEV), path[ka]))
        has = dep > 0
        deposits.append((photon[has], *pos[has].T, dep[has], path[has]))
        alive = is_compton | is_rayleigh
        alive &= e >= tr.E_CUTOFF_KEV
        cut = (is_compton | is_rayleigh) & (e < tr.E_CUTOFF_KEV)
        if cut.any():
            deposits.append((photon[cut], *pos[cut].T, e[cut], path[cut]))
        parts = [(photon[alive], pos[alive], d[alive], e[alive], path[alive]), *new]
        photon = np.concatenate([p[0] for p in parts])
        pos = np.concatenate([p[1] for p in parts])
        d = np.concatenate([p[2] for p in parts])
        e = np.concatenate([p[3] for p in parts])
        path = np.concatenate([p[4] for p in parts])
    return _respond(deposits, resp, rng) | {"entered": np.array(int(inside.sum()))}


def _respond(deposits, resp: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    if deposits:
        ph, x, y, _, e, _ = (np.concatenate(a) for a in zip(*deposits, strict=True))
    else:
        ph = np.zeros(0, np.int64)
        x = y = e = np.zeros(0)
    pitch, npix = resp[tr.R_PITCH], int(resp[tr.R_NPIX])
    half = 0.5 * pitch * npix
    ix = np.clip(((x + half) / pitch).astype(np.int64), 0, npix - 1)
    iy = np.clip(((y + half) / pitch).astype(np.int64), 0, npix - 1)
    key = ph * (npix * npix) + ix * npix + iy
    uniq, inv = np.unique(key, return_inverse=True)
    pe = np.bincount(inv, weights=e)
    var = resp[tr.R_A2] + resp[tr.R_B] * pe + resp[tr.R_C2] * pe * pe
    em = pe + np.sqrt(var) / 2.3548200450309493 * rng.standard_normal(pe.size)
    keep = em >= resp[tr.R_THRESHOLD]
    hit_photon = uniq[keep] // (npix * npix)
    hit_energy = em[keep]
    events, hit_event, n_hits = np.unique(hit_photon, return_inverse=True, return_counts=True)
    energy = np.bincount(hit_event, weights=hit_energy)
    return {
        "photon": events,
        "n_hits": n_hits,
        "energy": energy,
        "hit_event": hit_event,
        "hit_energy": hit_energy,
        "hit_pixel": uniq[keep] % (npix * npix),
    }
