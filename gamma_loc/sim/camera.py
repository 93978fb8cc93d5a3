"""Monte Carlo model of a Polaris-H class CdZnTe Compton camera in a :class:`World`.

Camera frame (``gamma_camera``): origin at the crystal centre, +z along the 1.5 cm axis (anode
normal), x/y along the pixel rows. The crystal is 2.0 x 2.0 x 1.5 cm^3 with an 11 x 11 pixel anode
at 1.72 mm pitch (the outer 0.54 mm rim is collected by the outer pixels).

Only photons aimed at the crystal are transported: each source emits into the cone that subtends
the crystal's bounding sphere (radius 16.0 mm), with the Poisson rate
A * sum_lines(yield * T_uncollided(E)) * (1 - cos alpha) / 2, so the detected rate is exact.
Photons in that cone that miss the box are counted as transported and produce nothing.

Output of :meth:`CameraSimulator.simulate`:

- ``hits`` (``gamma_loc.listmode.HIT_DTYPE``): one row per *pixel* that fired, positions in metres
  in the camera frame (x, y at the pixel centre; z the blurred energy-weighted depth), ``energy``
  the blurred deposited energy (keV), ``t`` the event time (s, absolute: a Poisson process starting
  at ``t0``), ``event`` ids unique and increasing over all calls of one simulator, ``detector`` 0.
  Rows are sorted by event; the hits of an event are in a random order (a real camera cannot
  time-order them; the imager must sequence them).
- ``truth`` (:data:`TRUTH_DTYPE`), one row per event, same order as the events in ``hits``:
  ``event`` id; ``source`` index into ``world.sources`` (-1: background); ``energy`` emitted photon
  energy (keV); ``direction`` unit vector in the camera frame pointing from the camera towards
  where the photon came from (for a point source: towards the source, at the emission time);
  ``full_energy`` True when the photon (and its secondaries) left all its energy in the
  crystal and no pixel fell below threshold; ``deposited`` true deposited energy (keV, unblurred);
  ``n_interactions`` photon interactions that deposit energy (photoelectric, Compton, pair, of
  the gamma and its scattered, annihilation and bremsstrahlung photons; before pixel merging;
  reabsorbed fluorescence x-rays are *not* counted here, but in ``n_fluorescence``);
  ``n_hits`` hits recorded; ``order``: ``order[k]`` is the position, within the event's hits, of
  the k-th pixel to be hit in time (-1 padding; the first 16 pixels); ``first_position`` the true
  (unblurred, unpixelated) position of the first interaction, metres, camera frame;
  ``n_fluorescence`` K x-rays photoabsorbed in the crystal; ``n_electron_escapes`` electrons and
  positrons that left the crystal; ``escaped`` energy that left the crystal (keV: photons,
  electrons, and 2 m c^2 for an escaping positron), so that deposited + escaped = energy;
  ``escaped_charged`` the part of it carried out by electrons and positrons.

Physics options (:class:`TransportOptions`): electron transport on (the default camera) or off
(the point-deposit model: each interaction's energy at its point), bremsstrahlung photons.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gamma_loc.listmode import HIT_DTYPE
from gamma_loc.physics import materials as mat
from gamma_loc.physics.electrons import electron_kernel_table
from gamma_loc.sim import electrons as el
from gamma_loc.sim import transport as tr
from gamma_loc.sim.world import PointSource, World

# --- crystal constants (camera frame, metres) ----------------------------------------------
CRYSTAL_SIZE_M = np.array([0.020, 0.020, 0.015])
CRYSTAL_HALF_M = CRYSTAL_SIZE_M / 2.0
PIXELS_PER_SIDE = 11
PIXEL_PITCH_M = 1.72e-3
CRYSTAL_MATERIAL = "CdZnTe"
BOUNDING_RADIUS_M = float(np.linalg.norm(CRYSTAL_HALF_M))  # 16.0 mm
FWHM_TO_SIGMA = 1.0 / (2.0 * np.sqrt(2.0 * np.log(2.0)))

# Screening scale x0 (1/A) of the Rayleigh form factor F/Z = (1 + x^2/x0^2)^-2: F/Z = 1/2 at
# sin(theta/2)/lambda ~ 0.5 1/A, about right for Z ~ 50 (International Tables, vol. C).
RAYLEIGH_X0_PER_ANGSTROM = 0.78

TRUTH_DTYPE = np.dtype(
    [
        ("event", "<i8"),
        ("source", "<i4"),
        ("energy", "<f8"),
        ("direction", "<f8", (3,)),
        ("full_energy", "?"),
        ("deposited", "<f8"),
        ("n_interactions", "<i4"),
        ("n_hits", "<i4"),
        ("order", "<i2", (tr.MAX_ORDER,)),
        ("first_position", "<f8", (3,)),
        ("n_fluorescence", "<i4"),
        ("n_electron_escapes", "<i4"),
        ("escaped", "<f8"),
        ("escaped_charged", "<f8"),
    ]
)


def crystal_projected_area_m2(direction) -> np.ndarray:
    """Area (m^2) of the crystal's shadow seen along unit vector(s) ``direction`` (camera frame).

    For the 2.0 x 2.0 x 1.5 cm box: |w_x| 3 + |w_y| 3 + |w_z| 4 cm^2 (face-on 4, side-on 3).
    """
    w = np.abs(np.asarray(direction, dtype=float))
    sx, sy, sz = CRYSTAL_SIZE_M
    return w[..., 0] * sy * sz + w[..., 1] * sx * sz + w[..., 2] * sx * sy


def crystal_solid_angle(point) -> float:
    """Solid angle (sr) of the crystal seen from ``point`` (camera frame, m, outside the box).

    Sum over the faces that face the point of A cos(theta) / r^2 taken at each face centre:
    exact to second order in (face size / distance), 1e-4 at 1 m. A point inside the bounding
    box of a face's slab sees only the faces it is outside of.
    """
    p = np.asarray(point, dtype=float)
    sx, sy, sz = CRYSTAL_SIZE_M
    areas = (sy * sz, sx * sz, sx * sy)
    omega = 0.0
    for a in range(3):
        if abs(p[a]) > CRYSTAL_HALF_M[a]:
            centre = np.zeros(3)
            centre[a] = np.sign(p[a]) * CRYSTAL_HALF_M[a]
            r = p - centre
            dist = float(np.linalg.norm(r))
            omega += areas[a] * abs(r[a]) / dist**3
    return min(omega, 4.0 * np.pi)


MEAN_PROJECTED_AREA_M2 = float(
    (CRYSTAL_SIZE_M[0] * CRYSTAL_SIZE_M[1] + 2 * CRYSTAL_SIZE_M[2] * CRYSTAL_SIZE_M[0]) / 2.0
)  # surface / 4 (Cauchy): 5 cm^2, the orientation average


@dataclass(frozen=True)
class DetectorResponse:
    """Per-pixel response. Energy FWHM(E) = sqrt(a^2 + b E + (c E)^2) keV per pixel, variances
    adding over pixels; c is tuned so that the all-event 662 keV photopeak is ~1.2 % FWHM (H3D /
    NRL TERI, arXiv 2408.04559). Depth resolution 0.5 mm FWHM; threshold 25 keV per pixel."""

    noise_fwhm_kev: float = 2.5
    statistical_kev: float = 0.008
    relative: float = 0.0125
    depth_fwhm_m: float = 0.5e-3
    threshold_kev: float = 25.0

    def pixel_fwhm_kev(self, energy_keV):
        e = np.asarray(energy_keV, dtype=float)
        return np.sqrt(
            self.noise_fwhm_kev**2 + self.statistical_kev * e + (self.relative * e) ** 2
        )

    def as_array(self, transport: TransportOptions | None = None) -> np.ndarray:
        """The kernels' response/option vector (``transport`` default: electrons on)."""
        r = np.zeros(el.N_RESPONSE)
        r[tr.R_HX], r[tr.R_HY], r[tr.R_HZ] = CRYSTAL_HALF_M
        r[tr.R_PITCH] = PIXEL_PITCH_M
        r[tr.R_NPIX] = PIXELS_PER_SIDE
        r[tr.R_SIGMA_Z] = self.depth_fwhm_m * FWHM_TO_SIGMA
        r[tr.R_A2] = self.noise_fwhm_kev**2
        r[tr.R_B] = self.statistical_kev
        r[tr.R_C2] = self.relative**2
        r[tr.R_THRESHOLD] = self.threshold_kev
        r[tr.R_X0] = RAYLEIGH_X0_PER_ANGSTROM
        (transport or TransportOptions()).fill(r)
        return r


