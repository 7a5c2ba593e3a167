"""Energy bookkeeping of break events (issue 4): what an event stores, releases and logs.

The break handler (:mod:`dem.breakage`) logs, per event, the kinetic energy of the whole
system just before and just after it (equal for a non-spinning parent, the fines' share
counted; a spinning parent changes it by ``1/2 w (I_fragments - I_parent) w``), together with
the Hertz elastic energy

    E = 2/5 k delta^2.5,    k = 4/3 E* sqrt(R*)    (paper Eqs 8-9)

stored in the contacts of the parent before and of its fragments after (sibling pairs
excluded, as in the engine): :func:`contact_energy`.

Release bound
    A fragment placed inside the parent overlaps a neighbour or a wall at most as much as the
    parent did, but a small fragment holding a large part of that overlap would be shot out (a
    0.5 mm cane-sugar fragment at ~100 m/s). Each fragment is therefore moved towards the
    parent centre until its own contact energy is at most ``1/2 m_k release_speed^2``
    (:func:`limit_release`): the energy an event can put into its fragments is bounded by
    ``1/2 m_p release_speed^2`` plus the spin term. The parent's own contact energy is not
    passed on (it is the fracture loss: the platen force drops at the break, as in the paper's
    Fig 3 curves). Neighbours that leaned on the parent keep the strain energy of their other
    contacts and may spring into the gap; that energy comes from the platen's work, not from
    the event.

Cost
    Brute force, meant for a handful of spheres per event. :class:`ContactPartners` gathers the
    candidate partners of one sphere (a subset of the particles, and the walls) and the Hertz
    prefactors once, so that the bisection of :func:`limit_release` (up to 40 evaluations per
    fragment) does not rebuild masks over all particles at every evaluation. The arithmetic is
    the same, term for term and in the same order, as summing over all particles with a mask:
    the energies are identical to the last bit.
"""

from __future__ import annotations

import math

import numpy as np

from dem.material import effective_modulus
from dem.walls import CYLINDER, PLANE

__all__ = ["ContactPartners", "contact_energy", "fragments_kinetic_energy", "limit_release"]

#: ``2/5 * 4/3``: the Hertz energy is ``_HERTZ E* sqrt(R*) delta^2.5``.
_HERTZ = 0.4 * 4.0 / 3.0


class ContactPartners:
    """The particles and walls one sphere may touch, gathered once for many evaluations.

    Parameters
    ----------
    sim : dem.simulation.Simulation
    others : ndarray of bool, shape (n,)
        The particles (array indices ``< sim.particles.n``) that count as partners; every
        wall does.

    Notes
    -----
    The walls' geometry is copied: build a new instance after a wall moves.
    """

    __slots__ = ("x", "radius", "_coef_pp", "_coef_pw", "_walls")

    def __init__(self, sim, others: np.ndarray):
        p = sim.particles
        n = p.n
        j = np.flatnonzero(others)
        #: Partner centres (m), shape (m, 3), and radii (m), shape (m,), ascending index.
        self.x = p.x[:n][j]
        self.radius = p.radius[:n][j]
        self._coef_pp = _HERTZ * effective_modulus(sim.contact.particle, sim.contact.particle)
        self._coef_pw = _HERTZ * effective_modulus(sim.contact.particle, sim.contact.wall)
        self._walls = []  # in wall order: the sum adds them in the engine's order
        for k in range(len(sim.walls)):
            g = sim.wall_geom[k]
            if sim.wall_kind[k] == PLANE:
                self._walls.append((PLANE, g[0:3].copy(), g[3:6].copy()))
            elif sim.wall_kind[k] == CYLINDER:
                self._walls.append((CYLINDER, (float(g[0]), float(g[1])), float(g[6])))

    def energy(self, xk: np.ndarray, rk: float) -> float:
        """Hertz energy (J) of a sphere at ``xk`` (3,) of radius ``rk`` (m) with the partners.

        ``sum_j 2/5 k_j delta_j^2.5`` over the partner particles and walls it overlaps,
        ``delta_j = rk + r_j - |xk - x_j|`` (particles), ``rk - distance to the wall`` (walls).
        """
        energy = 0.0
        if self.radius.size:
            rj = self.radius
            delta = rk + rj - np.linalg.norm(self.x - xk, axis=1)
            hit = delta > 0
            if np.any(hit):
                rs = rk * rj[hit] / (rk + rj[hit])
                energy += float(np.sum(self._coef_pp * np.sqrt(rs) * delta[hit] ** 2.5))
        for kind, point, shape in self._walls:
            if kind == PLANE:  # shape: the unit normal
                dw = rk - float((xk - point) @ shape)
            else:  # CYLINDER, shape: its radius
                dw = rk - (shape - math.hypot(xk[0] - point[0], xk[1] - point[1]))
            if dw > 0:
                energy += self._coef_pw * math.sqrt(rk) * dw**2.5
        return energy


