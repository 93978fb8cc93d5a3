"""numba photon transport in the CdZnTe crystal and the detector response (the hot loop).

Everything here is in the camera frame, metres and keV. The crystal is the box
[-hx, hx] x [-hy, hy] x [-hz, hz]. A photon is followed until it is absorbed or leaves the crystal:

- free path from the total linear attenuation, tabulated on a log energy grid;
- photoelectric absorption: the photoelectron gets E - B (B the K binding energy for a K-shell
  absorption in Cd or Te, else 0) in the Sauter direction; a K vacancy emits a K x-ray with the
  fluorescence yield (transported: it may escape, giving escape peaks 23-31 keV below a line),
  the rest of B is local (Auger);
- Compton scattering, exact Klein-Nishina (Kahn's method), free electrons at rest (binding and
  Doppler broadening are not modelled: about 1 deg at 662 keV); the electron takes E - E' along
  the momentum transfer;
- Rayleigh scattering: Thomson angular law times a screened atomic form factor (see
  :func:`_sample_rayleigh_cos`), no energy deposit;
- pair production above 1022 keV: the kinetic energy is shared uniformly by the electron and
  the positron (directions: modified Tsai); the positron annihilates at rest where it stops.

Electrons and positrons are transported by :mod:`gamma_loc.sim.electrons` (condensed history:
ranges, straggling, multiple scattering, escapes, bremsstrahlung photons). With electron
transport off (``resp[R_ELECTRONS] = 0``: the point-deposit model) their kinetic energy is
deposited at the interaction point and a positron annihilates there.

The response then merges the deposits of each pixel (energy sum, energy-weighted depth), reports
the lateral position at the pixel centre, blurs the depth (Gaussian) and the energy (per-pixel
FWHM(E) = sqrt(a^2 + b E + (c E)^2)), applies the per-pixel threshold, and lists the surviving
pixels of the event in a random order.

Random numbers come from :mod:`gamma_loc.sim.rng` (xoroshiro128+), seeded at the start of every
kernel call from the caller's ``numpy.random.Generator`` (so a seeded simulator is reproducible).

Speed notes: arrays are packed into few 2-D buffers and the per-photon work is one loop with the
helpers inlined, because every array handed to a non-inlined numba call costs a reference-count
round trip (~20 ns), which at 30 arrays was more than the physics.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from gamma_loc.physics.compton import MC2_KEV, kahn_trial
from gamma_loc.sim.electrons import (
    D_E,
    D_PATH,
    D_PIX,
    D_Z,
    I_ESC_CHARGED,
    I_ESC_E,
    I_FX,
    I_FY,
    I_FZ,
    I_HAS_FIRST,
    I_INTERACTED,
    I_NESC,
    I_NFLUOR,
    I_NINTER,
    KIND_ELECTRON,
    KIND_FLUOR,
    KIND_GAMMA,
    KIND_POSITRON,
    MAX_DEPOSITS,
    MAX_STACK,
    N_DEP_ROWS,
    N_INFO,
    N_STACK_COLS,
    R_A2,
    R_B,
    R_C2,
    R_ELECTRONS,
    R_HX,
    R_HY,
    R_HZ,
    R_NPIX,
    R_PITCH,
    R_SIGMA_Z,
    R_THRESHOLD,
    R_X0,
    S_DX,
    S_DY,
    S_DZ,
    S_E,
    S_KIND,
    S_PATH,
    S_X,
    S_Y,
    S_Z,
    deposit,
    exit_distance,
    isotropic,
    push_photon,
    rotate,
    sample_sauter_cos,
    sample_tsai_angle,
    track_electron,
)
from gamma_loc.sim.rng import normal_pair, seed_state, uniform

HC_KEV_ANGSTROM = 12.398419843  # lambda[A] = hc / E
MAX_ORDER = 16  # truth: interaction order recorded for the first 16 pixels of an event
MAX_PIXELS_PER_EVENT = 121
E_CUTOFF_KEV = 1.0  # below this a photon is absorbed where it is

# fluorescence table rows (per element): K edge keV, P(K shell | photoabsorption), K
# fluorescence yield, K-alpha keV, K-beta keV, P(K-beta | K x-ray)
FL_EDGE, FL_PK, FL_YIELD, FL_KA, FL_KB, FL_PKB = range(6)
N_FL_ROWS = 6
# packed outputs: hit_i[h] = event slot; hit_f[h] = x, y, z, energy;
# ev_i[e] = photon index, photon interactions, hits, full-energy flag, fluorescence x-rays
#   absorbed, electrons escaped;
# ev_f[e] = emitted keV, direction (3), deposited keV, first interaction position (3), keV
#   escaped (all particles), keV carried out by electrons and positrons
HF_X, HF_Y, HF_Z, HF_E = range(4)
EI_PHOTON, EI_NINTER, EI_NHITS, EI_FULL, EI_NFLUOR, EI_NESC = range(6)
EF_E0, EF_DX, EF_DY, EF_DZ, EF_DEP, EF_FX, EF_FY, EF_FZ, EF_ESC, EF_ESC_CHARGED = range(10)
# photon sources of the shared kernel loop
MODE_POINT, MODE_ISOTROPIC, MODE_BEAM = range(3)

# fastmath without "nnan"/"ninf": contraction and reassociation only (the code never makes inf)
_FAST = {"contract", "arcp", "reassoc", "afn"}
_JIT_INLINE = {"cache": True, "inline": "always", "error_model": "numpy", "fastmath": _FAST}


@numba.njit(**_JIT_INLINE)
def _grid_pos(e_kev, ln_e0, inv_dln, n_grid):
    f = (math.log(e_kev) - ln_e0) * inv_dln
    if f < 0.0:
        f = 0.0
    i = int(f)
    if i > n_grid - 2:
        i = n_grid - 2
    return i, f - i


_exit_distance = exit_distance
_rotate = rotate
_isotropic = isotropic


@numba.njit(**_JIT_INLINE)
def _slab(p, d, h):
    """Entry/exit parameters of the ray p + t d with the slab |x| <= h (lo > hi: miss)."""
    if d == 0.0:
        if -h <= p <= h:
            return -1e300, 1e300
        return 1.0, -1.0
    t1 = (-h - p) / d
    t2 = (h - p) / d
    if t1 < t2:
        return t1, t2
    return t2, t1


@numba.njit(**_JIT_INLINE)
def _entry_distance(px, py, pz, dx, dy, dz, hx, hy, hz):
    """Distance along the ray to where it enters the crystal (0 if inside), -1 if it misses."""
    lo1, hi1 = _slab(px, dx, hx)
    lo2, hi2 = _slab(py, dy, hy)
    lo3, hi3 = _slab(pz, dz, hz)
    lo = max(lo1, lo2, lo3)
    hi = min(hi1, hi2, hi3)
    if hi < lo or hi <= 0.0:
        return -1.0
    return max(lo, 0.0)


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)
def _sample_rayleigh_cos(e_kev, x0, rs):
    """cos(theta) for coherent scattering: Thomson (1 + cos^2)/2 times |F(x)/Z|^2.

    F(x)/Z = (1 + x^2/x0^2)^-2 (a screened-atom form factor; x = sin(theta/2)/lambda in 1/A,
    x0 the material's screening scale). d(cos) is proportional to d(x^2), so x^2 is drawn from
    (1 + u)^-4 du by inversion and the Thomson factor (>= 1/2) by rejection.
    """
    lam = HC_KEV_ANGSTROM / e_kev
    umax = 1.0 / (lam * lam * x0 * x0)  # theta = 180 deg
    tail = (1.0 + umax) ** -3.0
    while True:
        r = uniform(rs)
        u = (1.0 - r * (1.0 - tail)) ** (-1.0 / 3.0) - 1.0
        c = 1.0 - 2.0 * u * x0 * x0 * lam * lam
        if c < -1.0:
            c = -1.0
        if uniform(rs) * 2.0 <= 1.0 + c * c:
            return c


@numba.njit(**_JIT_INLINE)
def _sample_kn(e_kev, rs):
    k = e_kev / MC2_KEV
    while True:
        ok, c = kahn_trial(k, uniform(rs), uniform(rs), uniform(rs))
        if ok:
            return c


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)  # a call: compile time
def _charged(px, py, pz, dx, dy, dz, t, path, positron, resp, dep, nd, st, ns, rs):
    """An electron/positron born at p: queued for tracking, or (point-deposit model, or no room
    on the stack) absorbed at p, a positron annihilating there."""
    kind = KIND_POSITRON if positron else KIND_ELECTRON
    if resp[R_ELECTRONS] > 0.0 and ns < st.shape[0]:
        return nd, push_photon(st, ns, px, py, pz, dx, dy, dz, t, path, kind)
    nd = deposit(dep, nd, px, py, pz, t, path, resp)
    if positron:
        if ns + 2 > st.shape[0]:
            return deposit(dep, nd, px, py, pz, 2.0 * MC2_KEV, path, resp), ns
        ux, uy, uz = isotropic(rs)
        ns = push_photon(st, ns, px, py, pz, ux, uy, uz, MC2_KEV, path, KIND_GAMMA)
        ns = push_photon(st, ns, px, py, pz, -ux, -uy, -uz, MC2_KEV, path, KIND_GAMMA)
    return nd, ns


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)  # a call: compile time
def _photoabsorb(px, py, pz, dx, dy, dz, e, path, i, u, fl_frac, fl, resp, dep, nd, st, ns, rs):
    """Photoelectric absorption: the element, its K shell and K x-ray, the photoelectron."""
    binding = 0.0
    local = 0.0
    n_el = fl.shape[1]
    if n_el > 0:
        re = uniform(rs)
        acc = 0.0
        for j in range(n_el):
            acc += fl_frac[j, i] + u * (fl_frac[j, i + 1] - fl_frac[j, i])
            if re < acc:
                if e > fl[FL_EDGE, j] and uniform(rs) < fl[FL_PK, j]:
                    binding = fl[FL_EDGE, j]
                    local = binding
                    if uniform(rs) < fl[FL_YIELD, j]:
                        ex = fl[FL_KB, j] if uniform(rs) < fl[FL_PKB, j] else fl[FL_KA, j]
                        ux, uy, uz = isotropic(rs)
                        ns2 = push_photon(st, ns, px, py, pz, ux, uy, uz, ex, path, KIND_FLUOR)
                        if ns2 > 0:
                            ns = ns2
                            local = binding - ex
                break
    nd = deposit(dep, nd, px, py, pz, local, path, resp)
    ux, uy, uz = dx, dy, dz
    if resp[R_ELECTRONS] > 0.0:
        c = sample_sauter_cos(e - binding, rs)
        ux, uy, uz = rotate(dx, dy, dz, c, 2.0 * math.pi * uniform(rs))
    return _charged(px, py, pz, ux, uy, uz, e - binding, path, False, resp, dep, nd, st, ns, rs)


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)  # a call: compile time
def _pair(px, py, pz, dx, dy, dz, e, path, resp, dep, nd, st, ns, rs):
    """Pair production: electron and positron share E - 2 m c^2 (uniformly)."""
    if e <= 2.0 * MC2_KEV:
        return deposit(dep, nd, px, py, pz, e, path, resp), ns  # numerically at threshold
    kinetic = e - 2.0 * MC2_KEV
    if resp[R_ELECTRONS] <= 0.0:
        return _charged(px, py, pz, dx, dy, dz, kinetic, path, True, resp, dep, nd, st, ns, rs)
    t_e = uniform(rs) * kinetic
    t_p = kinetic - t_e
    phi = 2.0 * math.pi * uniform(rs)
    th = sample_tsai_angle(t_e + MC2_KEV, rs)
    ux, uy, uz = rotate(dx, dy, dz, math.cos(th), phi)
    nd, ns = _charged(px, py, pz, ux, uy, uz, t_e, path, False, resp, dep, nd, st, ns, rs)
    th = sample_tsai_angle(t_p + MC2_KEV, rs)
    ux, uy, uz = rotate(dx, dy, dz, math.cos(th), phi + math.pi)
    return _charged(px, py, pz, ux, uy, uz, t_p, path, True, resp, dep, nd, st, ns, rs)


@numba.njit(**_JIT_INLINE)
def _mu(table, i, u):
    """(photo, Rayleigh, Compton, pair) linear attenuation at grid position (i, u)."""
    mu_p = table[0, i] + u * (table[0, i + 1] - table[0, i])
    mu_r = table[1, i] + u * (table[1, i + 1] - table[1, i])
    mu_c = table[2, i] + u * (table[2, i + 1] - table[2, i])
    mu_pp = table[3, i] + u * (table[3, i + 1] - table[3, i])
    return mu_p, mu_r, mu_c, mu_pp


@numba.njit(**_JIT_INLINE)
def transport_photon(
    px, py, pz, dx, dy, dz, e_kev, table, ln_e0, inv_dln, fl_frac, fl, etab, ep, resp, dep, st,
    info, rs,
):  # fmt: skip
    """Follow one photon that is inside the crystal (and all its secondaries); fill ``dep``
    (electrons.D_* rows) and ``info`` (electrons.I_* slots). Returns the number of deposits."""
    hx, hy, hz = resp[R_HX], resp[R_HY], resp[R_HZ]
    n_grid = table.shape[1]
    info[:] = 0.0
    nd = 0
    ns = 0
    path = 0.0
    kind = KIND_GAMMA
    alive = True
    primary = True
    while True:
        if not alive:
            if ns == 0:
                break
            ns -= 1
            primary = False
            px, py, pz = st[ns, S_X], st[ns, S_Y], st[ns, S_Z]
            dx, dy, dz = st[ns, S_DX], st[ns, S_DY], st[ns, S_DZ]
            e_kev, path, kind = st[ns, S_E], st[ns, S_PATH], st[ns, S_KIND]
            alive = True
            if kind >= KIND_ELECTRON:  # the one place where tracks are followed (compile time)
                nd, ns = track_electron(
                    px, py, pz, dx, dy, dz, e_kev, path, kind == KIND_POSITRON, etab, ep, resp,
                    dep, nd, st, ns, info, rs,
                )  # fmt: skip
                alive = False
                continue
        if e_kev < E_CUTOFF_KEV:
            nd = deposit(dep, nd, px, py, pz, e_kev, path, resp)
            alive = False
            continue
        i, u = _grid_pos(e_kev, ln_e0, inv_dln, n_grid)
        mu_p, mu_r, mu_c, mu_pp = _mu(table, i, u)
        mu_t = mu_p + mu_r + mu_c + mu_pp
        s = -math.log(1.0 - uniform(rs)) / mu_t
        if s >= _exit_distance(px, py, pz, dx, dy, dz, hx, hy, hz):
            info[I_ESC_E] += e_kev  # escapes
            alive = False
            continue
        px += s * dx
        py += s * dy
        pz += s * dz
        path += s
        if primary:
            info[I_INTERACTED] = 1.0
        r = uniform(rs) * mu_t
        if mu_p + mu_c <= r < mu_p + mu_c + mu_r:
            c = _sample_rayleigh_cos(e_kev, resp[R_X0], rs)
            dx, dy, dz = _rotate(dx, dy, dz, c, 2.0 * math.pi * uniform(rs))
            continue  # no energy deposited, not an interaction the camera sees
        if kind == KIND_GAMMA:
            info[I_NINTER] += 1.0
        elif r < mu_p:
            info[I_NFLUOR] += 1.0
        if primary and info[I_HAS_FIRST] == 0.0:
            info[I_HAS_FIRST] = 1.0
            info[I_FX], info[I_FY], info[I_FZ] = px, py, pz
        if r < mu_p:
            nd, ns = _photoabsorb(
                px, py, pz, dx, dy, dz, e_kev, path, i, u, fl_frac, fl, resp, dep, nd, st, ns, rs
            )
            alive = False
        elif r < mu_p + mu_c:
            c = _sample_kn(e_kev, rs)
            e2 = e_kev / (1.0 + (e_kev / MC2_KEV) * (1.0 - c))
            ox, oy, oz = dx, dy, dz
            dx, dy, dz = _rotate(dx, dy, dz, c, 2.0 * math.pi * uniform(rs))
            # the electron takes the momentum transfer E k_in - E' k_out
            qx, qy, qz = e_kev * ox - e2 * dx, e_kev * oy - e2 * dy, e_kev * oz - e2 * dz
            qn = math.sqrt(qx * qx + qy * qy + qz * qz)
            nd, ns = _charged(
                px, py, pz, qx / qn, qy / qn, qz / qn, e_kev - e2, path, False, resp, dep, nd,
                st, ns, rs,
            )  # fmt: skip
            e_kev = e2
        else:
            nd, ns = _pair(px, py, pz, dx, dy, dz, e_kev, path, resp, dep, nd, st, ns, rs)
            alive = False
    return nd


@numba.njit(**_JIT_INLINE)
def respond(nd, e0, dep, resp, pix_id, pix, perm, rs):
    """Detector response of one photon's deposits: merge per pixel, blur, threshold.

    ``pix`` rows: true energy, energy x depth, first path length, measured energy, measured
    depth. Returns (kept pixels, full-energy flag, true deposited energy); ``perm[:kept]`` then
    lists the kept pixel slots in the (random) output order.
    """
    n_px = 0
    total = 0.0
    for k in range(nd):
        pid = int(dep[D_PIX, k])
        slot = -1
        for j in range(n_px):
            if pix_id[j] == pid:
                slot = j
                break
        if slot < 0:
            slot = n_px
            n_px += 1
            pix_id[slot] = pid
            pix[0, slot] = 0.0
            pix[1, slot] = 0.0
            pix[2, slot] = dep[D_PATH, k]
        pix[0, slot] += dep[D_E, k]
        pix[1, slot] += dep[D_E, k] * dep[D_Z, k]
        pix[2, slot] = min(pix[2, slot], dep[D_PATH, k])
        total += dep[D_E, k]
    hz = resp[R_HZ]
    kept = 0
    for j in range(n_px):
        e = pix[0, j]
        var = resp[R_A2] + resp[R_B] * e + resp[R_C2] * e * e
        g_e, g_z = normal_pair(rs)
        em = e + math.sqrt(var) / 2.3548200450309493 * g_e
        zm = pix[1, j] / e + resp[R_SIGMA_Z] * g_z
        pix[3, j] = em
        pix[4, j] = min(max(zm, -hz), hz)
        if em >= resp[R_THRESHOLD]:
            perm[kept] = j
            kept += 1
    # a real camera cannot time-order the pixels of an event: list them in a random order
    for j in range(kept - 1, 0, -1):
        r = int(uniform(rs) * (j + 1))
        perm[j], perm[r] = perm[r], perm[j]
    full = kept == n_px and abs(total - e0) < 1e-6 * max(e0, 1.0)
    return kept, full, total


def new_outputs(n_events: int, n_hits: int):
    """Preallocated packed outputs for a kernel call: (hit_i, hit_f, ev_i, ev_f, ev_order)."""
    return (
        np.empty(n_hits, np.int64),
        np.empty((n_hits, 4)),
        np.empty((n_events, 6), np.int64),
        np.empty((n_events, 10)),
        np.empty((n_events, MAX_ORDER), np.int16),
    )


@numba.njit(**_JIT_INLINE)
def _make_photon(mode, p, geom, line_e, line_cdf, energies, ax, ay, az, rs):
    """A photon on its way to the crystal: (origin, direction, energy) for the source mode."""
    if mode == MODE_POINT:
        r = uniform(rs)
        li = 0
        n_lines = line_e.shape[0]
        while li < n_lines - 1 and r >= line_cdf[li]:
            li += 1
        ct = 1.0 - uniform(rs) * (1.0 - geom[3])
        dx, dy, dz = _rotate(ax, ay, az, ct, 2.0 * math.pi * uniform(rs))
        return geom[0], geom[1], geom[2], dx, dy, dz, line_e[li]
    if mode == MODE_ISOTROPIC:
        qx, qy, qz = _isotropic(rs)
        ct = math.sqrt(uniform(rs))  # cosine law: an isotropic field crossing a sphere
        dx, dy, dz = _rotate(-qx, -qy, -qz, ct, 2.0 * math.pi * uniform(rs))
        return geom[0] * qx, geom[0] * qy, geom[0] * qz, dx, dy, dz, energies[p]
    return geom[0], geom[1], geom[2], geom[3], geom[4], geom[5], energies[p]


@numba.njit(**_JIT_INLINE)
def _write_event(out, n_ev, n_hit, kept, perm, pix, pix_id, resp):
    """The event's hits (pixel centres, measured depth and energy) and its truth order."""
    hit_i, hit_f, _, _, ev_order = out
    pitch = resp[R_PITCH]
    npix = int(resp[R_NPIX])
    centre = 0.5 * (npix - 1)
    for m in range(kept):
        j = perm[m]
        h = n_hit + m
        hit_i[h] = n_ev
        hit_f[h, HF_X] = (pix_id[j] // npix - centre) * pitch
        hit_f[h, HF_Y] = (pix_id[j] % npix - centre) * pitch
        hit_f[h, HF_Z] = pix[4, j]
        hit_f[h, HF_E] = pix[3, j]
    # truth order: output positions sorted by each pixel's first-deposit path length
    # (selection sort on <= 16 items; ties are impossible for distinct pixels)
    n_ord = min(kept, MAX_ORDER)
    last = -1.0
    for k in range(MAX_ORDER):
        if k >= n_ord:
            ev_order[n_ev, k] = -1
            continue
        best = -1
        best_path = 1e300
        for m in range(kept):
            pm = pix[2, perm[m]]
            if last < pm < best_path:
                best_path = pm
                best = m
        ev_order[n_ev, k] = best
        last = best_path


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)
def _run(
    mode, n_photons, seed, geom, line_e, line_cdf, energies,
    table, ln_e0, inv_dln, fl_frac, fl, etab, ep, resp, out,
):  # fmt: skip
    """The shared loop: make a photon (by ``mode``), transport it, respond, append the event.

    Stops early when the output buffers are nearly full. Returns (photons done, events written,
    hits written, photons that entered the crystal, photons that interacted in it).
    """
    hit_i, _, ev_i, ev_f, _ = out
    rs = seed_state(seed)
    dep = np.empty((N_DEP_ROWS, MAX_DEPOSITS))
    st = np.empty((MAX_STACK, N_STACK_COLS))
    pix = np.empty((5, MAX_DEPOSITS))
    pix_id = np.empty(MAX_DEPOSITS, np.int64)
    perm = np.empty(MAX_DEPOSITS, np.int64)
    info = np.zeros(N_INFO)
    hx, hy, hz = resp[R_HX], resp[R_HY], resp[R_HZ]
    ax, ay, az = 0.0, 0.0, 1.0
    if mode == MODE_POINT:
        dist = math.sqrt(geom[0] ** 2 + geom[1] ** 2 + geom[2] ** 2)
        if dist > 0.0:
            ax, ay, az = -geom[0] / dist, -geom[1] / dist, -geom[2] / dist
    n_ev = 0
    n_hit = 0
    n_entered = 0
    n_interacted = 0
    done = 0
    for p in range(n_photons):
        if n_ev >= ev_i.shape[0] or n_hit + MAX_PIXELS_PER_EVENT > hit_i.shape[0]:
            break
        done += 1
        ox, oy, oz, dx, dy, dz, e0 = _make_photon(
            mode, p, geom, line_e, line_cdf, energies, ax, ay, az, rs
        )
        t = _entry_distance(ox, oy, oz, dx, dy, dz, hx, hy, hz)
        if t < 0.0:
            continue
        n_entered += 1
        nd = transport_photon(
            ox + t * dx, oy + t * dy, oz + t * dz, dx, dy, dz, e0,
            table, ln_e0, inv_dln, fl_frac, fl, etab, ep, resp, dep, st, info, rs,
        )  # fmt: skip
        n_interacted += int(info[I_INTERACTED])
        if nd == 0:
            continue
        kept, full, total = respond(nd, e0, dep, resp, pix_id, pix, perm, rs)
        if kept == 0:
            continue
        _write_event(out, n_ev, n_hit, kept, perm, pix, pix_id, resp)
        ev_i[n_ev, EI_PHOTON] = p
        ev_i[n_ev, EI_NINTER] = int(info[I_NINTER])
        ev_i[n_ev, EI_NHITS] = kept
        ev_i[n_ev, EI_FULL] = 1 if full else 0
        ev_i[n_ev, EI_NFLUOR] = int(info[I_NFLUOR])
        ev_i[n_ev, EI_NESC] = int(info[I_NESC])
        ev_f[n_ev, EF_E0] = e0
        ev_f[n_ev, EF_DX] = -dx
        ev_f[n_ev, EF_DY] = -dy
        ev_f[n_ev, EF_DZ] = -dz
        ev_f[n_ev, EF_DEP] = total
        ev_f[n_ev, EF_FX] = info[I_FX]
        ev_f[n_ev, EF_FY] = info[I_FY]
        ev_f[n_ev, EF_FZ] = info[I_FZ]
        ev_f[n_ev, EF_ESC] = info[I_ESC_E]
        ev_f[n_ev, EF_ESC_CHARGED] = info[I_ESC_CHARGED]
        n_hit += kept
        n_ev += 1
    return done, n_ev, n_hit, n_entered, n_interacted


_NO_LINES = np.zeros(1)
_NO_ENERGIES = np.zeros(0)


def run_point_source(n_photons, seed, src, cos_alpha, line_e, line_cdf, *tables_and_out):
    """Emit ``n_photons`` from the point ``src`` (camera frame, m) uniformly into the cone of
    half-angle acos(cos_alpha) around the direction to the crystal centre, and transport them.

    ``tables_and_out`` = (table, ln_e0, inv_dln, fl_frac, fl, etab, eparam, resp, out): the
    crystal tables (``camera.CrystalTables.args()``), the response/option vector and ``out``
    from :func:`new_outputs`. Returns (photons done, events, hits, photons entered, interacted).
    """
    *tables, out = tables_and_out
    geom = np.array([src[0], src[1], src[2], cos_alpha], dtype=np.float64)
    return _run(
        MODE_POINT, int(n_photons), seed, geom, np.ascontiguousarray(line_e, np.float64),
        np.ascontiguousarray(line_cdf, np.float64), _NO_ENERGIES, *tables, out,
    )  # fmt: skip


def run_isotropic(energies, seed, radius, *tables_and_out):
    """Photons of the given energies crossing the sphere of ``radius`` (centred on the crystal)
    inwards, uniformly in position and cosine-law in direction: an isotropic radiation field."""
    *tables, out = tables_and_out
    e = np.ascontiguousarray(energies, np.float64)
    geom = np.array([radius], dtype=np.float64)
    return _run(MODE_ISOTROPIC, e.size, seed, geom, _NO_LINES, _NO_LINES, e, *tables, out)


def run_beam(energies, seed, origin, direction, *tables_and_out):
    """A pencil beam: every photon starts at ``origin`` along unit ``direction`` (camera frame).
    Used by tests (narrow-beam attenuation) and calibration."""
    *tables, out = tables_and_out
    e = np.ascontiguousarray(energies, np.float64)
    geom = np.array([*origin, *direction], dtype=np.float64)
    return _run(MODE_BEAM, e.size, seed, geom, _NO_LINES, _NO_LINES, e, *tables, out)


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)
def sample_kn_many(e_kev, n, seed):
    """``n`` cos(theta) samples from the kernel's own Klein-Nishina sampler (for tests)."""
    rs = seed_state(seed)
    out = np.empty(n)
    for i in range(n):
        out[i] = _sample_kn(e_kev, rs)
    return out


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)
def sample_sauter_many(t_kev, n, seed):
    """``n`` photoelectron cos(theta) samples from the kernel's Sauter sampler (for tests)."""
    rs = seed_state(seed)
    out = np.empty(n)
    for i in range(n):
        out[i] = sample_sauter_cos(t_kev, rs)
    return out


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)
def sample_rayleigh_many(e_kev, x0, n, seed):
    """``n`` cos(theta) samples from the kernel's Rayleigh sampler (for tests)."""
    rs = seed_state(seed)
    out = np.empty(n)
    for i in range(n):
        out[i] = _sample_rayleigh_cos(e_kev, x0, rs)
    return out
