"""Impact scenario: spheres shot at a flat target plate, once or repeatedly, with break events.

Set-up
------
The target is the plane ``z = 0`` (a :class:`~dem.walls.Plane` named ``"target"``, the
contact model's wall material). The particles sit on a square lattice in ``x, y`` (pitch
``spacing`` x the largest diameter, so they never meet in flight), their lowest points
``gap`` x the largest diameter above the plate, all with the velocity
``(v cos theta, 0, -v sin theta)``: speed ``v``, angle ``theta`` from the surface
(90 degrees = normal impact). Gravity is off (a microsecond contact). One *impact* runs
from the shot until no particle touches anything for ``quiet_steps`` steps. Repeated
impacts: every particle present at the end of impact ``j`` (survivors and fragments) is
laid out and shot again, as in a multi-pass impact tester.

Break events
------------
The engine's own break test: a particle breaks at the step its largest normal contact force
reaches ``strength x (1 - damage)`` (:mod:`dem.kernel`, the paper's criterion). The DEM
resolves the collision, so the contact force *is* the load: with an elastic contact
(restitution 1) its peak is the Hertz equivalent force of
:class:`multiscale.comminution.equivalence.Equivalence` (checked in
``tests/test_dem_impact.py``), with damping it peaks somewhat lower. Testing the contact force
keeps one criterion for compression and impact and lets fragments break again on their own
contacts; the equivalence function is what the PBM and the fits use where there is no contact
to resolve. Fragments come from the breakage model's fragment sampler
(:class:`dem.breakage.BreakageHandler`), fines below ``d_min`` are kept in its reservoir.

Fatigue (optional): after every impact a damage law ``fatigue.apply(peak_force, strength,
damage)`` (e.g. ``multiscale.comminution.fatigue.FatigueLaw``) runs once per particle with
the peak contact force it had in that impact: one load event per impact, the event the law is
written for. (The handler's own periodic fatigue must then be off.)
"""

from __future__ import annotations

import math

import numpy as np

from dem.breakage import BreakageHandler, BreakageModel
from dem.contact import ContactModel
from dem.errors import DemInputError
from dem.events import CONTROL
from dem.material import rayleigh_time
from dem.particles import Particles
from dem.simulation import Simulation
from dem.walls import floor

__all__ = ["impact"]

#: Default time step as a fraction of the Rayleigh time of the smallest particle: about 45
#: steps per Hertz contact of a 50 um glass sphere at 100-200 m/s.
IMPACT_RAYLEIGH_FRACTION = 0.05