@dataclass(frozen=True)
class TransportOptions:
    """Charged-particle physics of the camera (see docs/simulation.md).

    ``electrons``: condensed-history electron/positron transport (True, the default camera) or
    the point-deposit model (False). ``bremsstrahlung``: emit bremsstrahlung photons above
    ``brems_cut_kev`` (otherwise that energy is lost continuously along the track). Off by
    default: with its Kramers spectrum the model loses 6 % of the 1332 keV full-energy events to
    escaping bremsstrahlung, where Geant4 (issue #19) finds that "a small part" of 5 %; with it
    off the full-energy fraction and continuum-to-peak ratio match Geant4's (docs/simulation.md).
    ``step_fraction``: step length / residual CSDA range. ``range_rejection_m``: a track whose
    residual range is below this and cannot reach a face or a pixel boundary ends where it is.
    ``cutoff_kev``: a track below this kinetic energy ends where it is (residual CSDA range
    15 um at 50 keV; 10 keV is the lowest the tables allow).
    """

    electrons: bool = True
    bremsstrahlung: bool = False
    step_fraction: float = 0.2
    range_rejection_m: float = 200e-6
    brems_cut_kev: float = 10.0
    cutoff_kev: float = 50.0

    def fill(self, r: np.ndarray) -> None:
        if not 0.0 < self.step_fraction <= 1.0:
            raise ValueError(f"step_fraction must be in (0, 1], got {self.step_fraction}")
        r[el.R_ELECTRONS] = 1.0 if self.electrons else 0.0
        r[el.R_BREMS] = 1.0 if self.bremsstrahlung else 0.0
        r[el.R_STEP_FRAC] = self.step_fraction
        r[el.R_RANGE_REJECT] = self.range_rejection_m
        r[el.R_BREMS_CUT] = self.brems_cut_kev
        r[el.R_E_CUT] = self.cutoff_kev


