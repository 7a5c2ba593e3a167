"""The :class:`Simulation`: particles + walls + contact model + the event loop.

The loop is owned by Python and the kernel runs many steps per call::

    while running:
        t_next = scheduler.peek()                 # output, platen change, break, stop
        status = _advance(steps to t_next, ...)   # njit: contacts, forces, integrate, checks
        if status is BREAK: schedule a BREAK event now (handled by ``break_handler``)
        elif status is an error: raise it (blow-up, escape, overlap) - never continue silently
        scheduler.step()                          # pop and run the event

so the Python overhead is per event, not per step.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable

import numpy as np

from dem import kernel as K
from dem._jit import max_threads, set_threads
from dem.contact import ContactModel
from dem.errors import DemError, DemInputError, EscapeError, InstabilityError, TimeStepError
from dem.events import BREAK, CONTROL, OUTPUT, STOP, Event, Scheduler
from dem.grid import cell_order
from dem.material import rayleigh_time
from dem.particles import Particles
from dem.walls import Cylinder, Plane, pack_walls

BREAK_CRITERIA = {None: 0, "max": 1, "mean": 2}

#: Largest accepted time step as a fraction of the Rayleigh time of the smallest particle.
MAX_RAYLEIGH_FRACTION = 0.5
#: Particles per thread below which a kernel call uses fewer threads (one below 2x this):
#: a 300-sphere step is ~20 us, a few fork/joins of ~2-5 us each would eat the gain.
PARTICLES_PER_THREAD = 4000
#: Default time step fraction of that Rayleigh time when ``dt`` is not given.
DEFAULT_RAYLEIGH_FRACTION = 0.2


class Simulation:
    """A DEM simulation of spheres between walls.

    Parameters
    ----------
    particles : Particles
    walls : list of Plane | Cylinder
        Each wall's force is recorded; refer to walls by their ``name``.
    contact : ContactModel
    dt : float, optional
        Time step (s); default 0.2 x the Rayleigh time of the smallest particle. A step above
        0.5 x that Rayleigh time is refused (:class:`~dem.errors.TimeStepError`).
    gravity : 3-tuple
        m/s^2.
    skin : float, optional
        Verlet skin (m); default 0.1 x the largest diameter.
    box : (2, 3) array, optional
        Neighbour-search box (m); a particle leaving it raises :class:`EscapeError`. Default:
        the particles' bounding box (and a cylinder's) enlarged by 10 largest diameters.
    break_criterion : {"max", "mean", None}
        Largest (paper) or mean compressive normal contact force compared with
        strength * (1 - damage) after every step; None disables breakage.
    speed_limit : float
        m/s; a faster particle means an energy blow-up (:class:`InstabilityError`).
    overlap_fraction : float
        Largest accepted overlap as a fraction of the smaller radius.
    record_contacts : bool
        At each output store per-particle max normal force and coordination number.
    kinetic_energy_limit : float
        J; total kinetic energy above it after a kernel call is a runaway
        (:class:`InstabilityError`). Default: no limit (the speed limit still applies).
    threads : int, optional
        Most threads a kernel call may use (default: all cores numba may use,
        ``NUMBA_NUM_THREADS``). A call uses one thread per :data:`PARTICLES_PER_THREAD`
        particles at most, so small beds run on one thread, where a thread fork/join per
        loop would cost more than it saves. Results are the same bits for any thread count
        (:mod:`dem.parallel`).
    """

    def __init__(self, particles: Particles, walls: list, contact: ContactModel | None = None,
                 dt: float | None = None, gravity=(0.0, 0.0, -9.81), skin: float | None = None,
                 box=None, break_criterion: str | None = None, speed_limit: float = 20.0,
                 overlap_fraction: float = 0.5, record_contacts: bool = False,
                 kinetic_energy_limit: float = math.inf, threads: int | None = None):
        if particles.n == 0:
            raise DemInputError("a simulation needs at least one particle")
        self.particles = particles
        self.contact = contact if contact is not None else ContactModel()
        self.walls = list(walls)
        names = [w.name for w in self.walls]
        if len(set(names)) != len(names):
            raise DemInputError(f"wall names must be unique, got {names}")
        self.wall_kind, self.wall_geom, self.wall_vel = pack_walls(self.walls)
        self._wall_origin = self.wall_geom[:, 0:3].copy()
        self.consts = self.contact.constants()
        r = particles.view("radius")
        t_r = rayleigh_time(float(r.min()), self.contact.particle)
        self.rayleigh_time = t_r
        if dt is None:
            dt = DEFAULT_RAYLEIGH_FRACTION * t_r
        if not (dt > 0 and math.isfinite(dt)):
            raise TimeStepError(f"time step must be > 0, got {dt}")
        if dt > MAX_RAYLEIGH_FRACTION * t_r:
            raise TimeStepError(
                f"time step {dt:.3g} s is too large for a stable integration: the smallest "
                f"particle "
                f"(radius {r.min():.3g} m) has Rayleigh time {t_r:.3g} s; use dt <= "
                f"{MAX_RAYLEIGH_FRACTION} T_R = {MAX_RAYLEIGH_FRACTION * t_r:.3g} s")
        if break_criterion not in BREAK_CRITERIA:
            raise DemInputError(f"break_criterion must be one of {list(BREAK_CRITERIA)}")
        if not kinetic_energy_limit > 0:
            raise DemInputError("kinetic_energy_limit must be > 0 J")
        if not 0 < overlap_fraction <= 1:
            raise DemInputError("overlap_fraction must be in (0, 1]")
        self.dt = float(dt)
        self.fparams, self.iparams = K.new_params()
        self.fparams[K.F_DT] = self.dt
        self.fparams[K.F_GX:K.F_GZ + 1] = gravity
        d_max = 2.0 * float(r.max())
        self.skin = 0.1 * d_max if skin is None else float(skin)
        if not self.skin > 0:
            raise DemInputError("skin must be > 0")
        self.fparams[K.F_SKIN] = self.skin
        self.fparams[K.F_CELL] = d_max + self.skin
        self.fparams[K.F_VLIM] = speed_limit
        self.fparams[K.F_OVERLAP] = overlap_fraction
        self.iparams[K.I_BREAK_MODE] = BREAK_CRITERIA[break_criterion]
        self.break_criterion = break_criterion
        self.box = self._default_box(d_max) if box is None else np.asarray(box, dtype=float)
        if self.box.shape != (2, 3) or not np.all(self.box[1] > self.box[0]):
            raise DemInputError("box must be [[xmin, ymin, zmin], [xmax, ymax, zmax]]")
        cap = particles.capacity
        self.pair_i = np.zeros(16 * cap, dtype=np.int64)
        self.pair_j = np.zeros(16 * cap, dtype=np.int64)
        self.pair_h = np.zeros((16 * cap, 3))
        self.pair_start = np.zeros(cap + 1, dtype=np.int64)
        self.pw_c = np.zeros((cap, 4))
        nw = len(self.walls)
        self.wall_h = np.zeros((cap * max(nw, 1), 3))
        self.wall_force = np.zeros((nw, 3))
        self.wall_force_sum = np.zeros((nw, 3))
        self.err = np.zeros(2, dtype=np.int64)
        self.iparams[K.I_N] = particles.n
        self.iparams[K.I_REBUILD] = 1
        self.iparams[K.I_NFAMILY] = int(np.sum(particles.view("family") >= 0))
        self._t_base = 0.0
        self._step_base = 0
        self.scheduler = Scheduler()
        self.records: dict[str, list] = {}
        self.contact_records: list[dict] = []
        self.record_contacts = record_contacts
        self.break_handler: Callable[[Simulation, np.ndarray], None] | None = None
        #: Called after every event of :meth:`run` (a checkpointer's stop check).
        self.after_event: Callable[[Simulation], None] | None = None
        #: Path and time of the newest checkpoint (named in error messages).
        self.last_checkpoint: tuple[str, float] | None = None
        self.kinetic_energy_limit = float(kinetic_energy_limit)
        self.threads = max_threads() if threads is None else threads
        self._running = False
        #: CPU seconds of this run's kernel calls (all threads; checkpointed) and their
        #: wall-clock seconds in this process (what threads shorten).
        self.kernel_seconds = 0.0
        self.kernel_wall_seconds = 0.0
        self.steps_run = 0
        self.particle_steps = 0

    # ------------------------------------------------------------------ basic state
    def _default_box(self, d_max: float) -> np.ndarray:
        x = self.particles.view("x")
        lo = x.min(axis=0) - 10 * d_max
        hi = x.max(axis=0) + 10 * d_max
        for w in self.walls:
            if isinstance(w, Cylinder):
                c = np.array([w.center[0], w.center[1]])
                lo[:2] = np.minimum(lo[:2], c - w.radius - d_max)
                hi[:2] = np.maximum(hi[:2], c + w.radius + d_max)
        return np.array([lo, hi])

    @property
    def time(self) -> float:
        """Current simulated time (s)."""
        return self._t_base + (int(self.iparams[K.I_STEP]) - self._step_base) * self.dt

    @property
    def n(self) -> int:
        return self.particles.n

    def wall_index(self, name: str) -> int:
        for k, w in enumerate(self.walls):
            if w.name == name:
                return k
        raise DemInputError(f"no wall named {name!r}; walls: {[w.name for w in self.walls]}")

    def wall_position(self, name: str) -> np.ndarray:
        """Current reference point of a wall (m), shape (3,)."""
        return self.wall_geom[self.wall_index(name), 0:3].copy()

    def wall_history(self) -> np.ndarray:
        """The wall contacts' shear histories, a view of shape (W, capacity, 3): wall k,
        particle p (one row for a simulation without walls). The kernel keeps them
        wall-major, so that the particles on one wall read one stream
        (:func:`dem.forces._wall_range`)."""
        return self.wall_h.reshape(max(len(self.walls), 1), -1, 3)

    def wall_force_on(self, name: str) -> np.ndarray:
        """Force the particles exert on wall ``name`` in the last step (N), shape (3,)."""
        return self.wall_force[self.wall_index(name)].copy()

    def set_wall(self, name: str, point=None, velocity=None) -> None:
        """Move a plane wall to ``point`` and/or set its velocity (between kernel calls)."""
        k = self.wall_index(name)
        if self.wall_kind[k] != 0:
            raise DemInputError("only plane walls can be moved")
        if point is not None:
            self.wall_geom[k, 0:3] = point
            self.wall_history()[k] = 0.0
        if velocity is not None:
            self.wall_vel[k] = velocity
        self.iparams[K.I_FORCES_VALID] = 0

    def set_dt(self, dt: float) -> None:
        """Change the time step (e.g. after fragments appear); refused if unstable."""
        t_r = rayleigh_time(float(self.particles.view("radius").min()), self.contact.particle)
        if not (0 < dt <= MAX_RAYLEIGH_FRACTION * t_r):
            raise TimeStepError(f"time step {dt:.3g} s refused: must be in (0, "
                                f"{MAX_RAYLEIGH_FRACTION * t_r:.3g}] s (0.5 Rayleigh time)")
        self._t_base = self.time
        self._step_base = int(self.iparams[K.I_STEP])
        self.dt = float(dt)
        self.fparams[K.F_DT] = self.dt
        self.iparams[K.I_REBUILD] = 1

    def kinetic_energy(self) -> float:
        return self.particles.kinetic_energy()

    # ------------------------------------------------------------------ particle changes
    def _sync_capacity(self) -> None:
        p = self.particles
        cap = p.capacity
        nw = max(len(self.walls), 1)
        if self.pw_c.shape[0] < cap:
            self.pw_c = np.zeros((cap, 4))
            old = self.wall_history()
            wh = np.zeros((nw, cap, 3))
            wh[:, : old.shape[1]] = old
            self.wall_h = wh.reshape(nw * cap, 3)
            ps = np.zeros(cap + 1, dtype=np.int64)
            ps[: self.pair_start.shape[0]] = self.pair_start
            self.pair_start = ps

    def add_particles(self, x, radius, **kw) -> np.ndarray:
        """Append particles (see :meth:`Particles.add`); returns their indices."""
        idx = self.particles.add(x, radius, **kw)
        self._sync_capacity()
        t_r = rayleigh_time(float(self.particles.view("radius").min()), self.contact.particle)
        if self.dt > MAX_RAYLEIGH_FRACTION * t_r:
            raise TimeStepError(f"new particles need dt <= {MAX_RAYLEIGH_FRACTION * t_r:.3g} s; "
                                f"call set_dt first")
        self.fparams[K.F_CELL] = max(self.fparams[K.F_CELL],
                                     2.0 * float(self.particles.view("radius").max()) + self.skin)
        self._particles_changed()
        return idx

    def remove_particles(self, indices) -> np.ndarray:
        """Remove particles by index (compaction); returns the old -> new index map.

        Pair and wall shear histories of the survivors follow them.
        """
        n_old = self.particles.n
        new_index = self.particles.remove(indices)
        keep = new_index >= 0
        npairs = int(self.iparams[K.I_NPAIRS])
        pi = self.pair_i[:npairs]
        pj = self.pair_j[:npairs]
        ok = keep[pi] & keep[pj] if npairs else np.zeros(0, dtype=bool)
        m = int(ok.sum())
        self.pair_h[:m] = self.pair_h[:npairs][ok]
        self.pair_i[:m] = new_index[pi[ok]]
        self.pair_j[:m] = new_index[pj[ok]]  # compaction keeps i < j and the grouping by i
        n_new = self.particles.n
        counts = np.bincount(self.pair_i[:m], minlength=n_new)
        self.pair_start[0] = 0
        self.pair_start[1: n_new + 1] = np.cumsum(counts)
        self.iparams[K.I_NPAIRS] = m
        self.iparams[K.I_NBUILT] = n_new
        wh = self.wall_history()
        wh[:, :n_new] = wh[:, :n_old][:, keep]
        wh[:, n_new:n_old] = 0.0
        self._particles_changed()
        return new_index

    def renumber(self, order) -> np.ndarray:
        """Renumber the particles (between kernel calls, from an event too): new index ``k``
        is old particle ``order[k]``; returns ``new_index`` (n,), the new index of each old
        one.

        Every per-particle array follows (:meth:`Particles.permute`), and so do the wall
        shear histories and the pair list: a pair becomes (new i, new j), swapped into
        ``i < j`` with its shear history negated where the order flips (the history is i's
        tangential displacement against j), and regrouped by i; the list is then rebuilt at
        the next step, carrying the histories over as after any rebuild. Forces stay valid
        (each particle keeps its own). The physics is that of the old numbering; the bits
        are not, since forces are summed in pair order. Refused while a break event (which
        holds particle indices) is pending. Indices held outside the simulation go stale:
        map them with ``new_index`` (particle ``id`` s do not change).
        """
        if self.scheduler.has_pending(BREAK):
            raise DemInputError("a break event is pending: its particle indices would go "
                                "stale; renumber after it has run")
        new_index = self.particles.permute(order)
        order = np.asarray(order, dtype=np.int64)
        n = self.particles.n
        npairs = int(self.iparams[K.I_NPAIRS])
        if npairs:
            a = new_index[self.pair_i[:npairs]]
            b = new_index[self.pair_j[:npairs]]
            flip = a > b
            h = self.pair_h[:npairs].copy()
            h[flip] *= -1.0
            i_new = np.where(flip, b, a)
            j_new = np.where(flip, a, b)
            by_i = np.argsort(i_new, kind="stable")
            self.pair_i[:npairs] = i_new[by_i]
            self.pair_j[:npairs] = j_new[by_i]
            self.pair_h[:npairs] = h[by_i]
        counts = np.bincount(self.pair_i[:npairs], minlength=n)
        self.pair_start[0] = 0
        self.pair_start[1: n + 1] = np.cumsum(counts)
        self.iparams[K.I_NBUILT] = n
        wh = self.wall_history()
        wh[:, :n] = wh[:, :n][:, order]
        self.pw_c[:n] = self.pw_c[:n][order]
        self.iparams[K.I_REBUILD] = 1
        return new_index

    def sort_particles(self) -> np.ndarray:
        """Renumber the particles in rows of cells (:func:`dem.grid.cell_order`,
        :meth:`renumber`); returns ``new_index``.

        A packing numbered at random (as a packing generator or another code may write it)
        runs the pair loop in a random order and, on several threads, sends almost every
        pair across two threads' ranges; at 30 000 spheres that halves the throughput on
        one thread and cuts it 3x on two (``studies/benchmarks/numbering.py``). One call
        after loading such a packing restores it; a bed that flows a long way may call it
        again now and then (LAMMPS sorts every 1000 steps by default).
        """
        return self.renumber(cell_order(self.particles.view("x"), self.box,
                                        float(self.fparams[K.F_CELL])))

    def _particles_changed(self) -> None:
        self.iparams[K.I_N] = self.particles.n
        self.iparams[K.I_REBUILD] = 1
        self.iparams[K.I_FORCES_VALID] = 0
        self.iparams[K.I_NFAMILY] = int(np.sum(self.particles.view("family") >= 0))

    # ------------------------------------------------------------------ kernel calls
    @property
    def threads(self) -> int:
        """Most threads a kernel call may use (1..``NUMBA_NUM_THREADS``); settable."""
        return self._threads

    @threads.setter
    def threads(self, threads: int) -> None:
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) \
                or not 1 <= threads <= max_threads():
            raise DemInputError(f"threads must be an integer in 1..{max_threads()} "
                                f"(NUMBA_NUM_THREADS), got {threads!r}")
        self._threads = int(threads)

    @property
    def kernel_threads(self) -> int:
        """Threads the next kernel call uses: :attr:`threads`, at most one per
        :data:`PARTICLES_PER_THREAD` particles."""
        return max(1, min(self.threads, self.particles.n // PARTICLES_PER_THREAD))

    def _call_kernel(self, n_steps: int) -> int:
        p = self.particles
        n0 = int(self.iparams[K.I_STEP])
        threads = self.kernel_threads
        args = (n_steps, p.x, p.v, p.omega, p.f, p.torque, p.radius, p.mass, p.inv_mass,
                p.inv_inertia, p.strength, p.damage, p.family, p.sibling_flag,
                p.max_normal_force, p.sum_normal_force, p.n_normal, p.x_ref, self.pw_c,
                self.pair_i, self.pair_j, self.pair_h, self.pair_start,
                self.wall_kind, self.wall_geom, self.wall_vel, self.wall_h, self.wall_force,
                self.wall_force_sum, self.box, self.consts, self.fparams, self.iparams,
                p.break_index, self.err)
        t0 = _time.process_time()
        w0 = _time.perf_counter()
        if threads == 1:
            status = K._advance(*args)
        else:
            from dem.parallel import _advance_threads  # compiled on first use only

            set_threads(threads)
            status = _advance_threads(*args, threads)
        # CPU time (robust to busy hosts) on one thread; wall-clock time on several
        self.kernel_seconds += _time.process_time() - t0  # CPU time: robust to busy hosts
        self.kernel_wall_seconds += _time.perf_counter() - w0
        done = int(self.iparams[K.I_STEP]) - n0
        self.steps_run += done
        self.particle_steps += done * p.n
        return int(status)

    def _grow_pairs(self) -> None:
        need = int(self.err[1])
        new = max(need + need // 4, 2 * self.pair_i.shape[0])
        npairs = int(self.iparams[K.I_NPAIRS])
        for name, shape in (("pair_i", (new,)), ("pair_j", (new,)),
                            ("pair_h", (new, 3))):
            old = getattr(self, name)
            arr = np.zeros(shape, dtype=old.dtype)
            arr[:npairs] = old[:npairs]
            setattr(self, name, arr)

    def advance_to(self, t: float) -> None:
        """Run the kernel until the simulated time reaches ``t`` (or a break event is due)."""
        target = self._step_base + int(round((t - self._t_base) / self.dt))
        while True:
            remaining = target - int(self.iparams[K.I_STEP])
            if remaining <= 0 and self.iparams[K.I_REBUILD] == 0 \
                    and self.iparams[K.I_FORCES_VALID] == 1:
                return
            status = self._call_kernel(max(remaining, 0))
            if status in (K.OK, K.BREAK) and self.kinetic_energy_limit < math.inf:
                ke = self.kinetic_energy()
                if not ke <= self.kinetic_energy_limit:
                    self._raise_runaway(ke)
            if status == K.OK:
                if remaining <= 0:
                    return
                continue
            if status == K.PAIR_OVERFLOW:
                self._grow_pairs()
                continue
            if status == K.BREAK:
                nb = int(self.iparams[K.I_NBREAK])
                idx = self.particles.break_index[:nb].copy()
                self.scheduler.schedule(max(self.time, self.scheduler.now), self._on_break,
                                        BREAK, "break", indices=idx)
                return
            self._raise_status(status)

    def _checkpoint_note(self) -> str:
        if self.last_checkpoint is None:
            return "no checkpoint has been written in this run"
        path, t = self.last_checkpoint
        return f"last valid checkpoint: {path} (t = {t:.6g} s)"

    def _where(self, i: int) -> str:
        p = self.particles
        return (f"particle index {i} (id {int(p.id[i])}, radius {p.radius[i]:.4g} m, position "
                f"{np.array2string(p.x[i], precision=5)}, velocity "
                f"{np.array2string(p.v[i], precision=4)} m/s) at t = {self.time:.6g} s")

    def _raise_runaway(self, ke: float) -> None:
        p = self.particles
        n = p.n
        e = 0.5 * p.mass[:n] * np.sum(p.v[:n] ** 2, axis=1)
        i = int(np.argmax(np.where(np.isfinite(e), e, np.inf)))
        raise InstabilityError(
            f"runaway kinetic energy: {ke:.4g} J > limit {self.kinetic_energy_limit:.4g} J; "
            f"the most energetic is {self._where(i)}; {self._checkpoint_note()}")

    def _raise_status(self, status: int) -> None:
        i = int(self.err[0])
        where = self._where(i)
        note = self._checkpoint_note()
        p = self.particles
        if status == K.NONFINITE or not (np.all(np.isfinite(p.x[i]))
                                         and np.all(np.isfinite(p.v[i]))):
            raise InstabilityError(
                f"non-finite state (NaN or Inf in a position, velocity or force): {where}; "
                f"check the input (masses, radii, positions) and the time step; {note}")
        if status == K.BLOWUP:
            speed = float(np.linalg.norm(p.v[i]))
            raise InstabilityError(
                f"runaway kinetic energy (energy blow-up): {where} moves at {speed:.3g} m/s > "
                f"speed limit {self.fparams[K.F_VLIM]:.3g} m/s (kinetic energy above 1/2 m "
                f"v_lim^2); the time step {self.dt:.3g} s is probably too large for the "
                f"contact stiffness; {note}")
        if status == K.ESCAPED:
            raise EscapeError(f"particle left the domain (container or search box "
                              f"{self.box.tolist()} m): {where}; {note}")
        if status == K.UNSTABLE:
            raise InstabilityError(
                f"overlap beyond the bound: {where} (limit {self.fparams[K.F_OVERLAP]} x "
                f"radius, or omega dt > 1); reduce dt or the load; {note}")
        raise DemError(f"kernel returned unknown status {status}; {note}")

    def _on_break(self, event: Event) -> None:
        if self.break_handler is None:
            raise DemError(f"{len(event.data['indices'])} particle(s) met the break criterion "
                           f"at t = {self.time:.6g} s but no break_handler is set")
        self.break_handler(self, event.data["indices"])

    # ------------------------------------------------------------------ events and running
    def schedule(self, t: float, handler: Callable[[Event], None], priority: int = CONTROL,
                 name: str = "", **data) -> Event:
        """Schedule a timed event (platen change, custom control)."""
        return self.scheduler.schedule(t, handler, priority, name, **data)

    def add_output(self, interval: float, start: float | None = None,
                   callback: Callable[[Simulation], None] | None = None) -> None:
        """Record outputs every ``interval`` seconds from ``start`` (default: now)."""
        if not interval > 0:
            raise DemInputError("output interval must be > 0")
        t0 = self.time if start is None else start

        self.scheduler.schedule(t0, self.output_handler(interval, callback), OUTPUT, "output")

    def output_handler(self, interval: float,
                       callback: Callable[[Simulation], None] | None = None
                       ) -> Callable[[Event], None]:
        """The handler of :meth:`add_output`'s event (also used to restore a checkpoint's
        pending output event): record, call ``callback``, schedule the next output."""

        def handler(ev: Event) -> None:
            self.record()
            if callback is not None:
                callback(self)
            self.scheduler.schedule(ev.time + interval, handler, OUTPUT, "output")

        return handler

    def record(self) -> None:
        """Append one output record: time, wall forces (last step and window mean), wall
        positions, kinetic energy, particle count (and contact statistics if enabled)."""
        if self.iparams[K.I_FORCES_VALID] == 0:
            self._call_kernel(0)
        rec = self.records
        navg = max(int(self.iparams[K.I_NAVG]), 1)
        mean = self.wall_force_sum / navg
        rec.setdefault("time", []).append(self.time)
        for k, w in enumerate(self.walls):
            rec.setdefault(f"{w.name}_force", []).append(self.wall_force[k].copy())
            rec.setdefault(f"{w.name}_force_mean", []).append(mean[k].copy())
            rec.setdefault(f"{w.name}_position", []).append(self.wall_geom[k, 0:3].copy())
        rec.setdefault("kinetic_energy", []).append(self.kinetic_energy())
        rec.setdefault("n_particles", []).append(self.n)
        self.wall_force_sum[:] = 0.0
        self.iparams[K.I_NAVG] = 0
        if self.record_contacts:
            p = self.particles
            self.update_coordination()
            self.contact_records.append({
                "time": self.time, "id": p.view("id").copy(),
                "diameter": 2.0 * p.view("radius"), "position": p.view("x").copy(),
                "generation": p.view("generation").copy(),
                "max_normal_force": p.view("max_normal_force").copy(),
                "coordination": p.view("coordination").copy()})

    def update_coordination(self) -> np.ndarray:
        """Set and return ``particles.coordination``: touching non-sibling particle neighbours
        of each particle at the current positions (walls excluded)."""
        p = self.particles
        K._coordination(p.n, p.x, p.radius, self.pair_i, self.pair_j,
                        int(self.iparams[K.I_NPAIRS]), p.family, p.coordination)
        return p.coordination[: p.n]

    def stop(self) -> None:
        """End :meth:`run` after the current event."""
        self._running = False

    def run(self, until: float, progress: bool | None = None) -> None:
        """Run events and kernel steps until ``until`` (s) or :meth:`stop`.

        ``progress``: a tqdm bar (None = only when the run looks longer than ~3 s).
        """
        if until < self.time:
            raise DemInputError(f"until={until} is before the current time {self.time}")
        stop_ev = self.scheduler.schedule(until, lambda ev: self.stop(), STOP, "stop")
        est = (until - self.time) / self.dt * self.n / 1e7
        bar = None
        if progress or (progress is None and est > 3.0):
            from dem.progress import progress_bar

            bar = progress_bar(int(round((until - self.time) / self.dt)), "dem", "step",
                               unit_scale=True, leave=False)
        self._running = True
        try:
            while self._running:
                t_next = self.scheduler.peek()
                if not math.isfinite(t_next):
                    break
                s_before = int(self.iparams[K.I_STEP])
                self.advance_to(t_next)
                if bar is not None:
                    bar.update(int(self.iparams[K.I_STEP]) - s_before)
                self.scheduler.step()
                if self.after_event is not None:
                    self.after_event(self)
        finally:
            self._running = False
            self.scheduler.cancel(stop_ev)
            if bar is not None:
                bar.close()

    # ------------------------------------------------------------------ helpers
    def contact_statistics(self):
        """Recorded per-particle contact statistics as an xarray Dataset on dim ``record``."""
        from dem.results import contact_statistics_dataset

        return contact_statistics_dataset(self.contact_records)


__all__ = ["Simulation", "Plane", "Cylinder", "Particles"]