def contact_energy(sim, indices, exclude_family: bool = True) -> float:
    """Hertz elastic energy (J) stored in the contacts of particles ``indices`` (array indices).

    Sum over their contacts with every other particle (each pair once, pairs inside the set
    included once) and with the walls of ``2/5 k delta^2.5``, ``k = 4/3 E* sqrt(R*)``
    (paper Eqs 8-9). Overlapping siblings (same family >= 0) exert no force and store nothing.
    Brute force over all particles: meant for a handful of indices per event.
    """
    p = sim.particles
    n = p.n
    idx = np.asarray(indices, dtype=np.int64)
    fam = p.family[:n]
    in_set = np.zeros(n, dtype=bool)
    in_set[idx] = True
    before = np.arange(n)
    energy = 0.0
    for i in idx:
        others = np.ones(n, dtype=bool)
        others[i] = False
        others &= ~(in_set & (before < i))  # pairs inside the set: once
        if exclude_family and fam[i] >= 0:
            others &= fam != fam[i]
        energy += ContactPartners(sim, others).energy(p.x[i], float(p.radius[i]))
    return energy


def limit_release(sim, parent: int, family: int, centre: np.ndarray, positions: np.ndarray,
                  radii: np.ndarray, masses: np.ndarray, speed: float) -> int:
    """Bound the contact energy of each fragment by ``1/2 m_k speed^2`` (module docstring).

    A fragment whose energy with non-siblings and walls exceeds the bound is moved towards the
    parent centre (bisection, 40 halvings, on the fraction of the way from the centre), which
    keeps it inside the parent.

    Parameters
    ----------
    sim : dem.simulation.Simulation
        With the parent still present.
    parent, family : int
        Array index and family of the parent.
    centre : ndarray, shape (3,)
        Parent centre (m).
    positions : ndarray, shape (k, 3)
        Fragment centres (m), modified in place.
    radii, masses : ndarray, shape (k,)
        Fragment radii (m) and masses (kg).
    speed : float
        ``release_speed`` (m/s).

    Returns
    -------
    int
        The number of fragments moved.
    """
    p = sim.particles
    n = p.n
    others = np.ones(n, dtype=bool)
    others[parent] = False
    if family >= 0:
        others &= p.family[:n] != family
    # only particles that overlap the parent sphere can touch a fragment inside it
    reach = np.linalg.norm(p.x[:n] - centre, axis=1) < p.radius[:n] + p.radius[parent]
    partners = ContactPartners(sim, others & reach)
    moved = 0
    for k in range(positions.shape[0]):
        cap = 0.5 * masses[k] * speed**2
        rk = float(radii[k])
        start = positions[k].copy()
        if partners.energy(start, rk) <= cap:
            continue
        lo, hi = 0.0, 1.0  # fraction of the way from the centre to the placed position
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if partners.energy(centre + mid * (start - centre), rk) <= cap:
                lo = mid
            else:
                hi = mid
        positions[k] = centre + lo * (start - centre)
        moved += 1
    return moved


def fragments_kinetic_energy(masses: np.ndarray, velocities: np.ndarray, radii: np.ndarray,
                             omega: np.ndarray) -> float:
    """Translational plus rotational kinetic energy (J) of fragments spinning at ``omega``.

    ``1/2 sum m_k |v_k|^2 + 1/5 sum m_k r_k^2 |omega|^2`` for masses (k,) kg, velocities
    (k, 3) m/s, radii (k,) m and the common spin ``omega`` (3,) rad/s.
    """
    return 0.5 * float(masses @ np.sum(velocities**2, axis=1)) + 0.2 * float(
        np.sum(masses * radii**2)) * float(omega @ omega)