POINT_DEPOSIT = TransportOptions(electrons=False)


class CrystalTables:
    """Everything the numba kernels need about the crystal material, computed once."""

    def __init__(self, material: str = CRYSTAL_MATERIAL) -> None:
        from mucoeff import Flag, mu

        m = mat.get_material(material)
        grid = mat.energy_grid()
        self.table = np.ascontiguousarray(mat.process_table(m.name))
        self.ln_e0 = float(np.log(grid[0]))
        self.inv_dln = float(1.0 / (np.log(grid[1]) - np.log(grid[0])))
        # K fluorescence of elements whose K x-rays can travel (Cd, Te; not Zn at 8.6 keV)
        frac = m.photo_fraction_by_element(grid)
        rows, edge, pk, kyield, ka, kb, pkb = [], [], [], [], [], [], []
        for z, _ in m.composition:
            ka1, ka2 = float(mu(Flag.KA1, z)), float(mu(Flag.KA2, z))
            if ka1 < 15.0:
                continue
            k_edge = float(mu(Flag.K_EDGE, z))
            table = mat._element_table(z)
            at_edge = np.flatnonzero(
                (table[:-1, 0] == table[1:, 0]) & (np.abs(table[:-1, 0] - k_edge) < 0.5)
            )
            jump = table[at_edge[0] + 1, 2] / table[at_edge[0], 2] if at_edge.size else 6.0
            ratio = float(mu(Flag.BETA_ALPHA_RATIO, z))
            rows.append(frac[z])
            edge.append(k_edge)
            pk.append(1.0 - 1.0 / jump)
            kyield.append(float(mu(Flag.KYIELD, z)))
            ka.append((2.0 * ka1 + ka2) / 3.0)  # K-alpha1 : K-alpha2 = 2 : 1
            kb.append(float(mu(Flag.KB1, z)))
            pkb.append(ratio / (1.0 + ratio))
        # the cumulative element choice needs every element's share: lump the others last
        if rows:
            rows.append(np.clip(1.0 - np.sum(rows, axis=0), 0.0, 1.0))
            edge.append(1e30)
            pk += [0.0]
            kyield += [0.0]
            ka += [0.0]
            kb += [0.0]
            pkb += [0.0]
        g = grid.size
        self.fl_frac = np.ascontiguousarray(np.array(rows).reshape(len(rows), g))
        # rows FL_EDGE, FL_PK, FL_YIELD, FL_KA, FL_KB, FL_PKB of transport.py
        fl = np.array([edge, pk, kyield, ka, kb, pkb], dtype=float)
        self.fl = np.ascontiguousarray(fl.reshape(tr.N_FL_ROWS, len(rows)))
        self.etab, self.eparam = electron_kernel_table(m.name)

    def args(self) -> tuple:
        """(table, ln_e0, inv_dln, fl_frac, fl, etab, eparam): the kernels' crystal arguments."""
        return (
            self.table, self.ln_e0, self.inv_dln, self.fl_frac, self.fl, self.etab, self.eparam
        )  # fmt: skip


