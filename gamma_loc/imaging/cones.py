"""Sequencing and Compton cones.

Sequencing (one timestamp per event, so the order of the interactions is unknown): every order of
an event's interactions is scored by its log-likelihood under the physics of the photon's path,

    log L = sum_k [log KN(E_k^-, theta_k^E) + log(mc^2 / (E_k^+)^2)]   (each scatter's energy)
            + sum_k [-mu_tot(E_k^+) d_k - 2 log d_k]                     (reach the next hit)
            + log mu_photo(E_m)                                          (absorbed at the last)
            - chi^2 / 2 over the intermediate scatters (geometric vs kinematic angle),

with E_k^- / E_k^+ the photon energy before / after scatter k, d_k the step to the next hit. The
order with the highest likelihood is imaged; orders violating the Compton edge are impossible. For
two hits only the photo-absorption term and the Klein-Nishina energy density differ between the two
orders, which is why "largest deposit first" is a good rule at high energy and why the likelihood
(which contains it) does at least as well. ``sequencing='largest_first'`` uses that rule for
two-hit events (and the likelihood for longer ones) for comparison.

A cone: apex = first interaction, axis = unit vector from the second to the first interaction
(points back toward the source), cos(theta) from the energies, sigma (radians) from energy and
position resolution plus a floor (Doppler broadening). :func:`cone_from_sequence` is the
reusable low-level builder.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.kinematics import (
    ELECTRON_MASS_KEV,
    compton_cos,
    energy_fwhm_kev,
    klein_nishina,
    sigma_theta_energy,
    sigma_theta_position,
)
from gamma_loc.imaging.neighbours import merge_side_neighbours
from gamma_loc.imaging.selection import REASON_NAMES, EnergyWindow, valid_events
from gamma_loc.listmode import event_slices

CRYSTAL_MATERIAL = "CdZnTe"

FWHM_TO_SIGMA = 1.0 / (2.0 * np.sqrt(2.0 * np.log(2.0)))


@dataclass
class ConeSet:
    """Cones of the imaged events (camera frame), one per event."""

    apex: np.ndarray  # (n, 3) m
    axis: np.ndarray  # (n, 3) unit, from the 2nd to the 1st interaction
    cos_theta: np.ndarray  # (n,)
    sigma: np.ndarray  # (n,) rad
    energy: np.ndarray  # (n,) total deposited energy E0, keV
    time: np.ndarray  # (n,) event time, s
    event: np.ndarray  # (n,) index of the event among the input's events
    hits: np.ndarray  # (n,) interactions in the event
    first_hit: np.ndarray  # (n,) index into the input hits of the chosen first interaction
    second_hit: np.ndarray  # (n,) index of the chosen second interaction

    def __len__(self) -> int:
        return int(self.cos_theta.size)

    @property
    def theta(self) -> np.ndarray:
        return np.arccos(np.clip(self.cos_theta, -1.0, 1.0))

    @classmethod
    def empty(cls) -> ConeSet:
        z3 = np.zeros((0, 3))
        zi = np.zeros(0, dtype=np.int64)
        return cls(z3, z3, np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), zi, zi, zi, zi)

    def subset(self, keep: np.ndarray) -> ConeSet:
        return ConeSet(*(getattr(self, f)[keep] for f in self.__dataclass_fields__))

    @staticmethod
    def concatenate(parts: list[ConeSet]) -> ConeSet:
        parts = [p for p in parts if len(p)]
        if not parts:
            return ConeSet.empty()
        return ConeSet(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in ConeSet.__dataclass_fields__)
        )


@dataclass
class Selection:
    """What happened to the events of a batch for one energy window."""

    events: int = 0  # all events offered
    in_window: int = 0  # valid events whose energy is in the window (all multiplicities)
    singles: int = 0  # single-interaction events in the window (counted, not imaged)
    dropped: dict[str, int] = field(default_factory=dict)  # reason -> events

    def drop(self, reason: str, n: int) -> None:
        if n:
            self.dropped[reason] = self.dropped.get(reason, 0) + int(n)

    @property
    def garbage(self) -> int:
        return sum(self.dropped.get(r, 0) for r in REASON_NAMES.values())


@lru_cache(maxsize=1)
def _attenuation_table() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ln E, ln mu_total, ln mu_photo) of the crystal on the materials module's energy grid."""
    from gamma_loc.physics.materials import PROCESSES, energy_grid, process_table

    table = process_table(CRYSTAL_MATERIAL)  # (processes, grid) 1/m
    total = table.sum(axis=0)
    photo = table[PROCESSES.index("photo")]
    return np.log(energy_grid()), np.log(total), np.log(np.maximum(photo, 1e-300))


