"""numba condensed-history transport of electrons and positrons in the crystal.

A track (class-I condensed history, data from :mod:`gamma_loc.physics.electrons`) is a series of
steps of length s = f R(T) (R the ESTAR CSDA range, f the step fraction):

- mean energy loss from the range table, T_end = T(R - s) (exact in the CSDA for any step);
- straggling: the loss is drawn from a Gamma law with that mean and Bohr's variance;
- bremsstrahlung (optional): photons above k_c are emitted discretely, with the radiative
  stopping power spread as k dsigma/dk = const (Kramers) over [0, T]; the part below k_c and
  the rest of the loss are continuous, so the mean loss stays ESTAR's total stopping power;
- angular deflection by the random-hinge method (PENELOPE): move a uniform fraction of the step,
  deflect, move the rest. The deflection has the Goudsmit-Saunderson mean cosine
  exp(-int ds/lambda_1) (screened-Rutherford transport cross section) and a von Mises-Fisher
  shape, the diffusion-limit law on the sphere;
- the step's energy is deposited at the hinge; a track that crosses a face leaves the crystal
  with its remaining energy (deposit in proportion to the path inside);
- the track ends below the cut-off energy (default 50 keV, residual range 15 um; never below
  ESTAR's lowest energy, 10 keV), or earlier when its residual range is below the rejection
  range and cannot reach a face or a pixel boundary (range rejection: the rest is deposited
  where it is, in the right pixel);
- a positron that stops annihilates at rest into two back-to-back 511 keV photons.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from gamma_loc.physics.compton import MC2_KEV
from gamma_loc.physics.electrons import (
    E_LAMBDA,
    E_LAMBDA_OF_R,
    E_RANGE,
    E_SRAD,
    E_STRAG,
    E_T_OF_R,
    P_INV_DLNR,
    P_INV_DLNT,
    P_LN_R0,
    P_LN_T0,
    P_R_MIN,
    P_T_MIN,
)
from gamma_loc.sim.rng import normal_pair, seed_state, uniform

# response/option vector slots shared with transport.py (see camera.DetectorResponse.as_array)
R_HX, R_HY, R_HZ, R_PITCH, R_NPIX, R_SIGMA_Z, R_A2, R_B, R_C2, R_THRESHOLD, R_X0 = range(11)
R_ELECTRONS, R_BREMS, R_STEP_FRAC, R_RANGE_REJECT, R_BREMS_CUT, R_E_CUT = range(11, 17)
N_RESPONSE = 17
# per-photon bookkeeping (``info``): photon interactions, fluorescence x-rays absorbed,
# electrons/positrons escaped, energy escaped (keV, all particles), primary interacted, first
# interaction (flag, position), energy carried out by electrons/positrons, last track's length
I_NINTER, I_NFLUOR, I_NESC, I_ESC_E, I_INTERACTED, I_HAS_FIRST, I_FX, I_FY, I_FZ = range(9)
I_ESC_CHARGED, I_TRACK = 9, 10
N_INFO = 11
# photon stack columns; kinds
S_X, S_Y, S_Z, S_DX, S_DY, S_DZ, S_E, S_PATH, S_KIND = range(9)
N_STACK_COLS = 9
KIND_GAMMA, KIND_FLUOR, KIND_ELECTRON, KIND_POSITRON = 0, 1, 2, 3  # stack entries
# deposit rows: position, energy, path length (time order), pixel id
D_X, D_Y, D_Z, D_E, D_PATH, D_PIX = range(6)
N_DEP_ROWS = 6
MAX_DEPOSITS = 256
MAX_STACK = 32
MIN_STEP_M = 2e-7

_FAST = {"contract", "arcp", "reassoc", "afn"}
_JIT = {"cache": True, "inline": "always", "error_model": "numpy", "fastmath": _FAST}


@numba.njit(**_JIT)
def exit_distance(px, py, pz, dx, dy, dz, hx, hy, hz):
    """Distance along (dx, dy, dz) from an inside point to the box surface."""
    t = 1e300
    if dx > 0.0:
        t = min(t, (hx - px) / dx)
    elif dx < 0.0:
        t = min(t, (-hx - px) / dx)
    if dy > 0.0:
        t = min(t, (hy - py) / dy)
    elif dy < 0.0:
        t = min(t, (-hy - py) / dy)
    if dz > 0.0:
        t = min(t, (hz - pz) / dz)
    elif dz < 0.0:
        t = min(t, (-hz - pz) / dz)
    return max(t, 0.0)


@numba.njit(**_JIT)
def rotate(dx, dy, dz, cos_t, phi):
    """Direction after turning (dx, dy, dz) by polar angle acos(cos_t) and azimuth phi."""
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    cp = math.cos(phi)
    sp = math.sin(phi)
    if abs(dz) > 0.99999999:
        s = 1.0 if dz > 0.0 else -1.0
        return sin_t * cp, sin_t * sp, s * cos_t
    t = math.sqrt(1.0 - dz * dz)
    nx = dx * cos_t + sin_t * (dx * dz * cp - dy * sp) / t
    ny = dy * cos_t + sin_t * (dy * dz * cp + dx * sp) / t
    nz = dz * cos_t - sin_t * cp * t
    n = math.sqrt(nx * nx + ny * ny + nz * nz)
    return nx / n, ny / n, nz / n


@numba.njit(**_JIT)
def rotate_random(dx, dy, dz, cos_t, rs):
    """Turn (dx, dy, dz) by polar angle acos(cos_t) and a uniform azimuth (drawn from the unit
    disc: no trigonometry)."""
    while True:
        a = 2.0 * uniform(rs) - 1.0
        b = 2.0 * uniform(rs) - 1.0
        q = a * a + b * b
        if 0.0 < q <= 1.0:
            break
    q = 1.0 / math.sqrt(q)
    cp = a * q
    sp = b * q
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    if abs(dz) > 0.99999999:
        s = 1.0 if dz > 0.0 else -1.0
        return sin_t * cp, sin_t * sp, s * cos_t
    t = math.sqrt(1.0 - dz * dz)
    nx = dx * cos_t + sin_t * (dx * dz * cp - dy * sp) / t
    ny = dy * cos_t + sin_t * (dy * dz * cp + dx * sp) / t
    nz = dz * cos_t - sin_t * cp * t
    n = math.sqrt(nx * nx + ny * ny + nz * nz)
    return nx / n, ny / n, nz / n


@numba.njit(**_JIT)
def isotropic(rs):
    c = 2.0 * uniform(rs) - 1.0
    s = math.sqrt(max(0.0, 1.0 - c * c))
    phi = 2.0 * math.pi * uniform(rs)
    return s * math.cos(phi), s * math.sin(phi), c


@numba.njit(**_JIT)
def pixel_of(x, y, resp):
    pitch = resp[R_PITCH]
    npix = int(resp[R_NPIX])
    half_span = 0.5 * pitch * npix
    # the crystal edge beyond the outer pixels is collected by the outer pixels
    ix = min(max(int((x + half_span) / pitch), 0), npix - 1)
    iy = min(max(int((y + half_span) / pitch), 0), npix - 1)
    return ix * npix + iy


@numba.njit(**_JIT)
def deposit(dep, nd, x, y, z, e, path, resp):
    """Append a deposit; one in the same pixel as the last is merged into it (energy sum,
    energy-weighted depth, earliest path: exactly what the pixel response keeps)."""
    if e <= 0.0:
        return nd
    pid = pixel_of(x, y, resp)
    if nd > 0 and (dep[D_PIX, nd - 1] == pid or nd >= dep.shape[1]):
        k = nd - 1
        if dep[D_PIX, k] == pid:
            w = dep[D_E, k] + e
            dep[D_Z, k] = (dep[D_Z, k] * dep[D_E, k] + z * e) / w
        dep[D_E, k] += e  # (a full buffer adds to the last deposit: never seen)
        return nd
    dep[D_X, nd] = x
    dep[D_Y, nd] = y
    dep[D_Z, nd] = z
    dep[D_E, nd] = e
    dep[D_PATH, nd] = path
    dep[D_PIX, nd] = pid
    return nd + 1


@numba.njit(**_JIT)
def push_photon(st, ns, x, y, z, dx, dy, dz, e, path, kind):
    """Put a secondary photon on the stack; returns the new size (-1 if the stack is full)."""
    if ns >= st.shape[0]:
        return -1
    st[ns, S_X], st[ns, S_Y], st[ns, S_Z] = x, y, z
    st[ns, S_DX], st[ns, S_DY], st[ns, S_DZ] = dx, dy, dz
    st[ns, S_E], st[ns, S_PATH], st[ns, S_KIND] = e, path, kind
    return ns + 1


@numba.njit(**_JIT)
def sample_gamma(mean, var, rs):
    """Gamma deviate with the given mean and variance (Marsaglia-Tsang, shape < 1 boosted; from
    shape 4 on its normal-cube proposal alone, Wilson-Hilferty: skewness right within 2 %)."""
    if var <= 0.0 or mean <= 0.0:
        return max(mean, 0.0)
    k = mean * mean / var
    if k >= 4.0:
        # Wilson-Hilferty: the Marsaglia-Tsang proposal without its (rarely failing) rejection
        d = k - 1.0 / 3.0
        x, _ = normal_pair(rs)
        v = 1.0 + x / math.sqrt(9.0 * d)
        return max(d * v * v * v, 0.0) * var / mean
    boost = 1.0
    if k < 1.0:
        boost = uniform(rs) ** (1.0 / k)
        k += 1.0
    d = k - 1.0 / 3.0
    c = 1.0 / math.sqrt(9.0 * d)
    while True:
        x, _ = normal_pair(rs)
        v = 1.0 + c * x
        if v <= 0.0:
            continue
        v = v * v * v
        u = uniform(rs)
        if u < 1.0 - 0.0331 * x * x * x * x or math.log(u) < 0.5 * x * x + d * (
            1.0 - v + math.log(v)
        ):
            return d * v * boost * var / mean


@numba.njit(**_JIT)
def sample_vmf_cos(mean_cos, rs):
    """cos(theta) from a von Mises-Fisher law on the sphere with the given mean cosine."""
    if mean_cos <= 1e-3:
        return 2.0 * uniform(rs) - 1.0
    if mean_cos > 0.999999:
        mean_cos = 0.999999
    # inverse Langevin function, Banerjee et al. (J. Mach. Learn. Res. 6, 2005), 1-2 %
    kappa = mean_cos * (3.0 - mean_cos * mean_cos) / (1.0 - mean_cos * mean_cos)
    u = uniform(rs)
    c = 1.0 + math.log(u + (1.0 - u) * math.exp(-2.0 * kappa)) / kappa
    return min(max(c, -1.0), 1.0)


@numba.njit(**_JIT)
def sample_sauter_cos(t_kev, rs):
    """Photoelectron cos(theta) from the Sauter K-shell law (PENELOPE's sampling algorithm):
    p(nu) ~ (2 - nu) [1/(A + nu) + beta gamma (gamma - 1)(gamma - 2)/2] nu / (A + nu)^3,
    nu = 1 - cos(theta), A = 1/beta - 1."""
    gam = 1.0 + t_kev / MC2_KEV
    beta = math.sqrt(t_kev * (t_kev + 2.0 * MC2_KEV)) / (t_kev + MC2_KEV)
    a = 1.0 / beta - 1.0
    if a < 1e-9:
        return 1.0
    a2 = a + 2.0
    b = 0.5 * beta * gam * (gam - 1.0) * (gam - 2.0)
    g0 = 2.0 * (1.0 / a + b)
    while True:
        r = uniform(rs)
        nu = 2.0 * a / (a2 * a2 - 4.0 * r) * (2.0 * r + a2 * math.sqrt(r))
        g = (2.0 - nu) * (1.0 / (a + nu) + b)
        if uniform(rs) * g0 <= g:
            return 1.0 - nu


@numba.njit(**_JIT)
def sample_tsai_angle(total_kev, rs):
    """Polar angle (rad) of a pair lepton or bremsstrahlung photon: Geant4's modified Tsai
    approximation, theta = u m c^2 / E with u from a two-exponential mixture."""
    a = 0.625 if uniform(rs) < 0.25 else 1.875
    u = -math.log(max(uniform(rs) * uniform(rs), 1e-300)) / a
    return min(u * MC2_KEV / total_kev, math.pi)


@numba.njit(**_JIT)
def _grid(value_ln, ln0, inv_d, n):
    f = (value_ln - ln0) * inv_d
    if f < 0.0:
        f = 0.0
    i = int(f)
    if i > n - 2:
        i = n - 2
    return i, f - i


@numba.njit(**_JIT)
def _row(tab, row, i, u):
    return tab[row, i] + u * (tab[row, i + 1] - tab[row, i])


@numba.njit(**_JIT)
def _pixel_boundary_distance(px, py, resp):
    """Shortest distance to a pixel boundary in x or y."""
    pitch = resp[R_PITCH]
    half_span = 0.5 * pitch * resp[R_NPIX]
    fx = (px + half_span) / pitch
    fx -= math.floor(fx)
    fy = (py + half_span) / pitch
    fy -= math.floor(fy)
    return pitch * min(fx, 1.0 - fx, fy, 1.0 - fy)


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)  # rare: a call
def _bremsstrahlung_photon(px, py, pz, dx, dy, dz, t, k_cut, path, st, ns, rs):
    """A bremsstrahlung photon above k_cut (spectrum ~ 1/k) on the stack: (k, stack size)."""
    k = k_cut * (t / k_cut) ** uniform(rs)
    theta = sample_tsai_angle(t + MC2_KEV, rs)
    ux, uy, uz = rotate(dx, dy, dz, math.cos(theta), 2.0 * math.pi * uniform(rs))
    ns2 = push_photon(st, ns, px, py, pz, ux, uy, uz, k, path, KIND_GAMMA)
    if ns2 < 0:
        return 0.0, ns  # stack full: the energy stays with the electron
    return k, ns2


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)  # rare: a call
def _escape(px, py, pz, dx, dy, dz, t_out, e_in, h, path, positron, dep, nd, resp, info):
    """The track leaves the crystal: ``e_in`` deposited ``h`` along (dx, dy, dz), the rest
    (``t_out`` - e_in, plus 2 m c^2 for a positron: its annihilation) escapes."""
    nd = deposit(dep, nd, px + h * dx, py + h * dy, pz + h * dz, e_in, path + h, resp)
    out = t_out - e_in + (2.0 * MC2_KEV if positron else 0.0)
    info[I_NESC] += 1.0
    info[I_ESC_E] += out
    info[I_ESC_CHARGED] += out
    return nd


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)  # once per positron: a call
def _annihilate(px, py, pz, path, st, ns, dep, nd, resp, rs):
    """A positron at rest: two back-to-back 511 keV photons (deposited here if no room)."""
    ux, uy, uz = isotropic(rs)
    if ns + 2 > st.shape[0]:
        return deposit(dep, nd, px, py, pz, 2.0 * MC2_KEV, path, resp), ns
    ns = push_photon(st, ns, px, py, pz, ux, uy, uz, MC2_KEV, path, KIND_GAMMA)
    ns = push_photon(st, ns, px, py, pz, -ux, -uy, -uz, MC2_KEV, path, KIND_GAMMA)
    return nd, ns


@numba.njit(**_JIT)
def _step_loss(t, ln_t, i, u, etab, ep, resp, n_t):
    """(step length, mean continuous loss, Bohr variance, expected brems photons, transport
    mean free paths crossed) of the next step of an electron at T (grid position i, u)."""
    r = _row(etab, E_RANGE, i, u)
    s = max(resp[R_STEP_FRAC] * r, MIN_STEP_M)
    r_end = r - s
    lam = _row(etab, E_LAMBDA, i, u)
    if r_end <= ep[P_R_MIN]:
        return r, t, 0.0, 0.0, lam  # the last step: the residual range
    j, v = _grid(math.log(r_end), ep[P_LN_R0], ep[P_INV_DLNR], n_t)
    de = t - _row(etab, E_T_OF_R, j, v)
    n_brems = 0.0
    k_cut = resp[R_BREMS_CUT]
    if resp[R_BREMS] > 0.0 and t > k_cut:
        s_rad = _row(etab, E_SRAD, i, u)
        de -= s * s_rad * (1.0 - k_cut / t)
        n_brems = s * s_rad / t * (ln_t - math.log(k_cut))
    var = s * _row(etab, E_STRAG, i, u)
    return s, max(de, 0.0), var, n_brems, lam - _row(etab, E_LAMBDA_OF_R, j, v)


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)  # a call: keeps compile time down
def track_electron(
    px, py, pz, dx, dy, dz, t, path, positron, etab, ep, resp, dep, nd, st, ns, info, rs
):  # fmt: skip
    """Follow one electron (positron if ``positron``) of kinetic energy ``t`` keV from inside
    the crystal; deposits go to ``dep``, secondary photons to ``st``, escapes to ``info``.
    Returns (deposits, stack size)."""
    hx, hy, hz = resp[R_HX], resp[R_HY], resp[R_HZ]
    n_t = etab.shape[1]
    t_cut = max(resp[R_E_CUT], ep[P_T_MIN])
    path0 = path
    while True:
        stop = t <= t_cut
        if not stop:
            ln_t = math.log(t)
            i, u = _grid(ln_t, ep[P_LN_T0], ep[P_INV_DLNT], n_t)
            r = _row(etab, E_RANGE, i, u)
            d_face = min(hx - abs(px), hy - abs(py), hz - abs(pz))
            stop = r < resp[R_RANGE_REJECT] and r < d_face
            stop = stop and r < _pixel_boundary_distance(px, py, resp)
        if stop:  # cut-off or range rejection: the rest is deposited here
            nd = deposit(dep, nd, px, py, pz, t, path, resp)
            break
        s, de_mean, var, n_brems, n_mfp = _step_loss(t, ln_t, i, u, etab, ep, resp, n_t)
        de = t if de_mean >= t else min(sample_gamma(de_mean, var, rs), t)
        # random hinge: first leg (a face can only be crossed in a step longer than d_face)
        leg = uniform(rs) * s
        near = s >= d_face
        t_exit = exit_distance(px, py, pz, dx, dy, dz, hx, hy, hz) if near else 1e300
        if t_exit < leg:
            nd = _escape(px, py, pz, dx, dy, dz, t, de * t_exit / s, 0.5 * t_exit, path,
                         positron, dep, nd, resp, info)  # fmt: skip
            info[I_TRACK] = path + t_exit - path0
            return nd, ns
        px += leg * dx
        py += leg * dy
        pz += leg * dz
        path += leg
        k = 0.0
        if n_brems > 0.0 and t - de > resp[R_BREMS_CUT] and uniform(rs) < n_brems:
            k, ns = _bremsstrahlung_photon(
                px, py, pz, dx, dy, dz, t - de, resp[R_BREMS_CUT], path, st, ns, rs
            )
        # deflection at the hinge, then the second leg
        dx, dy, dz = rotate_random(dx, dy, dz, sample_vmf_cos(math.exp(-n_mfp), rs), rs)
        leg2 = s - leg
        t_exit = exit_distance(px, py, pz, dx, dy, dz, hx, hy, hz) if near else 1e300
        if t_exit < leg2:
            nd = _escape(px, py, pz, dx, dy, dz, t - k, de * (leg + t_exit) / s, 0.0, path,
                         positron, dep, nd, resp, info)  # fmt: skip
            info[I_TRACK] = path + t_exit - path0
            return nd, ns
        nd = deposit(dep, nd, px, py, pz, de, path, resp)
        px += leg2 * dx
        py += leg2 * dy
        pz += leg2 * dz
        path += leg2
        t -= de + k
    info[I_TRACK] = path - path0
    if positron:
        nd, ns = _annihilate(px, py, pz, path, st, ns, dep, nd, resp, rs)
    return nd, ns


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)
def track_many(t_kev, n, seed, etab, ep, resp, z0=0.0, dir_z=1.0):
    """``n`` electrons of ``t_kev`` started at (0, 0, z0) along (0, 0, dir_z) (for tests): per
    track (path length m, energy deposited keV, energy escaped keV, photons emitted)."""
    rs = seed_state(seed)
    out = np.empty((n, 4))
    dep = np.empty((N_DEP_ROWS, MAX_DEPOSITS))
    st = np.empty((MAX_STACK, N_STACK_COLS))
    info = np.zeros(N_INFO)
    for k in range(n):
        info[:] = 0.0
        nd, ns = track_electron(
            0.0, 0.0, z0, 0.0, 0.0, dir_z, t_kev, 0.0, False, etab, ep, resp, dep, 0, st, 0,
            info, rs,
        )  # fmt: skip
        out[k, 0] = info[I_TRACK]
        out[k, 1] = dep[D_E, :nd].sum()
        out[k, 2] = info[I_ESC_E]
        out[k, 3] = ns
    return out