_TABLES: CrystalTables | None = None


def crystal_tables() -> CrystalTables:
    global _TABLES
    if _TABLES is None:
        _TABLES = CrystalTables()
    return _TABLES


def _rng(seed_or_rng) -> np.random.Generator:
    if isinstance(seed_or_rng, np.random.Generator):
        return seed_or_rng
    return np.random.default_rng(seed_or_rng)


@dataclass
class _Batch:
    """Kernel output of one run, before times and global ids."""

    out: tuple  # transport.new_outputs layout
    n_events: int
    n_hits: int
    source: int


Pose = np.ndarray | Callable[[float], np.ndarray]


class CameraSimulator:
    """Monte Carlo camera observing ``world``; see the module docstring for the outputs.

    ``world``: a :class:`World` (or a zero-argument callable returning one, e.g.
    ``Scenario.world``).
    ``seed_or_rng``: an int seed, None (fresh entropy) or a ``numpy.random.Generator``.
    ``pose_dt``: for a moving camera (pose given as a callable t -> 4x4 ``T_map_camera``), the
    pose is sampled at the middle of slices of at most this many seconds.
    ``chunk``: photons per kernel call (bounds the memory of one call).
    ``transport``: charged-particle physics (default: electron transport on; ``POINT_DEPOSIT``
    for the point-deposit model).
    """

    def __init__(
        self,
        world: World,
        seed_or_rng=None,
        response: DetectorResponse | None = None,
        pose_dt: float = 0.05,
        chunk: int = 1 << 17,
        transport: TransportOptions | None = None,
    ) -> None:
        if not isinstance(world, World) and callable(world):
            world = world()
        if not isinstance(world, World):
            raise TypeError(f"expected a World, got {type(world).__name__}")
        self.world = world
        self.rng = _rng(seed_or_rng)
        self.response = response or DetectorResponse()
        self.pose_dt = float(pose_dt)
        self.chunk = int(chunk)
        self.transport = transport or TransportOptions()
        self._resp = self.response.as_array(self.transport)
        self._tables = crystal_tables()
        self._next_event = 0
        self._bg_photon_rate: float | None = None
        self.photons_transported = 0  # photons generated in the cones (work done)
        self.photons_entered = 0  # of those, photons that entered the crystal

    # --- expected rates (planner, tests) -------------------------------------------------------

    def _source_in_camera(self, source: PointSource, t_map_camera: np.ndarray) -> np.ndarray:
        r = t_map_camera[:3, :3]
        return r.T @ (source.position - t_map_camera[:3, 3])

    def line_incident_rates(self, pose: np.ndarray, index: int) -> tuple[np.ndarray, np.ndarray]:
        """(energies keV, photons/s striking the crystal) of source ``index`` per line, uncollided
        (see :func:`crystal_solid_angle`)."""
        pose = np.asarray(pose, dtype=float)
        src = self.world.sources[index]
        e, rate = src.emission()
        omega = crystal_solid_angle(self._source_in_camera(src, pose))
        trans = self.world.transmission(src.position, pose[:3, 3], e)
        return e, rate * trans * omega / (4.0 * np.pi)

    def incident_rate(self, pose: np.ndarray, index: int | None = None, gamma_only: bool = True):
        """Photons/s striking the crystal from source ``index`` (all sources summed if None).

        ``gamma_only`` leaves out the daughters' K x-rays, which hardly ever make imageable
        events. This is the Q(r) of the planner's count model (Q0 / r^2 with attenuation).
        """
        idx = range(len(self.world.sources)) if index is None else [index]
        total = 0.0
        for i in idx:
            _, rates = self.line_incident_rates(pose, i)
            if gamma_only:
                n_gamma = len(self.world.sources[i].isotope.lines)
                rates = rates[:n_gamma]
            total += float(rates.sum())
        return total

    def q0(self, index: int, direction=None, gamma_only: bool = True) -> float:
        """Photons/s striking the crystal at 1 m from source ``index``, no attenuation: the Q0 of
        the paper's eq. 10. ``direction`` (camera frame) picks the face; default orientation
        average (5 cm^2)."""
        src = self.world.sources[index]
        _, rate = src.emission()
        if gamma_only:
            rate = rate[: len(src.isotope.lines)]
        area = (
            MEAN_PROJECTED_AREA_M2 if direction is None else crystal_projected_area_m2(direction)
        )
        return float(rate.sum() * area / (4.0 * np.pi))

    # --- simulation ---------------------------------------------------------------------------

    def simulate(self, pose: Pose, duration: float, t0: float = 0.0):
        """List-mode hits and per-event truth for a camera at ``pose`` during [t0, t0 + duration).

        ``pose``: 4x4 ``T_map_camera`` or a callable ``t -> 4x4`` (moving camera).
        """
        duration = float(duration)
        if not duration >= 0:
            raise ValueError(f"duration must be >= 0 s, got {duration}")
        if callable(pose):
            n_slices = max(1, int(np.ceil(duration / self.pose_dt - 1e-9)))
            edges = np.linspace(t0, t0 + duration, n_slices + 1)
        else:
            pose = np.asarray(pose, dtype=float)
            if pose.shape != (4, 4):
                raise ValueError(f"pose must be a 4x4 matrix, got shape {pose.shape}")
            edges = np.array([t0, t0 + duration])
        parts: list[tuple[_Batch, np.ndarray]] = []
        for ts, te in itertools.pairwise(edges):
            dt = te - ts
            if dt <= 0:
                continue
            t_map_camera = np.asarray(pose(0.5 * (ts + te)) if callable(pose) else pose, float)
            for i, src in enumerate(self.world.sources):
                for batch in self._point_source_batches(i, src, t_map_camera, dt):
                    parts.append((batch, ts + dt * self.rng.random(batch.n_events)))
            if self.world.background_cps > 0:
                for batch in self._background_batches(dt):
                    parts.append((batch, ts + dt * self.rng.random(batch.n_events)))
        return self._assemble(parts)

    def _kernel_args(self):
        return (*self._tables.args(), self._resp)

    def _point_source_batches(self, index: int, src: PointSource, t_map_camera, dt: float):
        p = self._source_in_camera(src, t_map_camera)
        d = float(np.linalg.norm(p))
        e, rate = src.emission()
        rate = rate * self.world.transmission(src.position, t_map_camera[:3, 3], e)
        if d <= BOUNDING_RADIUS_M * 1.000001:
            cos_alpha = -1.0  # source touching the camera: emit into all directions
        else:
            cos_alpha = float(np.sqrt(1.0 - (BOUNDING_RADIUS_M / d) ** 2))
        cone = 0.5 * (1.0 - cos_alpha)
        total = float(rate.sum()) * cone
        n = int(self.rng.poisson(total * dt)) if total > 0 else 0
        if n == 0:
            return
        cdf = np.cumsum(rate) / rate.sum()
        while n > 0:
            batch_n = min(n, self.chunk)
            out = tr.new_outputs(batch_n, 2 * batch_n + 4 * tr.MAX_PIXELS_PER_EVENT)
            done, n_ev, n_hit, n_in, _ = tr.run_point_source(
                batch_n, self._seed(), p, cos_alpha, e, cdf, *self._kernel_args(), out
            )
            self.photons_transported += done
            self.photons_entered += n_in
            n -= done
            yield _Batch(out, n_ev, n_hit, index)

    def background_photon_rate(self) -> float:
        """Photons/s crossing the crystal's bounding sphere that give ``background_cps``."""
        if self._bg_photon_rate is None:
            # efficiency (events per photon through the sphere) for this spectrum, by MC with a
            # fixed seed so that the calibration does not consume the user's random stream
            rng = np.random.default_rng(20240601)
            n = 200_000
            energies = self.world.background_spectrum.sample(rng, n)
            out = tr.new_outputs(n, 2 * n + 4 * tr.MAX_PIXELS_PER_EVENT)
            done, n_ev, _, _, _ = tr.run_isotropic(
                energies, 7, BOUNDING_RADIUS_M, *self._kernel_args(), out
            )
            efficiency = n_ev / done
            self._bg_photon_rate = self.world.background_cps / efficiency
        return self._bg_photon_rate

    def _background_batches(self, dt: float):
        n = int(self.rng.poisson(self.background_photon_rate() * dt))
        while n > 0:
            batch_n = min(n, self.chunk)
            energies = self.world.background_spectrum.sample(self.rng, batch_n)
            out = tr.new_outputs(batch_n, 2 * batch_n + 4 * tr.MAX_PIXELS_PER_EVENT)
            done, n_ev, n_hit, n_in, _ = tr.run_isotropic(
                energies, self._seed(), BOUNDING_RADIUS_M, *self._kernel_args(), out
            )
            self.photons_transported += done
            self.photons_entered += n_in
            n -= done
            yield _Batch(out, n_ev, n_hit, -1)

    def _seed(self) -> int:
        return int(self.rng.integers(0, 2**32 - 1))

    def _assemble(self, parts) -> tuple[np.ndarray, np.ndarray]:
        hits, truth = _assemble(parts, self._next_event)
        self._next_event += truth.size
        return hits, truth


