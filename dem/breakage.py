"""Break events: strengths, the break criterion, fragments, fines and the event log (issue 4).

This is the BGU-DEM breakage model of Kalman et al. (2009) as used by Singh, McGlinchey &
Crapper (paper, "DEM simulations"): every particle carries a strength drawn from the fitted
strength distribution; when the force on it reaches that strength the kernel returns, the
scheduler raises a break event, and the parent is replaced by spherical fragments drawn from
the fitted breakage function.

Two objects:

* :class:`BreakageModel` - frozen configuration: the strength sampler
  (:class:`dem.protocols.StrengthSampler`, e.g. ``multiscale``'s ``Logistic``), the fragment
  sampler (:class:`dem.protocols.FragmentSampler`, e.g. ``BreakageFunction``), the smallest
  simulated size ``d_min`` (paper: 1 mm), the break criterion, an optional fatigue law, the
  seed, secondary breakage and strength size scaling.
* :class:`BreakageHandler` - the state of one run: its generator, the event log, the fines
  reservoir (mass and momentum) and the initial mass. ``handler.attach(sim)`` draws the
  strengths of the particles present, switches the kernel's break test on and installs the
  handler as ``sim.break_handler``.

Break criterion (named choice, :data:`CRITERIA`)
    ``"max"`` (default, the paper's "magnitude of the force acting on the particle"): the
    largest compressive normal contact force on the particle in a step (walls included)
    reaches its effective strength ``S (1 - D)``. ``"mean"``: the mean of its compressive
    normal contact forces does. The kernel tests after every step (:mod:`dem.kernel`), so a
    particle breaks at the first step its force reaches the strength: the logged
    ``break_force`` exceeds the strength by at most one step's force increment.

One event (per parent, parents in ascending particle id - a deterministic order)
    1. fragment diameters and the fines volume from the fragment sampler (all ``>= d_min``);
    2. placement inside the parent with the parent's rigid-body motion
       (:func:`dem.fragmentation.place_fragments`): each fragment sphere lies inside the parent
       sphere, so no fragment overlaps a neighbour or a wall more than the parent did and none
       leaves the container;
    3. the time step is re-checked against the smallest particle: if ``dt`` exceeds
       ``max_rayleigh_fraction`` x its Rayleigh time, it is reduced to ``rayleigh_fraction`` x
       that Rayleigh time (``sim.set_dt``) *before* the fragments are inserted (the engine
       refuses particles the current step cannot integrate); the change is logged in
       ``handler.dt_changes``. The break event is itself a scheduled event, so the change
       happens "through an event" at the event time, before any further step;
    4. the parent is removed, the fragments added with new unique ids, ``generation + 1``,
       the parent's family (if the parent still overlapped siblings) or a new family = the
       parent's id - overlapping siblings exert no contact force until they separate
       (engine rule), so fragments do not explode - and strengths drawn for their diameters
       (``inf`` when secondary breakage is off);
    5. the fines (mass below ``d_min``) go to the reservoir with the parent's velocity
       (momentum ``m_fines v_p``); the reservoir is part of the mass balance and the pan of
       the sieve analysis;
    6. the event is logged.

Conservation
    Mass: particles + fines reservoir = initial mass, to rounding (tested, 1e-12 relative,
    any number of events). Linear momentum: each event conserves particles + reservoir
    momentum to rounding (the fragments carry ``(m_p - m_fines) v_p``, the fines
    ``m_fines v_p``). Angular momentum is not conserved exactly: fragments keep the parent's
    spin and the orbital part of its rigid rotation, but their moment of inertia differs from
    the parent's; the change is logged per event (``angular_momentum_change``).

Energy (:mod:`dem.energy`)
    The kinetic energy of the whole system and the Hertz energy of the parent's and the
    fragments' contacts are logged per event; each fragment is moved towards the parent centre
    until its own contact energy is at most ``1/2 m_k release_speed^2`` (default 0.5 m/s), so
    that an event cannot shoot fragments out (:func:`dem.energy.limit_release`).

Cost per event (``handler.phase_seconds``, wall seconds per phase; ``event_seconds`` the total)
    ``sampling`` (the fragment sampler), ``placement`` (:func:`dem.fragmentation.place_fragments`),
    ``release`` (the release bound), ``energy`` (kinetic and elastic energy, momentum),
    ``insertion`` (strengths, removal of the parent and insertion of the fragments, with their
    pair histories); the rest of ``event_seconds`` is Python overhead (checks, the log). The
    engine rebuilds its pair list at the next kernel call (:mod:`dem.kernel`), outside the
    handler. ``phase_seconds`` covers this process only (a checkpoint does not keep it).

Fatigue (optional, off by default)
    The kernel does not accumulate damage. With ``fatigue`` set (any object with
    ``apply(force, strength, damage) -> (damage, broken)``, e.g.
    ``multiscale.comminution.fatigue.FatigueLaw``) the handler applies the law every
    ``fatigue_interval`` seconds to each particle's largest normal contact force *of the last
    step* (one "load event" per interval). This is an approximation: peaks between two
    applications are missed and the damage depends on the interval; a kernel-side running
    maximum would remove both limitations. A particle whose damage reaches 1 breaks at the next
    step (its effective strength is zero).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from dem import kernel as K
from dem.energy import contact_energy, fragments_kinetic_energy, limit_release
from dem.errors import DemInputError
from dem.events import CONTROL
from dem.fragmentation import place_fragments
from dem.material import rayleigh_time
from dem.protocols import FragmentSampler, StrengthSampler
from dem.simulation import BREAK_CRITERIA, MAX_RAYLEIGH_FRACTION

__all__ = ["CRITERIA", "BreakageHandler", "BreakageModel", "contact_energy"]

#: Named break criteria (see module docstring).
CRITERIA = ("max", "mean")

_EVENT_FIELDS = ("time", "parent_id", "parent_generation", "parent_diameter", "parent_mass",
                 "break_force", "parent_strength", "parent_damage", "n_fragments", "fines_mass",
                 "kinetic_energy_before", "kinetic_energy_after", "parent_kinetic_energy",
                 "fragments_kinetic_energy", "elastic_energy_before", "elastic_energy_after",
                 "max_sibling_overlap", "n_fragments_moved", "dt")


@dataclass(frozen=True)
class BreakageModel:
    """Configuration of breakage in a DEM run (frozen).

    Parameters
    ----------
    strength : StrengthSampler
        ``sample(rng, n, diameters) -> (n,)`` strengths (N), e.g. Table 4's ``Logistic``.
    fragments : FragmentSampler
        ``fragments(rng, parent_diameter, d_min) -> (diameters, fines_volume)``, e.g.
        ``BreakageFunction`` (Eq 4, Table 5).
    d_min : float
        Smallest simulated fragment diameter (m); smaller mass goes to the fines. Paper: 1 mm.
    criterion : {"max", "mean"}
        Break criterion (module docstring).
    fatigue : object or None
        Damage law with ``apply(force, strength, damage) -> (damage, broken)``; None = off.
    fatigue_interval : float
        Seconds between two applications of the fatigue law (one load event each).
    seed : int, numpy.random.Generator or None
        Source of every draw of the handler (strengths, fragments, placements).
    secondary : bool
        Fragments can break again with their own strengths (else strength ``inf``).
    fragment_size_exponent : float
        ``k_f``: a fragment's strength, drawn like any other, is multiplied by
        ``(d_fragment / d_parent)^k_f``. 0 (default): fragments are as strong in force as
        whole particles (the size-independent strength of the paper). 2: as strong in stress
        as their parent (constant characteristic stress), so a fragment cannot carry more load
        than its cross-section allows; an ASSUMPTION where used.
    size_scaling : bool
        Pass the particle diameters to the strength sampler so that its own size law applies
        (e.g. ``Logistic(a, b, size_exponent=k, reference_diameter=d_ref)``); False draws every
        strength, fragments included, from the size-independent distribution.
    rayleigh_fraction, max_rayleigh_fraction : float
        When ``dt > max_rayleigh_fraction * T_R(smallest radius)`` after a break, ``dt`` is
        reduced to ``rayleigh_fraction * T_R``.
    placement_iterations : int
        Repulsion sweeps of :func:`dem.fragmentation.place_fragments`.
    release_speed : float
        Bound (m/s) on the speed a fragment can gain from the elastic energy of its contacts
        with neighbours and walls right after insertion: a fragment whose contact energy
        exceeds ``1/2 m_k release_speed^2`` is moved towards the parent centre until it does
        not (``inf`` = keep the placement). An ASSUMPTION (the paper does not say how BGU-DEM
        avoids exploding fragments); default 0.5 m/s, ten times the platen speed.
    """

    strength: StrengthSampler
    fragments: FragmentSampler
    d_min: float = 1.0e-3
    criterion: str = "max"
    fatigue: object | None = None
    fatigue_interval: float = 1.0e-3
    seed: int | np.random.Generator | None = 0
    secondary: bool = True
    size_scaling: bool = False
    fragment_size_exponent: float = 0.0
    rayleigh_fraction: float = 0.4
    max_rayleigh_fraction: float = MAX_RAYLEIGH_FRACTION
    placement_iterations: int = 200
    release_speed: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.strength, StrengthSampler):
            raise DemInputError("strength must have sample(rng, n, diameters)")
        if not isinstance(self.fragments, FragmentSampler):
            raise DemInputError("fragments must have fragments(rng, parent_diameter, d_min)")
        if not (math.isfinite(self.d_min) and self.d_min > 0):
            raise DemInputError(f"d_min must be > 0 m, got {self.d_min}")
        if self.criterion not in CRITERIA:
            raise DemInputError(f"criterion must be one of {CRITERIA}, got {self.criterion!r}")
        if self.fatigue is not None and not hasattr(self.fatigue, "apply"):
            raise DemInputError("fatigue must have apply(force, strength, damage)")
        if not self.release_speed > 0:
            raise DemInputError("release_speed must be > 0 m/s (inf = unbounded)")
        if not self.fatigue_interval > 0:
            raise DemInputError("fatigue_interval must be > 0 s")
        if not (0 < self.rayleigh_fraction <= self.max_rayleigh_fraction
                <= MAX_RAYLEIGH_FRACTION):
            raise DemInputError("need 0 < rayleigh_fraction <= max_rayleigh_fraction <= "
                                f"{MAX_RAYLEIGH_FRACTION}")

    def attrs(self) -> dict:
        """Parameters as flat result attributes."""
        return {"breakage_criterion": self.criterion, "breakage_d_min_m": self.d_min,
                "breakage_strength": repr(self.strength),
                "breakage_fragments": repr(self.fragments),
                "breakage_secondary": int(self.secondary),
                "breakage_size_scaling": int(self.size_scaling),
                "breakage_fragment_size_exponent": float(self.fragment_size_exponent),
                "breakage_fatigue": repr(self.fatigue),
                "breakage_release_speed_m_s": self.release_speed,
                "breakage_seed": self.seed if isinstance(self.seed, int) else repr(self.seed)}


#: Phases of a break event timed in ``BreakageHandler.phase_seconds`` ("other": the rest of
#: ``_break_one``; the time outside ``_break_one`` is in ``event_seconds`` only).
PHASES = ("sampling", "placement", "release", "energy", "insertion", "other")


class _Laps:
    """Adds the wall time since the previous lap (or creation) to ``seconds[phase]``."""

    __slots__ = ("seconds", "last")

    def __init__(self, seconds: dict[str, float]):
        self.seconds = seconds
        self.last = time.perf_counter()

    def __call__(self, phase: str) -> None:
        now = time.perf_counter()
        self.seconds[phase] += now - self.last
        self.last = now


def _momentum(p) -> np.ndarray:
    n = p.n
    return p.mass[:n] @ p.v[:n]


# ------------------------------------------------------------------------------ handler
class BreakageHandler:
    """Stateful break-event handler of one run (see the module docstring).

    Parameters
    ----------
    model : BreakageModel

    Attributes
    ----------
    rng : numpy.random.Generator
    fines_mass : float
        Mass in the fines reservoir (kg).
    fines_momentum : ndarray (3,)
        Momentum carried into the reservoir (kg m/s).
    initial_mass : float
        Particle mass at :meth:`attach` (kg).
    events : dict of lists
        The event log (one entry per broken parent); see :meth:`event_log`.
    dt_changes : list of (time, old dt, new dt)
    """

    def __init__(self, model: BreakageModel):
        self.model = model
        self.rng = (model.seed if isinstance(model.seed, np.random.Generator)
                    else np.random.default_rng(model.seed))
        self.fines_mass = 0.0
        self.fines_momentum = np.zeros(3)
        self.initial_mass = math.nan
        self.events: dict[str, list] = {name: [] for name in _EVENT_FIELDS}
        self.events["position"] = []
        self.events["angular_momentum_change"] = []
        self.fragment_diameters: list[np.ndarray] = []
        self.fragment_ids: list[np.ndarray] = []
        self.dt_changes: list[tuple[float, float, float]] = []
        self.series: dict[str, list] = {"time": [], "n_broken": [], "fines_mass": []}
        self.event_seconds = 0.0  # wall time spent handling break events
        #: Wall seconds of :attr:`event_seconds` per phase (module docstring), this process.
        self.phase_seconds: dict[str, float] = dict.fromkeys(PHASES, 0.0)
        self.sim = None

    # ---------------------------------------------------------------- set-up
    def draw_strengths(self, diameters) -> np.ndarray:
        """Strengths (N) for particles of ``diameters`` (m) from the model's sampler."""
        d = np.asarray(diameters, dtype=float)
        if d.size == 0:
            return np.zeros(0)
        s = np.asarray(self.model.strength.sample(
            self.rng, d.size, d if self.model.size_scaling else None), dtype=float)
        if s.shape != d.shape:
            raise DemInputError(f"strength sampler returned shape {s.shape}, expected {d.shape}")
        return s

    def attach(self, sim, assign_strengths: bool = True) -> BreakageHandler:
        """Install on ``sim``: strengths for the present particles (unless
        ``assign_strengths`` is False: keep theirs), the break test on with the model's
        criterion, ``sim.break_handler = self``, the fatigue event if any. Returns self."""
        p = sim.particles
        n = p.n
        if assign_strengths:
            order = np.argsort(p.id[:n], kind="stable")  # draws in id order: deterministic
            s = self.draw_strengths(2.0 * p.radius[:n][order])
            p.strength[order] = s
        sim.break_criterion = self.model.criterion
        sim.iparams[K.I_BREAK_MODE] = BREAK_CRITERIA[self.model.criterion]
        sim.break_handler = self
        self.initial_mass = float(np.sum(p.mass[:n]))
        self.sim = sim
        self.schedule_fatigue(sim)
        return self

    def schedule_fatigue(self, sim) -> None:
        """(Re)start the periodic fatigue event (no-op without a fatigue law); call it again
        if the simulation's scheduler is replaced."""
        if self.model.fatigue is not None:
            sim.schedule(sim.time + self.model.fatigue_interval, self._fatigue_event,
                         CONTROL, "fatigue")

    # ---------------------------------------------------------------- bookkeeping
    @property
    def n_broken(self) -> int:
        """Number of break events handled so far (one per broken parent)."""
        return len(self.events["time"])

    def mass_balance(self, sim=None) -> dict:
        """Initial mass, particle mass, fines mass and the relative error (floats)."""
        sim = sim or self.sim
        m = float(np.sum(sim.particles.mass[: sim.particles.n]))
        total = m + self.fines_mass
        return {"initial_mass": self.initial_mass, "particle_mass": m,
                "fines_mass": self.fines_mass, "total_mass": total,
                "relative_error": (total - self.initial_mass) / self.initial_mass}

    def total_momentum(self, sim=None) -> np.ndarray:
        """Particles' plus fines reservoir's linear momentum (kg m/s), shape (3,)."""
        sim = sim or self.sim
        return _momentum(sim.particles) + self.fines_momentum

    def record(self, sim) -> None:
        """Output callback (``sim.add_output(dt, callback=handler.record)``): time series of
        the broken count and fines mass."""
        self.series["time"].append(sim.time)
        self.series["n_broken"].append(self.n_broken)
        self.series["fines_mass"].append(self.fines_mass)

    # ---------------------------------------------------------------- events
    def _fatigue_event(self, event) -> None:
        sim = self.sim
        p = sim.particles
        n = p.n
        if sim.iparams[K.I_FORCES_VALID] == 0:
            sim._call_kernel(0)
        force = p.max_normal_force[:n]
        finite = np.isfinite(p.strength[:n])
        if np.any(finite):
            damage, _broken = self.model.fatigue.apply(force[finite], p.strength[:n][finite],
                                                       p.damage[:n][finite])
            p.damage[np.flatnonzero(finite)] = np.minimum(damage, 1.0)
        sim.schedule(event.time + self.model.fatigue_interval, self._fatigue_event, CONTROL,
                     "fatigue")

    def __call__(self, sim, indices) -> None:
        """Handle the break of particles ``indices`` (array indices at the event)."""
        t_start = time.perf_counter()
        p = sim.particles
        indices = np.asarray(indices, dtype=np.int64)
        ids = np.sort(p.id[indices])
        mode = BREAK_CRITERIA[self.model.criterion]
        # the criterion value of each parent, read before anything changes
        crit = {}
        for i in indices:
            if mode == 1:
                crit[int(p.id[i])] = float(p.max_normal_force[i])
            else:
                nn = int(p.n_normal[i])
                crit[int(p.id[i])] = float(p.sum_normal_force[i] / nn) if nn else 0.0
        for pid in ids:
            hit = np.flatnonzero(p.id[: p.n] == pid)
            if hit.size != 1:
                raise DemInputError(f"break of particle id {pid}: not present")
            self._break_one(sim, int(hit[0]), crit[int(pid)])
        self.event_seconds += time.perf_counter() - t_start

    def _break_one(self, sim, i: int, break_force: float) -> None:
        p = sim.particles
        model = self.model
        t = sim.time
        pid = int(p.id[i])
        radius = float(p.radius[i])
        mass = float(p.mass[i])
        xp = p.x[i].copy()
        vp = p.v[i].copy()
        wp = p.omega[i].copy()
        family = int(p.family[i])
        generation = int(p.generation[i])
        strength = float(p.strength[i])
        damage = float(p.damage[i])
        lap = _Laps(self.phase_seconds)
        ke_before = sim.kinetic_energy()
        elastic_before = contact_energy(sim, [i])
        momentum_before = self.total_momentum(sim)
        lap("energy")

        diameters, fines_volume = model.fragments.fragments(self.rng, 2.0 * radius, model.d_min)
        diameters = np.asarray(diameters, dtype=float).ravel()
        if diameters.size and diameters.min() < model.d_min * (1.0 - 1e-12):
            raise DemInputError(f"fragment sampler returned a fragment of {diameters.min():.4g} "
                                f"m < d_min = {model.d_min:.4g} m")
        lap("sampling")
        density = mass / (4.0 / 3.0 * math.pi * radius**3)
        placed = place_fragments(self.rng, xp, radius, vp, wp, density, diameters,
                                 float(fines_volume), iterations=model.placement_iterations)
        lap("placement")
        k = placed.n_fragments
        frag_mass = np.array(placed.masses)
        new_family = family if family >= 0 else pid
        positions = np.array(placed.positions)
        n_moved = 0
        if k and math.isfinite(model.release_speed):
            n_moved = limit_release(sim, i, family, xp, positions, np.asarray(placed.radii),
                                    frag_mass, model.release_speed)
        lap("release")
        fines_mass = mass - float(frag_mass.sum())
        if fines_mass < 0.0:  # rounding only (volume balance checked by place_fragments)
            frag_mass *= mass / float(frag_mass.sum())
            fines_mass = 0.0
        # fragments' velocities: momentum exactly (m_p - m_fines) v_p, to rounding
        vel = np.array(placed.velocities)
        if k:
            vel -= ((frag_mass @ vel) - (mass - fines_mass) * vp) / (mass - fines_mass)

        # time step for the new smallest particle
        if k:
            r_min = min(float(placed.radii.min()), float(p.radius[: p.n].min()))
            t_r = rayleigh_time(r_min, sim.contact.particle)
            if sim.dt > model.max_rayleigh_fraction * t_r * (1.0 + 1e-12):
                new_dt = model.rayleigh_fraction * t_r
                self.dt_changes.append((t, sim.dt, new_dt))
                sim.set_dt(new_dt)

        lap("other")
        d_frag = np.asarray(placed.radii) * 2.0
        strengths = (self.draw_strengths(d_frag) if model.secondary else np.full(k, np.inf))
        if model.secondary and model.fragment_size_exponent:
            strengths = strengths * (d_frag / (2.0 * radius)) ** model.fragment_size_exponent
        sim.remove_particles([i])
        new_ids = np.zeros(0, dtype=np.int64)
        if k:
            idx = sim.add_particles(positions, placed.radii, mass=frag_mass, v=vel,
                                    omega=placed.angular_velocities, strength=strengths,
                                    generation=generation + 1,
                                    family=np.full(k, new_family, dtype=np.int64))
            new_ids = p.id[idx].copy()
        lap("insertion")
        if k:
            elastic_after = contact_energy(sim, idx)
            ke_frag = fragments_kinetic_energy(frag_mass, vel, placed.radii, wp)
        else:
            elastic_after = 0.0
            ke_frag = 0.0
        self.fines_mass += fines_mass
        self.fines_momentum = self.fines_momentum + fines_mass * vp
        fines_ke = 0.5 * fines_mass * float(vp @ vp)
        ke_after = sim.kinetic_energy() + fines_ke
        momentum_after = self.total_momentum(sim)
        scale = max(mass * float(np.linalg.norm(vp)), 1e-300)
        if np.linalg.norm(momentum_after - momentum_before) > 1e-9 * max(
                scale, float(np.linalg.norm(momentum_before))):  # pragma: no cover - guard
            raise DemInputError(f"break of particle {pid}: momentum not conserved")
        lap("energy")

        ev = self.events
        for name, value in (("time", t), ("parent_id", pid), ("parent_generation", generation),
                            ("parent_diameter", 2.0 * radius), ("parent_mass", mass),
                            ("break_force", break_force),
                            ("parent_strength", strength * (1.0 - damage)),
                            ("parent_damage", damage), ("n_fragments", k),
                            ("fines_mass", fines_mass), ("kinetic_energy_before", ke_before),
                            ("kinetic_energy_after", ke_after),
                            ("parent_kinetic_energy", placed.kinetic_energy_before),
                            ("fragments_kinetic_energy", ke_frag + fines_ke),
                            ("elastic_energy_before", elastic_before),
                            ("elastic_energy_after", elastic_after),
                            ("max_sibling_overlap", placed.max_sibling_overlap),
                            ("n_fragments_moved", n_moved),
                            ("dt", sim.dt)):
            ev[name].append(value)
        ev["position"].append(xp)
        ev["angular_momentum_change"].append(np.array(placed.angular_momentum_change))
        self.fragment_diameters.append(2.0 * np.asarray(placed.radii))
        self.fragment_ids.append(new_ids)
        lap("other")

    # ---------------------------------------------------------------- output
    def all_fragment_diameters(self) -> tuple[np.ndarray, np.ndarray]:
        """Flat fragment diameters (m) of all events and offsets (n_events + 1,)."""
        counts = np.array([d.size for d in self.fragment_diameters], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        flat = (np.concatenate(self.fragment_diameters) if self.fragment_diameters
                else np.zeros(0))
        return flat, offsets

    def dataset_vars(self) -> dict:
        """The event log as (dims, values, attrs) tuples on dims ``event``, ``fragment``
        (flat, ragged through ``fragment_offset``) and ``event_edge``."""
        ev = self.events
        ne = self.n_broken
        flat, offsets = self.all_fragment_diameters()
        ids = np.concatenate(self.fragment_ids) if self.fragment_ids else np.zeros(0, np.int64)

        def col(name, dtype=float):
            return np.asarray(ev[name], dtype=dtype).reshape(ne)

        spec = {
            "event_time": (col("time"), "s", "time of the break event"),
            "parent_id": (col("parent_id", np.int64), "1", "id of the broken particle"),
            "parent_generation": (col("parent_generation", np.int64), "1",
                                  "breakage generation of the parent (0 = original)"),
            "parent_diameter": (col("parent_diameter"), "m", "diameter of the parent"),
            "parent_mass": (col("parent_mass"), "kg", "mass of the parent"),
            "break_force": (col("break_force"), "N", "criterion force at the break step "
                            f"({self.model.criterion} normal contact force)"),
            "parent_strength": (col("parent_strength"), "N",
                                "effective strength S (1 - D) of the parent"),
            "parent_damage": (col("parent_damage"), "1", "damage D of the parent"),
            "n_fragments": (col("n_fragments", np.int64), "1",
                            "number of fragments (>= d_min) inserted"),
            "fines_mass": (col("fines_mass"), "kg", "mass sent to the fines reservoir"),
            "kinetic_energy_before": (col("kinetic_energy_before"), "J",
                                      "kinetic energy of all particles just before the event"),
            "kinetic_energy_after": (col("kinetic_energy_after"), "J",
                                     "kinetic energy of all particles plus the fines' share "
                                     "just after the event"),
            "parent_kinetic_energy": (col("parent_kinetic_energy"), "J",
                                      "kinetic energy of the parent"),
            "fragments_kinetic_energy": (col("fragments_kinetic_energy"), "J",
                                         "kinetic energy of its fragments plus fines"),
            "elastic_energy_before": (col("elastic_energy_before"), "J",
                                      "Hertz energy in the parent's contacts"),
            "elastic_energy_after": (col("elastic_energy_after"), "J",
                                     "Hertz energy in the fragments' contacts"),
            "max_sibling_overlap": (col("max_sibling_overlap"), "1",
                                    "largest sibling overlap / smaller radius"),
            "n_fragments_moved": (col("n_fragments_moved", np.int64), "1",
                                  "fragments moved inwards to bound their release speed"),
            "event_dt": (col("dt"), "s", "time step after the event"),
        }
        out = {name: (("event",), v, {"units": u, "long_name": ln})
               for name, (v, u, ln) in spec.items()}
        out["event_position"] = (("event", "xyz"), np.asarray(ev["position"]).reshape(ne, 3),
                                 {"units": "m", "long_name": "parent centre at the event"})
        out["angular_momentum_change"] = (
            ("event", "xyz"), np.asarray(ev["angular_momentum_change"]).reshape(ne, 3),
            {"units": "kg m2 s-1", "long_name": "fragments' minus parent's angular momentum "
                                                 "about the parent centre"})
        out["fragment_diameters"] = (("fragment",), flat,
                                     {"units": "m", "long_name": "fragment diameters, event "
                                      "e owns fragment_offset[e]:fragment_offset[e+1]"})
        out["fragment_id"] = (("fragment",), ids, {"units": "1", "long_name": "fragment id"})
        out["fragment_offset"] = (("event_edge",), offsets,
                                  {"units": "1", "long_name": "start of each event's fragments "
                                   "in fragment_diameters (n_event + 1 edges)"})
        return out

    def dataset_attrs(self) -> dict:
        """Scalars for the result attributes: totals and the model's parameters."""
        a = {"n_broken": self.n_broken, "fines_mass_total_kg": self.fines_mass,
             "breakage_event_seconds": self.event_seconds,
             "initial_mass_kg": self.initial_mass, "n_dt_changes": len(self.dt_changes)}
        a.update(self.model.attrs())
        return a

    def add_to_results(self, series: dict, extra: dict, attrs: dict) -> None:
        """Add ``n_broken`` and ``fines_mass`` to a scenario's time series (the last
        ``len(series["time"])`` records of :meth:`record`), the event log to its extra
        variables and the totals and parameters to its attrs (see :mod:`dem.results`)."""
        from dem.results import TIME_SERIES

        n = len(series["time"])
        for name in ("n_broken", "fines_mass"):
            values = np.asarray(self.series[name][-n:] if n else [])
            if values.size != n:
                raise DemInputError("handler.record was not called at every output")
            series[name] = (values,) + TIME_SERIES[name]
        extra.update(self.dataset_vars())
        extra["fines_mass_total"] = ((), self.fines_mass, {
            "units": "kg", "long_name": "mass in the fines reservoir (pan of the sieve "
                                        "analysis)"})
        extra["initial_mass"] = ((), self.initial_mass, {
            "units": "kg", "long_name": "particle mass when breakage was attached"})
        attrs.update(self.dataset_attrs())

    def event_log(self):
        """The event log as an xarray Dataset (dims ``event``, ``fragment``, ``event_edge``),
        with ``fines_mass_total`` and ``initial_mass`` scalars."""
        import xarray as xr

        ds = xr.Dataset(self.dataset_vars())
        ds["fines_mass_total"] = ((), self.fines_mass,
                                  {"units": "kg", "long_name": "mass in the fines reservoir"})
        ds["initial_mass"] = ((), self.initial_mass,
                              {"units": "kg", "long_name": "particle mass at the start"})
        ds.attrs = {k: v for k, v in self.dataset_attrs().items()}
        return ds


# ------------------------------------------------------------------------------ single break
def crush_until_break(model: BreakageModel, diameter: float, contact=None, speed: float = 0.05,
                      dt: float | None = None, gap: float = 1.0e-5, after: float = 5.0e-5,
                      max_travel: float | None = None, gravity: float = 9.81) -> dict:
    """One sphere on a fixed base under a platen descending at ``speed`` until it breaks
    (paper Fig 7-9 set-up); the run stops ``after`` seconds past the first (primary) break.

    Parameters
    ----------
    model : BreakageModel
        Its seed drives the strength, the fragments and their placement.
    diameter : float
        Parent diameter (m).
    contact : dem.contact.ContactModel, optional
        Particle material (E, nu, density) and walls; default peppercorn on steel.
    speed, gap, after : float
        Platen speed (m/s), initial gap above the sphere (m), time run after the break (s).
    dt : float, optional
        Initial time step; default 0.2 x the parent's Rayleigh time (the handler reduces it
        for the fragments).
    max_travel : float, optional
        Platen travel (m) after which the run ends unbroken; default 0.5 x diameter.

    Returns
    -------
    dict
        ``handler``, ``sim``, ``strength`` (N, drawn), ``broken`` (bool), ``break_time`` (s),
        ``dt_at_break`` (s, the step that broke it), ``break_force`` (criterion force, N),
        ``platen_force_at_break`` (N, force on the
        platen in the break step), ``break_displacement`` (platen travel after geometric
        first contact, m),
        ``diameters``/``masses`` of the particles at the end and ``fines_mass`` (kg),
        ``kinetic_energy_at_break`` and ``max_kinetic_energy_after`` (J, largest total kinetic
        energy sampled 50 times in the window ``after`` the break).
    """
    from dem.contact import ContactModel
    from dem.particles import Particles
    from dem.simulation import Simulation
    from dem.walls import floor, platen

    contact = contact or ContactModel()
    r = 0.5 * float(diameter)
    p = Particles(16)
    p.add([[0.0, 0.0, r]], r, density=contact.particle.density)
    if dt is None:
        dt = 0.2 * rayleigh_time(r, contact.particle)
    box = np.array([[-3 * diameter, -3 * diameter, -diameter],
                    [3 * diameter, 3 * diameter, 3 * diameter]])
    sim = Simulation(p, [floor(0.0, "base"), platen(diameter + gap, speed, "platen")], contact,
                     dt=dt, gravity=(0.0, 0.0, -gravity), box=box)
    handler = BreakageHandler(model).attach(sim)
    info = {"handler": handler, "sim": sim, "strength": float(p.strength[0]), "broken": False,
            "break_time": math.nan, "break_force": math.nan,
            "platen_force_at_break": math.nan, "break_displacement": math.nan}
    k_platen = sim.wall_index("platen")

    def on_break(s, indices):
        if not info["broken"]:
            info["broken"] = True
            info["break_time"] = s.time
            info["dt_at_break"] = s.dt
            info["platen_force_at_break"] = float(s.wall_force[k_platen, 2])
            info["break_displacement"] = float(diameter + gap - s.wall_geom[k_platen, 2]) - gap
            s.schedule(s.time + after, lambda ev: s.stop(), CONTROL, "stop after break")
            info["kinetic_energy_at_break"] = s.kinetic_energy()
            info["max_kinetic_energy_after"] = 0.0
            t_break = s.time

            def watch(ev):  # largest kinetic energy in the window after the break
                info["max_kinetic_energy_after"] = max(info["max_kinetic_energy_after"],
                                                       s.kinetic_energy())
                if ev.time + watch_every < t_break + after:
                    s.schedule(ev.time + watch_every, watch, CONTROL, "watch")

            s.schedule(s.time + watch_every, watch, CONTROL, "watch")
        handler(s, indices)
        if info["break_force"] != info["break_force"]:
            info["break_force"] = float(handler.events["break_force"][0])

    sim.break_handler = on_break
    watch_every = after / 50.0
    travel = 0.5 * diameter if max_travel is None else max_travel
    sim.run((gap + travel) / speed)
    n = p.n
    info["diameters"] = 2.0 * p.radius[:n].copy()
    info["masses"] = p.mass[:n].copy()
    info["fines_mass"] = handler.fines_mass
    return info