def _attenuation_per_m(energy_kev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mu_total, mu_photo) of the crystal (CdZnTe) in 1/m, log-log interpolated."""
    ln_e, ln_tot, ln_photo = _attenuation_table()
    x = np.log(np.clip(np.asarray(energy_kev, dtype=float), 1.0, 1e4))
    return np.exp(np.interp(x, ln_e, ln_tot)), np.exp(np.interp(x, ln_e, ln_photo))


def _hit_variance_kev2(energy: np.ndarray, config: ImagingConfig) -> np.ndarray:
    fwhm = energy_fwhm_kev(energy, config.fwhm_a_kev, config.fwhm_b_kev, config.fwhm_c)
    return (fwhm * FWHM_TO_SIGMA) ** 2


def _position_variance(config: ImagingConfig) -> np.ndarray:
    lateral = config.pixel_pitch_m**2 / 12.0  # positions are pixel centres: uniform in a pixel
    return np.array([lateral, lateral, config.depth_sigma_m**2])


def sequence_log_likelihood(
    pos: np.ndarray, energy: np.ndarray, config: ImagingConfig
) -> np.ndarray:
    """Log-likelihood of each event's hits taken in the given order (see module doc).

    ``pos`` (n, m, 3) metres and ``energy`` (n, m) keV, interactions in the order to score.
    Returns (n,), -inf where the order is kinematically impossible (Compton edge).
    """
    m = energy.shape[1]
    e0 = energy.sum(axis=1)
    var = _hit_variance_kev2(energy, config)
    pos_var_mean = _position_variance(config).mean()
    # energy before and after each of the m-1 scatters
    e_after = e0[:, None] - np.cumsum(energy, axis=1)[:, : m - 1]
    e_before = e_after + energy[:, : m - 1]
    cos_e = compton_cos(energy[:, : m - 1], e_before)
    possible = np.all((cos_e >= -1.0) & (cos_e <= 1.0) & (e_after > 0), axis=1)
    steps = pos[:, 1:, :] - pos[:, :-1, :]  # (n, m-1, 3)
    d = np.maximum(np.linalg.norm(steps, axis=2), 1e-5)
    mu_tot, _ = _attenuation_per_m(e_after)
    _, mu_photo_last = _attenuation_per_m(energy[:, -1])
    with np.errstate(divide="ignore", invalid="ignore"):
        ll = np.log(klein_nishina(e_before, cos_e)).sum(axis=1)
        ll += np.log(ELECTRON_MASS_KEV / e_after**2).sum(axis=1)
        ll += (-mu_tot * d - 2.0 * np.log(d)).sum(axis=1)
        ll += np.log(mu_photo_last)
        if m >= 3:
            u = steps / d[..., None]
            cos_g = np.einsum("nki,nki->nk", u[:, :-1], u[:, 1:])  # angle at hits 2..m-1
            ce = cos_e[:, 1:]
            e_in = e_before[:, 1:]
            e_out = e_after[:, 1:]
            var_rest = np.cumsum(var[:, ::-1], axis=1)[:, ::-1][:, 2:]  # sum of var after k
            d_in = ELECTRON_MASS_KEV / e_in**2
            d_out = ELECTRON_MASS_KEV / e_out**2 - d_in
            var_cos_e = d_in**2 * var[:, 1 : m - 1] + d_out**2 * var_rest
            sin2 = np.maximum(1.0 - cos_g**2, 0.0)
            inv_d2 = 1.0 / d[:, :-1] ** 2 + 1.0 / d[:, 1:] ** 2 + 1.0 / (d[:, :-1] * d[:, 1:])
            var_cos_g = sin2 * pos_var_mean * 2.0 * inv_d2 + 1e-4
            tot = var_cos_e + var_cos_g
            ll += (-0.5 * (ce - cos_g) ** 2 / tot - 0.5 * np.log(tot)).sum(axis=1)
    ll = np.where(possible & np.isfinite(ll), ll, -np.inf)
    return ll


def cone_from_sequence(
    pos: np.ndarray, energy: np.ndarray, config: ImagingConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cones of events whose interactions are already in order.

    ``pos`` (n, m, 3) metres, ``energy`` (n, m) keV. Returns (apex (n, 3), axis (n, 3),
    cos_theta (n,), sigma (n,) rad, lever_arm (n,) m). cos_theta may be outside [-1, 1] for
    impossible orders; the caller filters.
    """
    e0 = energy.sum(axis=1)
    e1 = energy[:, 0]
    apex = pos[:, 0, :]
    lever = pos[:, 0, :] - pos[:, 1, :]
    arm = np.linalg.norm(lever, axis=1)
    axis = lever / np.maximum(arm, 1e-12)[:, None]
    cos_t = compton_cos(e1, e0)
    var = _hit_variance_kev2(energy, config)
    sig_e = sigma_theta_energy(e1, e0 - e1, var[:, 0], var[:, 1:].sum(axis=1))
    sig_p = sigma_theta_position(axis, np.maximum(arm, 1e-6), _position_variance(config))
    sig_d = np.deg2rad(config.doppler_sigma_deg)
    sigma = np.sqrt(sig_e**2 + sig_p**2 + sig_d**2)
    return apex, axis, cos_t, sigma, arm


