"""Particle state as structure-of-arrays with spare capacity.

Python may append particles (fragments) and remove particles (broken parents) between kernel
calls. Removal compacts the arrays in order (stable: the survivors keep their relative order)
and returns the old -> new index map so that contact histories can follow; ``id`` values are
unique and never reused. ``family >= 0`` marks siblings (fragments of one parent): overlapping
siblings exert no force on each other (see :mod:`dem.kernel`).
"""

from __future__ import annotations

import math

import numpy as np

from dem.errors import DemInputError

VECTOR_FIELDS = ("x", "v", "omega", "f", "torque", "x_ref")
FLOAT_FIELDS = ("radius", "mass", "inv_mass", "inv_inertia", "strength", "damage",
                "max_normal_force", "sum_normal_force")
INT_FIELDS = ("generation", "id", "family", "sibling_flag", "n_normal", "coordination",
              "break_index")


class Particles:
    """Spheres: positions, velocities, spins, radii, masses and breakage attributes.

    Attributes (cap = capacity; only the first ``n`` rows are particles)
    ----------
    x, v, omega : ndarray (cap, 3)
        Position (m), velocity (m/s), angular velocity (rad/s).
    radius, mass : ndarray (cap,)
        m, kg. Moment of inertia is 2/5 m r^2 (solid sphere).
    strength : ndarray (cap,)
        Force (N) at which the particle breaks; ``inf`` = unbreakable.
    damage : ndarray (cap,)
        In [0, 1): effective strength is strength * (1 - damage).
    generation, id, family : ndarray (cap,) int64
        Breakage generation (0 = original), unique id (never reused), sibling family (-1 none).
    max_normal_force, coordination : ndarray (cap,)
        Largest compressive normal contact force (N) and number of particle-particle contacts
        on each particle in the last step (set by the kernel).
    """

    def __init__(self, capacity: int = 64):
        capacity = max(int(capacity), 1)
        self.n = 0
        self.next_id = 0
        for name in VECTOR_FIELDS:
            setattr(self, name, np.zeros((capacity, 3)))
        for name in FLOAT_FIELDS:
            setattr(self, name, np.zeros(capacity))
        for name in INT_FIELDS:
            setattr(self, name, np.zeros(capacity, dtype=np.int64))
        self.family[:] = -1
        self.strength[:] = np.inf

    @property
    def capacity(self) -> int:
        return self.radius.shape[0]

    def _grow(self, needed: int) -> None:
        cap = self.capacity
        if needed <= cap:
            return
        new = max(needed, 2 * cap)
        for name in VECTOR_FIELDS + FLOAT_FIELDS + INT_FIELDS:
            old = getattr(self, name)
            arr = np.zeros((new,) + old.shape[1:], dtype=old.dtype)
            arr[:cap] = old
            setattr(self, name, arr)
        self.family[cap:] = -1
        self.strength[cap:] = np.inf

    def add(self, x, radius, mass=None, density=None, v=None, omega=None, strength=None,
            damage=None, generation=None, family=None) -> np.ndarray:
        """Append k particles; return their indices (ndarray (k,) int64).

        x (k, 3) m; radius (k,) m; give ``mass`` (k,) kg or a ``density`` kg/m^3.
        """
        x = np.atleast_2d(np.asarray(x, dtype=float))
        k = x.shape[0]
        if x.shape != (k, 3):
            raise DemInputError(f"positions must have shape (k, 3), got {x.shape}")
        radius = np.broadcast_to(np.asarray(radius, dtype=float), (k,))
        if not np.all(np.isfinite(x)):
            raise DemInputError("positions must be finite")
        if not np.all(radius > 0):
            raise DemInputError("radii must be > 0")
        if mass is None:
            if density is None or not density > 0:
                raise DemInputError("give a mass or a positive density")
            mass = density * 4.0 / 3.0 * math.pi * radius**3
        mass = np.broadcast_to(np.asarray(mass, dtype=float), (k,))
        if not np.all(mass > 0):
            raise DemInputError("masses must be > 0")
        self._grow(self.n + k)
        s = slice(self.n, self.n + k)
        self.x[s] = x
        self.v[s] = 0.0 if v is None else v
        self.omega[s] = 0.0 if omega is None else omega
        self.f[s] = 0.0
        self.torque[s] = 0.0
        self.x_ref[s] = x
        self.radius[s] = radius
        self.mass[s] = mass
        self.inv_mass[s] = 1.0 / mass
        self.inv_inertia[s] = 1.0 / (0.4 * mass * radius**2)
        self.strength[s] = np.inf if strength is None else strength
        self.damage[s] = 0.0 if damage is None else damage
        if np.any(self.damage[s] < 0) or np.any(self.damage[s] >= 1):
            raise DemInputError("damage must lie in [0, 1)")
        self.generation[s] = 0 if generation is None else generation
        self.family[s] = -1 if family is None else family
        self.id[s] = np.arange(self.next_id, self.next_id + k)
        self.next_id += k
        self.max_normal_force[s] = 0.0
        self.coordination[s] = 0
        idx = np.arange(self.n, self.n + k)
        self.n += k
        return idx

    def remove(self, indices) -> np.ndarray:
        """Remove particles by index (compaction). Returns ``new_index`` (n_old,) int64 with
        -1 for removed particles."""
        indices = np.unique(np.asarray(indices, dtype=np.int64))
        if indices.size and (indices[0] < 0 or indices[-1] >= self.n):
            raise DemInputError("particle index out of range")
        keep = np.ones(self.n, dtype=bool)
        keep[indices] = False
        new_index = np.full(self.n, -1, dtype=np.int64)
        new_index[keep] = np.arange(int(keep.sum()))
        m = int(keep.sum())
        for name in VECTOR_FIELDS + FLOAT_FIELDS + INT_FIELDS:
            arr = getattr(self, name)
            arr[:m] = arr[: self.n][keep]
        self.family[m: self.n] = -1
        self.strength[m: self.n] = np.inf
        self.n = m
        return new_index

    def permute(self, order) -> np.ndarray:
        """Renumber the particles: new row ``k`` holds old row ``order[k]``.

        Parameters
        ----------
        order : array_like of int, shape (n,)
            A permutation of ``0..n-1``.

        Returns
        -------
        new_index : ndarray of int64, shape (n,)
            The new index of each old one (``new_index[order[k]] == k``).

        ``break_index`` is not a per-particle field but the kernel's list of the particles
        that broke in its last call, read by the break handler before anything else runs;
        it is left as it is.
        """
        order = np.asarray(order, dtype=np.int64)
        if order.shape != (self.n,) or not np.array_equal(np.sort(order), np.arange(self.n)):
            raise DemInputError(f"order must be a permutation of the {self.n} particle indices")
        for name in VECTOR_FIELDS + FLOAT_FIELDS + INT_FIELDS:
            if name != "break_index":
                arr = getattr(self, name)
                arr[: self.n] = arr[: self.n][order]
        new_index = np.empty(self.n, dtype=np.int64)
        new_index[order] = np.arange(self.n)
        return new_index

    # convenient read-only views of the active particles
    def view(self, name: str) -> np.ndarray:
        """The first ``n`` rows of field ``name`` (a view)."""
        return getattr(self, name)[: self.n]

    def kinetic_energy(self) -> float:
        """Translational + rotational kinetic energy (J)."""
        n = self.n
        m = self.mass[:n]
        inertia = 0.4 * m * self.radius[:n] ** 2
        return float(0.5 * np.sum(m * np.sum(self.v[:n] ** 2, axis=1))
                     + 0.5 * np.sum(inertia * np.sum(self.omega[:n] ** 2, axis=1)))
