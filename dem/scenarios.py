"""The paper's two set-ups as ready-made runs.

* :func:`single_particle` - one sphere resting on a fixed wall under a descending platen
  (paper Fig 7); returns the force-displacement curve beside the analytical Hertz curve.
* :func:`bed` - N spheres inserted without overlap in the upper cylinder, settled under gravity
  until a kinetic-energy criterion holds, then compressed by the platen a given distance after
  first contact (paper Figs 10-12, the bulk test). :func:`compress_packing` compresses a given
  packing (e.g. the LIGGGHTS one, :func:`load_packing`) the same way.

Both return an xarray Dataset (see :mod:`dem.results`) whose attrs hold the seed and every
parameter, including the ASSUMED friction coefficient and density.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from dem.contact import ContactModel
from dem.errors import DemInputError
from dem.material import effective_modulus
from dem.particles import Particles
from dem.results import TIME_SERIES, build_dataset
from dem.simulation import PARTICLES_PER_THREAD, Simulation
from dem.walls import Cylinder, floor, platen

#: Default platen speed (m/s). The experiment's 1 mm/min is impractical in DEM; 0.05 m/s is
#: quasi-static for this bed (halving it changes the force at 5 mm by a few per cent, within the
#: bed's own spread, see tests/test_dem_bed.py).
DEFAULT_SPEED = 0.05


def hertz_two_contact_force(displacement, diameter, contact: ContactModel):
    """Analytical force of a sphere squeezed between two identical walls, F = 4/3 E* sqrt(R)
    (s/2)^1.5 for platen displacement s (each contact takes s/2), Eq 9."""
    e_star = effective_modulus(contact.particle, contact.wall)
    s = np.clip(np.asarray(displacement, dtype=float), 0.0, None)
    return 4.0 / 3.0 * e_star * math.sqrt(diameter / 2.0) * (s / 2.0) ** 1.5


def _attrs(contact: ContactModel, sim: Simulation, **params) -> dict:
    a = {"dt_s": sim.dt, "skin_m": sim.skin, "gravity_m_s2": float(-sim.fparams[3]),
         "rayleigh_time_s": sim.rayleigh_time,
         "break_criterion": str(sim.break_criterion)}
    a.update(contact.attrs())
    a.update(params)
    return a


def _series(sim: Simulation, platen_name="platen", base_name="base", t0=0.0, z0=None):
    r = sim.records
    t = np.asarray(r["time"])
    keep = t >= t0 - 0.5 * sim.dt
    pz = np.asarray(r[f"{platen_name}_position"])[keep, 2]
    z_start = pz[0] if z0 is None else z0
    out = {"time": t[keep]}
    out["platen_displacement"] = (z_start - pz,) + TIME_SERIES["platen_displacement"]
    out["platen_force"] = (np.asarray(r[f"{platen_name}_force_mean"])[keep, 2],) \
        + TIME_SERIES["platen_force"]
    out["platen_force_instant"] = (np.asarray(r[f"{platen_name}_force"])[keep, 2],) \
        + TIME_SERIES["platen_force_instant"]
    out["base_force"] = (-np.asarray(r[f"{base_name}_force_mean"])[keep, 2],) \
        + TIME_SERIES["base_force"]
    out["kinetic_energy"] = (np.asarray(r["kinetic_energy"])[keep],) \
        + TIME_SERIES["kinetic_energy"]
    out["n_particles"] = (np.asarray(r["n_particles"])[keep],) + TIME_SERIES["n_particles"]
    return out


def single_particle(diameter: float = 4.3e-3, speed: float = DEFAULT_SPEED,
                    travel: float = 1.0e-3, gap: float = 1.0e-5,
                    contact: ContactModel | None = None, dt: float = 2.0e-6,
                    gravity: float = 9.81, output_every: int = 10,
                    strength: float = math.inf, progress: bool | None = None,
                    breakage=None):
    """One sphere on a fixed base (z = 0) under a platen descending at ``speed``.

    The platen starts ``gap`` above the sphere top and travels ``gap + travel``. Returns a
    Dataset with the time series of :func:`bed` plus ``displacement`` (platen travel after
    geometric first contact, m) and ``hertz_force`` (analytical two-contact Hertz, N).
    ``breakage``: a :class:`dem.breakage.BreakageModel` (its strength replaces ``strength``);
    the Dataset then also holds the event log and the ``n_broken``/``fines_mass`` series.
    """
    contact = contact or ContactModel()
    if not (diameter > 0 and speed > 0 and travel > 0 and gap >= 0):
        raise DemInputError("diameter, speed, travel must be > 0 and gap >= 0")
    p = Particles(4)
    r = diameter / 2.0
    p.add([[0.0, 0.0, r]], r, density=contact.particle.density, strength=strength)
    walls = [floor(0.0, "base"), platen(diameter + gap, speed, "platen")]
    box = np.array([[-3 * diameter, -3 * diameter, -diameter], [3 * diameter, 3 * diameter,
                                                                 3 * diameter]])
    sim = Simulation(p, walls, contact, dt=dt, gravity=(0.0, 0.0, -gravity), box=box,
                     break_criterion=None if math.isinf(strength) else "max")
    handler = _attach_breakage(sim, breakage)
    sim.add_output(output_every * dt, callback=handler.record if handler else None)
    sim.run((gap + travel) / speed + 0.5 * dt, progress=progress)
    s = _series(sim)
    disp = s["platen_displacement"][0] - gap
    s["platen_force"] = (s["platen_force_instant"][0],) + TIME_SERIES["platen_force_instant"]
    extra = {
        "displacement": (("time",), disp, {"units": "m", "long_name":
                                           "platen displacement after geometric first contact"}),
        "hertz_force": (("time",), hertz_two_contact_force(disp, diameter, contact),
                        {"units": "N", "long_name": "analytical Hertz force, two contacts"}),
    }
    attrs = _attrs(contact, sim, scenario="single_particle", diameter_m=diameter,
                   platen_speed_m_s=speed, travel_m=travel, gap_m=gap)
    if handler:
        handler.add_to_results(s, extra, attrs)
    return build_dataset(s, p, attrs, extra)


def _attach_breakage(sim: Simulation, breakage):
    """A :class:`dem.breakage.BreakageHandler` attached to ``sim`` (None without a model)."""
    if breakage is None:
        return None
    from dem.breakage import BreakageHandler

    return BreakageHandler(breakage).attach(sim)


# ---------------------------------------------------------------------------- bed


def bed_diameters(rng: np.random.Generator, n: int, d_min: float, d_max: float,
                  distribution: str = "bins", n_bins: int = 6) -> np.ndarray:
    """Particle diameters (m) over [d_min, d_max] (paper Fig 11: 3.34-5.15 mm).

    ``"bins"``: the midpoints of ``n_bins`` equal bins with equal number fractions, in random
    order (as the LIGGGHTS reference); ``"uniform"``: uniform in diameter.
    """
    if not (0 < d_min <= d_max) or n < 1:
        raise DemInputError("need 0 < d_min <= d_max and n >= 1")
    if distribution == "bins":
        edges = np.linspace(d_min, d_max, n_bins + 1)
        mids = 0.5 * (edges[:-1] + edges[1:])
        return mids[rng.integers(0, n_bins, size=n)]
    if distribution == "uniform":
        return rng.uniform(d_min, d_max, size=n)
    raise DemInputError(f"unknown size distribution {distribution!r}")


def insert_without_overlap(rng: np.random.Generator, diameters: np.ndarray,
                           cylinder_radius: float, z_bottom: float,
                           solid_fraction: float = 0.25, max_tries: int = 2000) -> np.ndarray:
    """Random sequential placement of spheres in a cylinder above ``z_bottom`` (m).

    The column height is chosen so that the inserted solid fraction is ``solid_fraction``;
    returns positions (n, 3). Raises if a sphere cannot be placed.
    """
    r = 0.5 * np.asarray(diameters, dtype=float)
    volume = float(np.sum(4.0 / 3.0 * np.pi * r**3))
    r_in = cylinder_radius - r.max() - 1e-5
    if r_in <= 0:
        raise DemInputError("particles larger than the cylinder")
    height = volume / (solid_fraction * np.pi * r_in**2) + 2 * r.max()
    pos = np.zeros((r.size, 3))
    for k in range(r.size):
        for _ in range(max_tries):
            rho = (r_in - r[k] + r.max()) * math.sqrt(rng.random())
            phi = 2 * math.pi * rng.random()
            c = np.array([rho * math.cos(phi), rho * math.sin(phi),
                          z_bottom + r[k] + (height - 2 * r[k]) * rng.random()])
            if k == 0 or np.all(np.sum((pos[:k] - c) ** 2, axis=1) > (r[:k] + r[k]) ** 2):
                pos[k] = c
                break
        else:
            raise DemInputError(f"could not insert particle {k} without overlap")
    return pos


def _bed_state(p: Particles, cylinder_radius: float) -> dict:
    n = p.n
    x = p.x[:n]
    r = p.radius[:n]
    vol = 4.0 / 3.0 * np.pi * r**3
    top = float(np.max(x[:, 2] + r))
    # bulk height: twice the height of the solid volume's centroid (exact for a uniform bed)
    h_bulk = 2.0 * float(np.sum(vol * x[:, 2]) / np.sum(vol))
    phi = float(np.sum(vol) / (np.pi * cylinder_radius**2 * h_bulk))
    return {"bed_top_m": top, "bed_height_m": h_bulk, "packing_fraction": phi}


def load_packing(path) -> dict:
    """Read a packing CSV: columns ``id, radius_m, mass_kg, x_m, y_m, z_m[, vx_m_s, vy_m_s,
    vz_m_s]`` (the LIGGGHTS export of ``shared/reference/liggghts``).

    Lengths may also be given in ``_mm`` or ``_um``, masses in ``_g`` or ``_mg``, speeds in
    ``_mm_s``; values are converted to SI. ``id`` is optional (default 0..n-1); the three
    velocity columns come together or not at all; other columns are ignored. Lines starting
    with ``#`` and blank lines are skipped. Radii and masses must be finite and > 0,
    positions and velocities finite, ids whole and unique.

    Returns
    -------
    dict
        ``id`` (n,) int64, ``radius`` (n,) m, ``mass`` (n,) kg, ``x`` (n, 3) m, ``v`` (n, 3)
        m/s.

    Raises
    ------
    DemInputError
        For a missing, unreadable or malformed file, naming the file, the 1-based line (when
        the fault is on one) and the fault.
    """
    import csv
    import io
    import re

    path = Path(path)
    units = {"length": {"m": 1.0, "mm": 1e-3, "um": 1e-6},
             "mass": {"kg": 1.0, "g": 1e-3, "mg": 1e-6},
             "speed": {"m_s": 1.0, "mm_s": 1e-3}}
    quantities = {"radius": "length", "mass": "mass", "x": "length", "y": "length",
                  "z": "length", "vx": "speed", "vy": "speed", "vz": "speed"}
    number = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?")

    def fail(line, fault):
        return DemInputError(f"{path}, line {line}: {fault}" if line else f"{path}: {fault}")

    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise fail(None, f"cannot read the packing ({exc.strerror or exc})") from exc
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff") or b"\x00" in raw:
        raise fail(1, "not a UTF-8 text file (UTF-16 or binary): save it as UTF-8 CSV")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise fail(raw[: exc.start].count(b"\n") + 1, "not UTF-8 text") from exc
    header, header_line, columns, rows, lines = None, None, {}, [], []
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    for line_no, line in enumerate(text.split("\n"), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            fields = [f.strip() for f in next(csv.reader(io.StringIO(line), strict=True))]
        except (csv.Error, StopIteration) as exc:
            raise fail(line_no, f"malformed CSV line ({exc})") from exc
        if header is not None:
            if len(fields) != len(header):
                raise fail(line_no, f"{len(fields)} fields where the header has {len(header)}")
            rows.append(fields)
            lines.append(line_no)
            continue
        header, header_line = fields, line_no
        for k, name in enumerate(fields):
            key, factor = name, 1.0
            if name != "id":
                key, _, unit = name.partition("_")
                dim = quantities.get(key)
                if dim is None:
                    continue  # an extra column: ignored
                if unit not in units[dim]:
                    use = ", ".join(f"{key}_{u}" for u in units[dim])
                    raise fail(line_no, f"column {name!r}: unknown unit for the {dim} {key} "
                                        f"(use {use})")
                factor = units[dim][unit]
            if key in columns:
                raise fail(line_no, f"columns {header[columns[key][0]]!r} and {name!r} give "
                                    "the same quantity")
            columns[key] = (k, factor)
    if header is None:
        raise fail(None, "empty packing file (no header row)")
    if len(header) == 1 and any(sep in header[0] for sep in ";\t|"):
        raise fail(header_line, "the header is one column: use commas between the columns")
    missing = [f"{q}_{'kg' if d == 'mass' else 'm'}" for q, d in quantities.items()
               if d != "speed" and q not in columns]
    if missing:
        raise fail(header_line, f"missing column(s): {', '.join(missing)}")
    velocity = [q in columns for q in ("vx", "vy", "vz")]
    if any(velocity) and not all(velocity):
        raise fail(header_line, "give all three velocity columns vx_m_s, vy_m_s, vz_m_s or none")
    if not rows:
        raise fail(None, "no particles (header only)")

    def values(key, positive=False):
        k, factor = columns[key]
        out = np.empty(len(rows))
        for i, row in enumerate(rows):
            cell = row[k]
            value = float(cell) * factor if number.fullmatch(cell) else math.nan
            if not math.isfinite(value):
                raise fail(lines[i], f"{header[k]}: {cell[:40]!r} is not a finite number")
            if positive and not value > 0:
                raise fail(lines[i], f"{header[k]}: {cell[:40]!r} must be > 0")
            out[i] = value
        return out

    if "id" in columns:
        ids = values("id")
        bad = (ids != np.round(ids)) | (np.abs(ids) >= 2.0**62)
        if bad.any():
            i = int(np.argmax(bad))
            raise fail(lines[i], f"id: {rows[i][columns['id'][0]][:40]!r} is not a whole number")
        ids = ids.astype(np.int64)
        first: dict[int, int] = {}
        for i, value in enumerate(ids.tolist()):
            j = first.setdefault(value, i)
            if j != i:
                raise fail(lines[i], f"duplicate id {value} (first on line {lines[j]})")
    else:
        ids = np.arange(len(rows), dtype=np.int64)
    x = np.column_stack([values("x"), values("y"), values("z")])
    v = (np.column_stack([values("vx"), values("vy"), values("vz")]) if all(velocity)
         else np.zeros_like(x))
    return {"id": ids, "radius": values("radius", positive=True),
            "mass": values("mass", positive=True), "x": x, "v": v}


def _compress_start(sim: Simulation, cylinder_radius: float, compression: float, speed: float,
                    gap: float, margin: float, output_interval: float, callback=None,
                    below_bulk: bool = False) -> dict:
    """Platen to ``gap`` above the highest particle, moving down at ``speed``; outputs from
    now (wall and contact records start afresh). Returns the compression's state: start
    time, start height, run end (``until``) and the bed state (:func:`_bed_state`) - numbers
    only, so that it can be checkpointed.

    The run goes until ``compression`` past first contact (+ ``margin``); with
    ``below_bulk`` also until ``compression`` below the bulk surface (whichever is deeper)."""
    p = sim.particles
    state = _bed_state(p, cylinder_radius)
    z0 = state["bed_top_m"] + gap
    t0 = sim.time
    travel = compression
    if below_bulk:
        travel = max(compression, compression + state["bed_top_m"] - state["bed_height_m"])
    sim.set_wall("platen", point=(0.0, 0.0, z0), velocity=(0.0, 0.0, -speed))
    sim.records.clear()
    sim.contact_records.clear()  # the records of a bed are those of its compression
    sim.wall_force_sum[:] = 0.0
    sim.iparams[7] = 0
    sim.add_output(output_interval, start=t0, callback=callback)
    return {"t0": t0, "z0": z0, "until": t0 + (gap + travel + margin) / speed + 0.5 * sim.dt,
            "bed_state": state, "compression": compression, "speed": speed, "gap": gap,
            "margin": margin, "output_interval": output_interval}


def _compress_finish(sim: Simulation, c: dict, vtk_dir=None):
    """Series, extra variables and attrs of a finished compression (``c`` from
    :func:`_compress_start`)."""
    p = sim.particles
    s = _series(sim, t0=c["t0"], z0=c["z0"])
    force = s["platen_force"][0]
    travel = s["platen_displacement"][0]
    touched = np.nonzero(force > 0)[0]
    if touched.size == 0:
        raise DemInputError("the platen never touched the bed; increase the travel")
    ref = travel[max(touched[0] - 1, 0)]
    disp = travel - ref
    extra = {"displacement": (("time",), disp, {
        "units": "m", "long_name": "platen displacement after first contact (last output "
                                   "with zero platen force, as the LIGGGHTS reference)"})}
    if vtk_dir is not None:
        from dem.results import write_vtp

        write_vtp(p, Path(vtk_dir) / "compressed.vtp")
    attrs = dict(c["bed_state"])
    attrs.update(platen_start_z_m=c["z0"], platen_speed_m_s=c["speed"],
                 compression_m=c["compression"], gap_m=c["gap"], margin_m=c["margin"],
                 output_interval_s=c["output_interval"], first_contact_travel_m=float(ref))
    return s, extra, attrs


def _bed_simulation(p: Particles, cylinder_radius: float, height: float, contact, dt,
                    record_contacts, skin, speed_limit: float = 20.0):
    walls = [floor(0.0, "base"), Cylinder(cylinder_radius, name="cylinder"),
             platen(height, 0.0, "platen")]
    box = np.array([[-cylinder_radius - 1e-3, -cylinder_radius - 1e-3, -1e-3],
                    [cylinder_radius + 1e-3, cylinder_radius + 1e-3, height + 1e-3]])
    return Simulation(p, walls, contact, dt=dt, box=box, record_contacts=record_contacts,
                      skin=skin, speed_limit=speed_limit)


#: Spheres from which :func:`bed` keeps them in rows of cells: one thread's share of a
#: kernel call (:data:`dem.simulation.PARTICLES_PER_THREAD`). Below it the bed's hot arrays
#: (~150 B a sphere) stay in the caches in any order, and its results keep their bits.
SORT_FROM = PARTICLES_PER_THREAD


def bed(n_particles: int = 300, d_min: float = 3.34e-3, d_max: float = 5.15e-3,
        size_distribution: str = "bins", cylinder_radius: float = 0.020,
        insertion_bottom: float = 0.022, insertion_speed: float = 0.5,
        compression: float = 5.0e-3, speed: float = DEFAULT_SPEED, gap: float = 2.0e-4,
        margin: float = 3.0e-4, dt: float = 2.0e-6, contact: ContactModel | None = None,
        seed: int = 0, settle_ke_ratio: float = 1e-5, settle_min: float = 0.1,
        settle_max: float = 1.0, settle_check: float = 1e-3, output_interval: float = 1e-4,
        skin: float | None = None, record_contacts: bool = False,
        progress: bool | None = None, vtk_dir=None, breakage=None,
        below_bulk: bool = False, speed_limit: float = 20.0, checkpoint=None, resume=None):
    """Insert, settle and compress a bed of ``n_particles`` spheres in a cylinder.

    Insertion: all particles at once, without overlap, at solid fraction 0.25 above
    ``insertion_bottom``, moving down at ``insertion_speed`` (LIGGGHTS inserts the same region
    at a rate; a one-shot insertion in a taller column is equivalent once settled).
    Settling: until the kinetic energy drops below ``settle_ke_ratio * N m_mean g d_mean``
    (checked every ``settle_check`` s after ``settle_min``; at most ``settle_max``).
    Compression: platen from ``gap`` above the highest particle down at ``speed`` until
    ``compression`` after first contact (+ ``margin``). Bed height (twice the solid centroid
    height), highest top and packing fraction after settling are in attrs.
    ``breakage``: a :class:`dem.breakage.BreakageModel`; strengths are drawn at insertion and
    the Dataset holds the event log and the ``n_broken``/``fines_mass`` series (compression).
    ``below_bulk``: compress until ``compression`` past first contact *and* ``compression``
    below the bulk surface (the first contact is one protruding particle; attrs
    ``bed_top_m``/``bed_height_m`` give both references).
    ``speed_limit`` (m/s): a faster particle aborts the run as an energy blow-up. Fragments
    released from contacts loaded near their strength fly off at 10-30 m/s in a peppercorn
    bed (the elastic energy of a Hertz contact at the crushing force), so breakage runs need
    a higher limit than the 20 m/s default; the overlap check still guards stability.
    Beds of :data:`SORT_FROM` spheres or more are renumbered in rows of cells
    (:meth:`dem.simulation.Simulation.sort_particles`) after insertion, whose order is
    random in space, and again after settling: at that size the arrays outgrow the caches and
    the bed runs on threads (``studies/benchmarks/numbering.py``).
    ``checkpoint``: a :class:`dem.checkpoint.Checkpointer` - periodic checkpoints, one at the
    end of settling (``settled``) and one at the end of compression (``compressed``), and a
    checkpoint then :class:`~dem.errors.RunInterrupted` on a stop request. ``resume``: a
    :class:`dem.checkpoint.Checkpoint` written by this run (same parameters, else refused):
    the run continues from it bit-identically.
    """
    contact = contact or ContactModel()
    rng = np.random.default_rng(seed)
    diam = bed_diameters(rng, n_particles, d_min, d_max, size_distribution)
    pos = insert_without_overlap(rng, diam, cylinder_radius, insertion_bottom)
    height = float(np.max(pos[:, 2]) + d_max * 2)
    p = Particles(n_particles)
    vel = np.zeros((n_particles, 3))
    vel[:, 2] = -insertion_speed
    p.add(pos, diam / 2.0, density=contact.particle.density, v=vel)
    sim = _bed_simulation(p, cylinder_radius, height, contact, dt, record_contacts, skin,
                          speed_limit)
    if n_particles >= SORT_FROM:  # inserted in random order: the arrays in rows of cells
        sim.sort_particles()
    handler = _attach_breakage(sim, breakage)
    m_mean = float(np.mean(p.view("mass")))
    ke_limit = settle_ke_ratio * n_particles * m_mean * 9.81 * float(np.mean(diam))
    params = dict(scenario="bed", n_particles=n_particles, d_min=d_min, d_max=d_max,
                  size_distribution=size_distribution, cylinder_radius=cylinder_radius,
                  insertion_bottom=insertion_bottom, insertion_speed=insertion_speed,
                  compression=compression, speed=speed, gap=gap, margin=margin, dt=dt,
                  seed=seed, settle_ke_ratio=settle_ke_ratio, settle_min=settle_min,
                  settle_max=settle_max, settle_check=settle_check,
                  output_interval=output_interval, skin=skin, record_contacts=record_contacts,
                  below_bulk=below_bulk, speed_limit=speed_limit, **contact.attrs(),
                  **(handler.model.attrs() if handler else {}))
    state: dict = {"phase": "settling", "settled": False}

    def check(s: Simulation) -> None:
        if s.time >= settle_min and s.kinetic_energy() < ke_limit:
            state["settled"] = True
            s.stop()

    record = handler.record if handler else None
    if checkpoint is not None:
        checkpoint.params = params
        checkpoint.bind(sim, handler, state)
        state["checkpoint_interval"] = checkpoint.interval
    if resume is not None:
        resume.check_params(params)
        state.update(resume.scenario)
        resume.restore(sim, handler, _bed_event_handlers(sim, handler, checkpoint, state,
                                                         settle_check, check, record))
    else:
        sim.add_output(settle_check, callback=check)
        if checkpoint is not None:
            checkpoint.start(sim)
    if state["phase"] == "settling":
        if not state["settled"]:
            sim.run(settle_max, progress=progress)
        state.update(phase="settled", settle_time=sim.time,
                     settle_kernel_s=sim.kernel_seconds, settle_psteps=sim.particle_steps,
                     settle_ke=sim.kinetic_energy())
        sim.scheduler = type(sim.scheduler)()
        sim.scheduler.now = sim.time
        if n_particles >= SORT_FROM:  # settling moved them far: sort again for compression
            sim.sort_particles()
        if handler:
            handler.schedule_fatigue(sim)
        if checkpoint is not None:
            checkpoint.save("settled")
    if not state["settled"] and resume is None:
        warnings.warn(f"bed did not settle within {settle_max} s (KE {state['settle_ke']:.3g}"
                      f" J > {ke_limit:.3g} J); compressing anyway", stacklevel=2)
    if state["phase"] == "settled":
        state["compress"] = _compress_start(sim, cylinder_radius, compression, speed, gap,
                                            margin, output_interval, record, below_bulk)
        state["phase"] = "compressing"
        if checkpoint is not None:
            checkpoint.start(sim)
    if state["phase"] == "compressing":
        sim.run(state["compress"]["until"], progress=progress)
        state["phase"] = "compressed"
        if checkpoint is not None:
            checkpoint.save("compressed")
    s, extra, cattrs = _compress_finish(sim, state["compress"], vtk_dir)
    attrs = _attrs(contact, sim, scenario="bed", seed=seed, n_particles=n_particles,
                   d_min_m=d_min, d_max_m=d_max, size_distribution=size_distribution,
                   cylinder_radius_m=cylinder_radius, insertion_bottom_m=insertion_bottom,
                   insertion_speed_m_s=insertion_speed, settle_ke_ratio=settle_ke_ratio,
                   settle_ke_limit_J=ke_limit, settled=int(state["settled"]),
                   settle_time_s=state["settle_time"],
                   settle_kinetic_energy_J=state["settle_ke"],
                   settle_kernel_s=state["settle_kernel_s"],
                   settle_particle_steps=state["settle_psteps"],
                   compress_kernel_s=sim.kernel_seconds - state["settle_kernel_s"],
                   compress_particle_steps=sim.particle_steps - state["settle_psteps"])
    attrs.update(cattrs)
    if handler:
        handler.add_to_results(s, extra, attrs)
    ds = build_dataset(s, p, attrs, extra)
    return (ds, sim) if record_contacts else ds


def _bed_event_handlers(sim, handler, checkpoint, state, settle_check, check, record) -> dict:
    """Handlers of the events a bed checkpoint can hold, by name (see :mod:`dem.checkpoint`):
    the output of the phase it was written in (none for the 'settled' checkpoint, written
    after settling's schedule was cleared and before compression's starts), fatigue, and the
    periodic checkpoint (a no-op that keeps its place in the schedule when resuming without
    a checkpointer)."""
    out = {}
    if state["phase"] == "settling":
        out["output"] = sim.output_handler(settle_check, check)
    elif "compress" in state:  # a 'settled' checkpoint holds no output event: none needed
        out["output"] = sim.output_handler(state["compress"]["output_interval"], record)
    if handler is not None:
        out["fatigue"] = handler._fatigue_event
    if checkpoint is not None:
        out["checkpoint"] = checkpoint.event_handler
    else:
        interval = float(state.get("checkpoint_interval", 0.0))

        def keep_place(ev) -> None:
            sim.schedule(ev.time + interval, keep_place, ev.priority, "checkpoint")

        out["checkpoint"] = keep_place
    return out


def compress_packing(packing: dict, cylinder_radius: float = 0.020,
                     compression: float = 5.0e-3, speed: float = DEFAULT_SPEED,
                     gap: float = 2.0e-4, margin: float = 3.0e-4, dt: float = 2.0e-6,
                     contact: ContactModel | None = None, perturbation: float = 0.0,
                     seed: int = 0, output_interval: float = 1e-4, skin: float | None = None,
                     progress: bool | None = False, breakage=None):
    """Compress a given packing (dict from :func:`load_packing`) like :func:`bed`.

    ``perturbation`` (m): each coordinate is shifted by a seeded normal draw of that size
    (to measure the chaotic spread of the bed). ``breakage``: as in :func:`bed`.
    """
    contact = contact or ContactModel()
    rng = np.random.default_rng(seed)
    x = np.array(packing["x"], dtype=float)
    if perturbation > 0:
        x = x + rng.normal(0.0, perturbation, size=x.shape)
    n = x.shape[0]
    p = Particles(n)
    p.add(x, packing["radius"], mass=packing["mass"], v=packing.get("v"))
    height = float(np.max(x[:, 2] + packing["radius"])) + gap + 2e-3
    sim = _bed_simulation(p, cylinder_radius, height, contact, dt, False, skin)
    handler = _attach_breakage(sim, breakage)
    c = _compress_start(sim, cylinder_radius, compression, speed, gap, margin, output_interval,
                        handler.record if handler else None)
    sim.run(c["until"], progress=progress)
    s, extra, cattrs = _compress_finish(sim, c)
    attrs = _attrs(contact, sim, scenario="compress_packing", seed=seed,
                   perturbation_m=perturbation, n_particles=n,
                   cylinder_radius_m=cylinder_radius,
                   compress_kernel_s=sim.kernel_seconds,
                   compress_particle_steps=sim.particle_steps)
    attrs.update(cattrs)
    if handler:
        handler.add_to_results(s, extra, attrs)
    return build_dataset(s, p, attrs, extra)