def _layout(diameters: np.ndarray, spacing: float, gap: float) -> np.ndarray:
    """Lattice positions (n, 3): pitch ``spacing`` d_max, lowest points ``gap`` d_max up."""
    n, d_max = diameters.size, float(diameters.max())
    side = int(math.ceil(math.sqrt(n)))
    i = np.arange(n)
    pitch = spacing * d_max
    x = np.column_stack([(i % side) * pitch, (i // side) * pitch, 0.5 * diameters
                         + gap * d_max])
    return x


class _ImpactRecorder:
    """Per-step peak contact force by particle id, and the end-of-impact test."""

    def __init__(self, sim: Simulation, quiet_steps: int, max_steps: int):
        self.sim, self.quiet_steps, self.max_steps = sim, quiet_steps, max_steps
        self.peak = np.zeros(0)
        self.touched = False
        self.quiet = 0
        self.steps = 0

    def start(self) -> None:
        self.peak[:] = 0.0
        self.touched, self.quiet, self.steps = False, 0, 0
        self.sim.schedule(self.sim.time + self.sim.dt, self.step, CONTROL, "impact-probe")

    def step(self, event) -> None:
        p = self.sim.particles
        n = p.n
        ids = p.id[:n]
        if ids.max() >= self.peak.size:
            self.peak = np.concatenate([self.peak, np.zeros(2 * int(ids.max()) + 2
                                                            - self.peak.size)])
        f = np.where(np.isfinite(p.max_normal_force[:n]), p.max_normal_force[:n], 0.0)
        np.maximum.at(self.peak, ids, f)
        contacts = bool(np.any(f > 0.0))
        self.touched |= contacts
        self.quiet = 0 if contacts else self.quiet + 1
        self.steps += 1
        if (self.touched and self.quiet >= self.quiet_steps) or self.steps >= self.max_steps:
            self.sim.stop()
            return
        self.sim.schedule(event.time + self.sim.dt, self.step, CONTROL, "impact-probe")


def impact(diameters, speed: float, angle: float = math.pi / 2, *,
           contact: ContactModel | None = None, breakage: BreakageModel | None = None,
           fatigue=None, n_impacts: int = 1, spacing: float = 3.0, gap: float = 0.05,
           dt: float | None = None, quiet_steps: int = 20, max_steps: int = 200_000,
           strength=math.inf):
    """Shoot spheres at a target plate ``n_impacts`` times; returns an xarray Dataset.

    Parameters
    ----------
    diameters : array_like, shape (n,)
        Sphere diameters (m).
    speed : float
        Impact speed (m/s).
    angle : float
        Angle from the surface (rad), in [5 degrees, pi/2].
    contact : ContactModel
        Particle and target materials, restitution and friction (``wall`` = the target).
    breakage : BreakageModel, optional
        Strengths and fragments; None = no breakage (``strength`` applies, default inf).
    fatigue : object, optional
        ``apply(force, strength, damage) -> (damage, broken)``, applied once per impact.
    n_impacts : int
        Impacts of every particle present (>= 1).
    spacing, gap : float
        Lattice pitch and starting height, in largest diameters.
    dt : float, optional
        Time step (s); default 0.05 x the Rayleigh time of the smallest particle.
    quiet_steps, max_steps : int
        An impact ends after ``quiet_steps`` steps without any contact; ``max_steps`` caps it
        (``impact_complete`` is then 0).

    Returns
    -------
    xarray.Dataset
        On ``impact`` (k): ``n_particles``, ``n_broken`` (cumulative), ``particle_mass``,
        ``fines_mass_cumulative`` (kg), ``impact_complete``, ``max_peak_force`` (N); on
        ``shot_particle`` (n, the particles of the first shot): ``first_peak_force`` (N),
        ``shot_diameter`` (m); the final particles on ``particle``; the event log when
        ``breakage`` is given; attrs with every parameter.
    """
    import xarray as xr

    from dem.results import _attr_value, particle_dataset_vars

    d = np.asarray(diameters, dtype=float).ravel()
    if d.size == 0 or np.any(~np.isfinite(d)) or np.any(d <= 0):
        raise DemInputError("diameters must be a non-empty array of finite values > 0 m")
    if not (math.isfinite(speed) and speed > 0):
        raise DemInputError(f"impact speed must be > 0 m/s, got {speed}")
    if not (math.radians(5.0) - 1e-12 <= angle <= math.pi / 2 + 1e-12):
        raise DemInputError(f"impact angle must be in [5 deg, 90 deg] from the surface, got "
                            f"{math.degrees(angle):.3g} deg")
    if int(n_impacts) != n_impacts or n_impacts < 1:
        raise DemInputError(f"n_impacts must be a positive integer, got {n_impacts}")
    if breakage is not None and breakage.fatigue is not None:
        raise DemInputError("pass the fatigue law to impact(fatigue=...), not to the "
                            "BreakageModel: an impact is one load event")
    if fatigue is not None and not hasattr(fatigue, "apply"):
        raise DemInputError("fatigue must have apply(force, strength, damage)")
    contact = contact or ContactModel()
    velocity = np.array([speed * math.cos(angle), 0.0, -speed * math.sin(angle)])
    p = Particles(max(16, 4 * d.size))
    p.add(_layout(d, spacing, gap), 0.5 * d, density=contact.particle.density,
          v=np.tile(velocity, (d.size, 1)), strength=strength)
    if dt is None:
        dt = IMPACT_RAYLEIGH_FRACTION * rayleigh_time(0.5 * float(d.min()), contact.particle)
    span = np.array([[-20.0, -20.0, -2.0], [20.0, 20.0, 20.0]]) * float(d.max())
    x0 = p.view("x")
    box = np.array([x0.min(axis=0), x0.max(axis=0)]) + span
    sim = Simulation(p, [floor(0.0, "target")], contact, dt=dt, gravity=(0.0, 0.0, 0.0),
                     box=box, speed_limit=4.0 * speed,
                     break_criterion=None if breakage is None and math.isinf(strength)
                     else "max")
    handler = BreakageHandler(breakage).attach(sim) if breakage is not None else None
    rec = _ImpactRecorder(sim, quiet_steps, max_steps)
    rows: dict[str, list] = {k: [] for k in ("n_particles", "n_broken", "particle_mass",
                                             "fines_mass_cumulative", "impact_complete",
                                             "max_peak_force")}
    first_peak = None
    for j in range(int(n_impacts)):
        if j > 0:
            n = p.n
            p.x[:n] = _layout(2.0 * p.radius[:n], spacing, gap)
            p.v[:n] = velocity
            p.omega[:n] = 0.0
            lo, hi = p.x[:n].min(axis=0), p.x[:n].max(axis=0)
            sim.box = np.array([lo, hi]) + span
            sim._particles_changed()
        rec.start()
        sim.run(math.inf, progress=False)
        n = p.n
        ids = p.id[:n]
        peak = rec.peak[ids]
        if first_peak is None:
            first_peak = rec.peak[: d.size].copy()
        if fatigue is not None:
            finite = np.isfinite(p.strength[:n])
            damage, _ = fatigue.apply(peak[finite], p.strength[:n][finite], p.damage[:n][finite])
            p.damage[np.flatnonzero(finite)] = np.minimum(damage, 1.0)
        rows["n_particles"].append(n)
        rows["n_broken"].append(handler.n_broken if handler else 0)
        rows["particle_mass"].append(float(np.sum(p.mass[:n])))
        rows["fines_mass_cumulative"].append(handler.fines_mass if handler else 0.0)
        rows["impact_complete"].append(int(rec.steps < max_steps))
        rows["max_peak_force"].append(float(peak.max()) if peak.size else 0.0)
    units = {"n_particles": ("1", "particles after the impact"),
             "n_broken": ("1", "break events so far"),
             "particle_mass": ("kg", "mass of the simulated particles after the impact"),
             "fines_mass_cumulative": ("kg", "mass below d_min so far (fines reservoir)"),
             "impact_complete": ("1", "1 = the impact ended (no contact for quiet_steps)"),
             "max_peak_force": ("N", "largest contact force of any particle in the impact")}
    data = {k: ("impact", np.asarray(v), {"units": units[k][0], "long_name": units[k][1]})
            for k, v in rows.items()}
    data["first_peak_force"] = ("shot_particle", first_peak, {
        "units": "N", "long_name": "peak contact force of each shot particle, first impact"})
    data["shot_diameter"] = ("shot_particle", d, {"units": "m", "long_name":
                                                  "diameter of each shot particle"})
    data.update(particle_dataset_vars(p))
    attrs = {"scenario": "impact", "impact_speed_m_s": float(speed),
             "impact_angle_rad": float(angle), "n_impacts": int(n_impacts),
             "spacing_d_max": spacing, "gap_d_max": gap, "dt_s": sim.dt,
             "rayleigh_time_s": sim.rayleigh_time, "fatigue": repr(fatigue),
             "initial_mass_kg": float(np.sum(math.pi / 6.0 * contact.particle.density * d**3))}
    attrs.update(contact.attrs())
    if handler is not None:
        data.update(handler.dataset_vars())
        attrs.update(handler.dataset_attrs())
    ds = xr.Dataset(data, coords={"impact": ("impact", np.arange(1, int(n_impacts) + 1))})
    ds.attrs = {k: _attr_value(v) for k, v in attrs.items()}
    return ds