def _assemble(parts, first_id: int) -> tuple[np.ndarray, np.ndarray]:
    """Merge kernel batches (with their event times) into time-ordered hits and truth."""
    n_events = sum(b.n_events for b, _ in parts)
    n_hits = sum(b.n_hits for b, _ in parts)
    truth = np.zeros(n_events, dtype=TRUTH_DTYPE)
    hits = np.zeros(n_hits, dtype=HIT_DTYPE)
    times = np.empty(n_events)
    hit_owner = np.empty(n_hits, dtype=np.int64)  # index of the event (in truth) of each hit
    ie = ih = 0
    for b, t in parts:
        ne, nh = b.n_events, b.n_hits
        hit_i, hit_f, ev_i, ev_f, ev_order = b.out
        sl = slice(ie, ie + ne)
        truth["source"][sl] = b.source
        truth["energy"][sl] = ev_f[:ne, tr.EF_E0]
        truth["direction"][sl] = ev_f[:ne, tr.EF_DX : tr.EF_DZ + 1]
        truth["full_energy"][sl] = ev_i[:ne, tr.EI_FULL] != 0
        truth["deposited"][sl] = ev_f[:ne, tr.EF_DEP]
        truth["n_interactions"][sl] = ev_i[:ne, tr.EI_NINTER]
        truth["n_hits"][sl] = ev_i[:ne, tr.EI_NHITS]
        truth["order"][sl] = ev_order[:ne]
        truth["first_position"][sl] = ev_f[:ne, tr.EF_FX : tr.EF_FZ + 1]
        truth["n_fluorescence"][sl] = ev_i[:ne, tr.EI_NFLUOR]
        truth["n_electron_escapes"][sl] = ev_i[:ne, tr.EI_NESC]
        truth["escaped"][sl] = ev_f[:ne, tr.EF_ESC]
        truth["escaped_charged"][sl] = ev_f[:ne, tr.EF_ESC_CHARGED]
        times[sl] = t
        hs = slice(ih, ih + nh)
        for name, col in (("x", tr.HF_X), ("y", tr.HF_Y), ("z", tr.HF_Z), ("energy", tr.HF_E)):
            hits[name][hs] = hit_f[:nh, col]
        hit_owner[hs] = hit_i[:nh] + ie
        ie += ne
        ih += nh
    # events in time order, ids consecutive over all calls of this simulator
    by_time = np.argsort(times, kind="stable")
    rank = np.empty(n_events, dtype=np.int64)
    rank[by_time] = np.arange(n_events)
    truth = truth[by_time]
    ids = first_id + np.arange(n_events, dtype=np.int64)
    truth["event"] = ids
    hit_rank = rank[hit_owner]
    order = np.argsort(hit_rank, kind="stable")  # keeps each event's (random) hit order
    hits = hits[order]
    hits["event"] = ids[hit_rank[order]]
    hits["t"] = times[by_time][hit_rank[order]]
    return hits, truth