_PERMS: dict[int, np.ndarray] = {}


def _permutations(m: int) -> np.ndarray:
    if m not in _PERMS:
        _PERMS[m] = np.array(list(itertools.permutations(range(m))), dtype=np.int64)
    return _PERMS[m]


def _sequence_group(
    pos: np.ndarray, energy: np.ndarray, config: ImagingConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Best order per event of a group with equal multiplicity. Returns (order (n, m), ok)."""
    n, m = energy.shape
    perms = _permutations(m)
    scores = np.empty((n, len(perms)))
    for k, p in enumerate(perms):
        scores[:, k] = sequence_log_likelihood(pos[:, p, :], energy[:, p], config)
    if m == 2 and config.sequencing == "largest_first":
        first_big = energy[:, 0] >= energy[:, 1]
        pref = np.where(first_big, 0, 1)  # perms[0] = (0, 1), perms[1] = (1, 0)
        alt = 1 - pref
        ok_pref = np.isfinite(scores[np.arange(n), pref])
        best = np.where(ok_pref, pref, alt)
    else:
        best = np.argmax(scores, axis=1)
    ok = np.isfinite(scores[np.arange(n), best])
    return perms[best], ok


def build_cones(
    hits: np.ndarray,
    window: EnergyWindow | None,
    config: ImagingConfig,
    selection: Selection | None = None,
) -> tuple[ConeSet, Selection]:
    """Validate, select (energy window, m >= 2), sequence and build cones for a batch of hits.

    Side-neighbour pixels close in depth are first merged into one interaction
    (:mod:`gamma_loc.imaging.neighbours`); ``first_hit`` / ``second_hit`` index the caller's
    hits (a merged interaction's largest member). ``window`` None images every valid event.
    Counts go into ``selection`` (new if None).
    """
    sel = selection if selection is not None else Selection()
    starts, counts = event_slices(hits)
    sel.events += int(starts.size)
    if starts.size == 0:
        return ConeSet.empty(), sel
    ok, reason = valid_events(hits, config)  # on the raw hits; merging keeps the events
    original = None  # index into the caller's hits of each (merged) hit
    if config.neighbour_merge_dz_m > 0:
        hits, original = merge_side_neighbours(
            hits, config.pixel_pitch_m, config.neighbour_merge_dz_m
        )
        starts, counts = event_slices(hits)
    for code, name in REASON_NAMES.items():
        sel.drop(name, int(np.count_nonzero(reason == code)))
    e_tot = np.add.reduceat(hits["energy"], starts)
    in_win = ok & (window.contains(e_tot) if window is not None else True)
    sel.in_window += int(np.count_nonzero(in_win))
    sel.singles += int(np.count_nonzero(in_win & (counts == 1)))
    long_events = in_win & (counts > config.max_imaged_hits)
    sel.drop("too_many_hits_to_sequence", int(np.count_nonzero(long_events)))

    pos_all = np.stack([hits["x"], hits["y"], hits["z"]], axis=1)
    parts = []
    for m in range(2, config.max_imaged_hits + 1):
        ev = np.flatnonzero(in_win & (counts == m))
        if ev.size == 0:
            continue
        idx = starts[ev][:, None] + np.arange(m)[None, :]  # (n, m) hit indices
        order, possible = _sequence_group(pos_all[idx], hits["energy"][idx], config)
        sel.drop("compton_edge", int(np.count_nonzero(~possible)))
        ev, idx, order = ev[possible], idx[possible], order[possible]
        ordered = np.take_along_axis(idx, order, axis=1)
        apex, axis, cos_t, sigma, arm = cone_from_sequence(
            pos_all[ordered], hits["energy"][ordered], config
        )
        short = arm < max(config.min_lever_arm_m, 1e-6)
        wide = ~short & (sigma > np.deg2rad(config.max_sigma_deg))
        sel.drop("short_lever_arm", int(np.count_nonzero(short)))
        sel.drop("cone_too_wide", int(np.count_nonzero(wide)))
        keep = ~short & ~wide
        parts.append(
            ConeSet(
                apex=apex[keep],
                axis=axis[keep],
                cos_theta=np.clip(cos_t[keep], -1.0, 1.0),
                sigma=sigma[keep],
                energy=e_tot[ev][keep],
                time=hits["t"][starts[ev]][keep],
                event=ev[keep],
                hits=np.full(int(keep.sum()), m, dtype=np.int64),
                first_hit=(ordered if original is None else original[ordered])[keep, 0],
                second_hit=(ordered if original is None else original[ordered])[keep, 1],
            )
        )
    cones = ConeSet.concatenate(parts)
    if len(cones):
        o = np.argsort(cones.event, kind="stable")
        cones = cones.subset(o)
    return cones, sel