def _kernel_batches(n_photons: int, seed: int, kernel) -> tuple[np.ndarray, np.ndarray, dict]:
    """Run ``kernel(n, seed, out)`` (a transport.run_* call) over chunks of ``n_photons``:
    (hits, truth, stats) with event ids 0.. and t = 0."""
    rng = np.random.default_rng(seed)
    parts = []
    stats = {"photons": int(n_photons), "entered": 0, "interacted": 0}
    left = int(n_photons)
    while left > 0:
        n = min(left, 1 << 17)
        out = tr.new_outputs(n, 2 * n + 4 * tr.MAX_PIXELS_PER_EVENT)
        done, n_ev, n_hit, n_in, n_int = kernel(n, int(rng.integers(0, 2**32 - 1)), out)
        parts.append((_Batch(out, n_ev, n_hit, 0), np.zeros(n_ev)))
        stats["entered"] += n_in
        stats["interacted"] += n_int
        left -= done
    hits, truth = _assemble(parts, 0)
    return hits, truth, stats


def simulate_beam(
    energy_keV: float,
    n_photons: int,
    origin,
    direction,
    seed: int = 0,
    response: DetectorResponse | None = None,
    transport: TransportOptions | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """A pencil beam of ``n_photons`` at ``energy_keV`` from ``origin`` along ``direction``
    (camera frame, metres), for tests and calibration: (hits, truth, stats) with event ids 0..
    and t = 0; ``stats`` counts the photons that ``entered`` the crystal and that ``interacted``
    in it at least once (any process, Rayleigh included). ``transport``: as for
    :class:`CameraSimulator`."""
    resp = (response or DetectorResponse()).as_array(transport)
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    o = np.asarray(origin, float)
    tables = crystal_tables().args()

    def kernel(n, seed_n, out):
        return tr.run_beam(np.full(n, float(energy_keV)), seed_n, o, d, *tables, resp, out)

    return _kernel_batches(n_photons, seed, kernel)


def simulate_point_source(
    energy_keV: float,
    n_photons: int,
    position,
    seed: int = 0,
    response: DetectorResponse | None = None,
    transport: TransportOptions | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """``n_photons`` of ``energy_keV`` from the point ``position`` (camera frame, m) into the
    cone subtending the crystal, as :class:`CameraSimulator` emits them: (hits, truth, stats)
    as from :func:`simulate_beam`."""
    resp = (response or DetectorResponse()).as_array(transport)
    p = np.asarray(position, dtype=float)
    dist = float(np.linalg.norm(p))
    cos_a = (
        float(np.sqrt(1.0 - (BOUNDING_RADIUS_M / dist) ** 2)) if dist > BOUNDING_RADIUS_M else -1
    )
    lines, cdf = np.array([float(energy_keV)]), np.array([1.0])
    tables = crystal_tables().args()

    def kernel(n, seed_n, out):
        return tr.run_point_source(n, seed_n, p, cos_a, lines, cdf, *tables, resp, out)

    return _kernel_batches(n_photons, seed, kernel)
