"""Placement of the fragments of a broken particle (GitHub issue 4, "Break events in the DEM").

When a particle's contact force reaches its strength, the event scheduler replaces the parent
sphere by spherical fragments whose diameters come from the breakage-function sampler
(:class:`dem.protocols.FragmentSampler`: ``fragments(rng, parent_diameter, d_min)`` returns the
fragment diameters and the fines volume below the smallest simulated size ``d_min``; the paper,
Singh, McGlinchey & Crapper, used 1 mm). This module only decides *where* the fragments go and
*how* they move; it is pure (no engine state) and is called once per break event.

Placement
---------
Every fragment sphere lies inside the parent sphere,
``|x_k - c| + r_k <= R`` (up to rounding, about ``1e-15 R``). Hence a fragment's overlap with any
neighbour or wall is never larger than the parent's overlap there: no fragment leaves the
container, and neighbour contacts cannot store more elastic energy than the parent held.

The fragments carry the parent's whole volume minus the fines, so for any realistic set their
solid fraction inside the parent sphere is far above what spheres can pack (about 0.64): overlaps
among siblings are unavoidable (three fragments of 0.69 ``d_p`` already cannot fit without
overlap). The engine therefore skips contacts between overlapping siblings (same ``family`` id)
until they separate; placement only *minimises* the sibling overlap and reports the largest
remaining one. The positions are found by a deterministic projected repulsion (position-based
dynamics) started from random points drawn from the caller's generator:

1. draw each centre uniformly in its admissible ball ``|x_k - c| <= R - r_k``;
2. repeat up to ``iterations`` sweeps (projected gradient descent on the sum of squared
   sibling overlaps): every overlapping pair pushes its two members apart along their line of
   centres by the overlap, split inversely to mass (the smaller fragment moves more); each
   centre moves by the mean of its pushes; the set is shifted so its mass-weighted centroid is
   at ``c``; each centre is projected back into its admissible ball; stop early when no centre
   moved by more than ``tolerance * R``;
3. shift the set so the fragments' mass-weighted centroid ``x_bar`` equals ``c``. If the full
   shift would move a fragment out of the parent, the largest feasible fraction of it is applied
   and the remaining distance ``|x_bar - c|`` is reported as ``centroid_offset``.

One fragment is placed at the centre; zero fragments (everything below ``d_min``) is allowed.

Velocities and conservation
---------------------------
The fragments continue the rigid-body motion of the parent,

    v_k = v_p + omega_p x (x_k - x_bar),    omega_k = omega_p,

so ``sum m_k v_k = (sum m_k) v_p`` (a residual of rounding size is removed by a uniform
correction), and the fines, of mass ``m_fines = m_p - sum m_k``, carry ``m_fines v_p`` into the
fines reservoir. Mass and linear momentum are therefore conserved to rounding (1e-12 relative,
tested). The fines reservoir is part of the mass balance and goes to the pan of the sieve
analysis; it is thought of as located at the parent's centre.

Angular momentum is **not** conserved exactly. About the parent's centre the parent holds
``L_p = 2/5 m_p R^2 omega_p``; afterwards the fragments hold their orbital part
``sum m_k (x_k - c) x v_k`` plus their spins ``sum 2/5 m_k r_k^2 omega_p`` and the fines hold
nothing. The fragments' moment of inertia about ``c`` differs from the parent's (it is smaller
when the fragments fill the parent without overlap, since the fines and the gaps are missing,
but overlapping fragments near the surface can make it larger), so the change
``L_after - L_p`` is computed and returned, as is the kinetic energy (translational +
rotational) before and after. A parent that does not spin loses or gains no kinetic energy
(fines counted with ``1/2 m_fines |v_p|^2``); a spinning one changes by
``1/2 omega_p . (I_fragments - I_p) omega_p``. The energy an event injects is thus bounded by
the contact energy the parent already held (containment) plus this measured kinetic change;
sibling overlaps inject none because the engine skips those contacts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dem._jit import njit
from dem.errors import DemInputError

__all__ = ["FragmentPlacement", "FragmentationError", "place_fragments"]

#: Relative tolerance of the volume balance ``sum(pi/6 d^3) + fines == pi/6 d_p^3`` accepted
#: from the fragment sampler (its contract promises 1e-12).
VOLUME_RTOL = 1e-12

#: Containment ``|x_k - c| + r_k <= R`` holds to this fraction of ``R`` (rounding allowance).
_CONTAINMENT_SLACK = 1e-14


class FragmentationError(DemInputError):
    """Invalid input to fragment placement (a :class:`dem.errors.DemInputError`, so a
    ``ValueError``)."""


@dataclass(frozen=True)
class FragmentPlacement:
    """Fragments that replace one broken parent, and the bookkeeping of the event.

    Attributes
    ----------
    positions : ndarray, shape (k, 3)
        Fragment centres [m], each sphere inside the parent sphere.
    velocities : ndarray, shape (k, 3)
        Fragment velocities [m/s], rigid-body motion of the parent.
    angular_velocities : ndarray, shape (k, 3)
        Fragment spins [rad/s], all equal to the parent's.
    radii : ndarray, shape (k,)
        Fragment radii [m] (half the sampled diameters, same order).
    masses : ndarray, shape (k,)
        Fragment masses [kg], ``density * pi/6 d^3``.
    fines_mass : float
        Mass sent to the fines reservoir [kg], ``m_p - sum(masses)`` (>= 0).
    max_sibling_overlap : float
        Largest overlap between two fragments divided by the smaller radius [-] (0 if none).
    centroid_offset : float
        Distance between the fragments' mass-weighted centroid and the parent centre [m].
    angular_momentum_change : ndarray, shape (3,)
        ``L_after - L_before`` about the parent centre [kg m^2/s] (fines carry none).
    kinetic_energy_before : float
        Parent's translational + rotational kinetic energy [J].
    kinetic_energy_after : float
        Fragments' translational + rotational kinetic energy plus ``fines_kinetic_energy`` [J].
    fines_kinetic_energy : float
        ``1/2 fines_mass |v_p|^2`` [J], carried into the reservoir.
    fines_momentum : ndarray, shape (3,)
        ``fines_mass * v_p`` [kg m/s], carried into the reservoir.
    iterations : int
        Repulsion sweeps performed.
    """

    positions: np.ndarray
    velocities: np.ndarray
    angular_velocities: np.ndarray
    radii: np.ndarray
    masses: np.ndarray
    fines_mass: float
    max_sibling_overlap: float
    centroid_offset: float
    angular_momentum_change: np.ndarray
    kinetic_energy_before: float
    kinetic_energy_after: float
    fines_kinetic_energy: float
    fines_momentum: np.ndarray
    iterations: int

    @property
    def n_fragments(self) -> int:
        """Number of fragments ``k``."""
        return int(self.radii.shape[0])

    @property
    def kinetic_energy_change(self) -> float:
        """``kinetic_energy_after - kinetic_energy_before`` [J]."""
        return self.kinetic_energy_after - self.kinetic_energy_before


# ---------------------------------------------------------------------------------------------
# kernels


@njit
def _relax(positions, radii, masses, limits, iterations, step_tolerance, push, count):
    """Projected repulsion of spheres inside a sphere centred at the origin (in place).

    Jacobi sweeps of projected gradient descent on ``1/2 sum overlap_ij^2``: every overlapping
    pair contributes a push of its overlap along the line of centres, shared inversely to mass;
    each centre moves by the mean of its pushes (a step that stays stable however many siblings
    press on it), then the set is re-centred on its mass-weighted centroid and every centre is
    projected back into its admissible ball. A fixed point has each centre's net push normal to
    its ball (a constrained equilibrium).

    Parameters
    ----------
    positions : float64 (k, 3)   centres relative to the parent centre, modified in place
    radii, masses : float64 (k,)
    limits : float64 (k,)        admissible distance of each centre from the origin
    iterations : int             maximum number of sweeps
    step_tolerance : float       stop when no centre moved farther than this in a sweep
    push : float64 (k, 3)        scratch, and count : float64 (k,) scratch (allocated by the
                                 caller: kernels without array allocations compile faster)

    Returns
    -------
    int  number of sweeps performed
    """
    k = positions.shape[0]
    total_mass = 0.0
    for i in range(k):
        total_mass += masses[i]
    sweeps = 0
    for _ in range(iterations):
        sweeps += 1
        push[:] = 0.0
        count[:] = 0.0
        for i in range(k - 1):
            ri = radii[i]
            for j in range(i + 1, k):
                reach = ri + radii[j]
                dx = positions[j, 0] - positions[i, 0]
                dy = positions[j, 1] - positions[i, 1]
                dz = positions[j, 2] - positions[i, 2]
                d2 = dx * dx + dy * dy + dz * dz
                if d2 >= reach * reach:
                    continue
                dist = np.sqrt(d2)
                if dist < 1e-12 * reach:  # coincident centres: separate along a fixed axis
                    dx, dy, dz, dist = 1.0, 0.0, 0.0, 1.0
                overlap = reach - np.sqrt(d2)
                share_i = masses[j] / (masses[i] + masses[j])
                share_j = 1.0 - share_i
                sx, sy, sz = dx / dist * overlap, dy / dist * overlap, dz / dist * overlap
                push[i, 0] -= sx * share_i
                push[i, 1] -= sy * share_i
                push[i, 2] -= sz * share_i
                push[j, 0] += sx * share_j
                push[j, 1] += sy * share_j
                push[j, 2] += sz * share_j
                count[i] += 1.0
                count[j] += 1.0
        for i in range(k):
            if count[i] > 0.0:
                for a in range(3):
                    positions[i, a] += push[i, a] / count[i]
        # re-centre the mass-weighted centroid on the parent centre
        for a in range(3):
            centroid = 0.0
            for i in range(k):
                centroid += masses[i] * positions[i, a]
            centroid /= total_mass
            for i in range(k):
                positions[i, a] -= centroid
                n_push = count[i] if count[i] > 1.0 else 1.0  # max(count, 1), no builtin
                push[i, a] = positions[i, a] - push[i, a] / n_push + centroid
        # project back into the admissible balls and measure the largest move
        largest = 0.0
        for i in range(k):
            n2 = positions[i, 0] ** 2 + positions[i, 1] ** 2 + positions[i, 2] ** 2
            if n2 > limits[i] * limits[i]:
                scale = limits[i] / np.sqrt(n2)
                for a in range(3):
                    positions[i, a] *= scale
            move2 = 0.0
            for a in range(3):
                move2 += (positions[i, a] - push[i, a]) ** 2
            if move2 > largest:
                largest = move2
        if np.sqrt(largest) <= step_tolerance:
            break
    return sweeps


@njit
def _recentre(positions, masses, limits, slack, iterations, centroid):
    """Move the mass-weighted centroid onto the origin while keeping every centre admissible.

    Alternating projections (in the mass-weighted metric) onto the affine set ``sum m x = 0``
    (a uniform shift) and onto the balls ``|x_k| <= limits_k (1 - 1e-10)``; both are convex and
    meet at the origin, so the iteration converges. It stops as soon as the exact shift to the
    centroid keeps every centre within ``limits_k + slack``, applies it and returns the number of
    iterations; returns -1 (positions left admissible, centroid off) if none was found.
    ``centroid`` (3,) is scratch.
    """
    k = positions.shape[0]
    total_mass = 0.0
    for i in range(k):
        total_mass += masses[i]
    for it in range(iterations):
        for a in range(3):
            c = 0.0
            for i in range(k):
                c += masses[i] * positions[i, a]
            centroid[a] = c / total_mass
        feasible = True
        for i in range(k):
            n2 = 0.0
            for a in range(3):
                n2 += (positions[i, a] - centroid[a]) ** 2
            if np.sqrt(n2) > limits[i] + slack:
                feasible = False
                break
        for i in range(k):
            for a in range(3):
                positions[i, a] -= centroid[a]
        if feasible:
            return it + 1
        for i in range(k):
            inner = limits[i] * (1.0 - 1e-10)
            n2 = positions[i, 0] ** 2 + positions[i, 1] ** 2 + positions[i, 2] ** 2
            if n2 > inner * inner:
                scale = inner / np.sqrt(n2)
                for a in range(3):
                    positions[i, a] *= scale
    return -1


@njit
def _max_overlap_ratio(positions, radii):
    """Largest ``(r_i + r_j - |x_i - x_j|) / min(r_i, r_j)`` over pairs, 0 if no overlap."""
    k = positions.shape[0]
    worst = 0.0
    for i in range(k - 1):
        for j in range(i + 1, k):
            d2 = 0.0
            for a in range(3):
                d2 += (positions[j, a] - positions[i, a]) ** 2
            smaller = radii[i] if radii[i] < radii[j] else radii[j]
            ratio = (radii[i] + radii[j] - np.sqrt(d2)) / smaller
            if ratio > worst:
                worst = ratio
    return worst


# ---------------------------------------------------------------------------------------------
# helpers


def _vector(value, name: str) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise FragmentationError(f"{name} must be 3 finite numbers, got {value!r}")
    return array


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of (..., 3) arrays (broadcast), with its arithmetic (``a1 b2 - a2 b1``, ...)
    but without its per-call overhead (about 80 us, twice per break event)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _positive(value, name: str) -> float:
    number = float(value)
    if not (np.isfinite(number) and number > 0.0):
        raise FragmentationError(f"{name} must be a positive finite number, got {value!r}")
    return number


# ---------------------------------------------------------------------------------------------
# public


def place_fragments(
    rng: np.random.Generator,
    parent_position: np.ndarray,
    parent_radius: float,
    parent_velocity: np.ndarray,
    parent_angular_velocity: np.ndarray,
    density: float,
    fragment_diameters: np.ndarray,
    fines_volume: float,
    *,
    iterations: int = 200,
    tolerance: float = 1e-6,
) -> FragmentPlacement:
    """Place the fragments of a broken parent inside it and give them the parent's motion.

    Parameters
    ----------
    rng : numpy.random.Generator
        Seeded generator; only the starting points of the repulsion are drawn from it.
    parent_position : array_like, shape (3,)
        Parent centre ``c`` [m].
    parent_radius : float
        Parent radius ``R`` [m].
    parent_velocity, parent_angular_velocity : array_like, shape (3,)
        Parent velocity ``v_p`` [m/s] and spin ``omega_p`` [rad/s].
    density : float
        Solid density [kg/m^3], the same for parent and fragments.
    fragment_diameters : array_like, shape (k,)
        Fragment diameters [m] from the fragment sampler, ``0 < d_k <= 2R``; ``k`` may be 0.
    fines_volume : float
        Volume below the smallest simulated size [m^3], ``>= 0``, with
        ``sum(pi/6 d_k^3) + fines_volume == 4/3 pi R^3`` to :data:`VOLUME_RTOL`.
    iterations : int, optional
        Maximum number of repulsion sweeps (default 200).
    tolerance : float, optional
        The repulsion stops when no centre moves more than ``tolerance * R`` in a sweep.

    Returns
    -------
    FragmentPlacement

    Raises
    ------
    FragmentationError
        On non-finite or non-positive scalars, vectors not of shape (3,), a fragment larger
        than the parent, negative fines, or a volume balance off by more than
        :data:`VOLUME_RTOL`.
    """
    centre = _vector(parent_position, "parent_position")
    velocity = _vector(parent_velocity, "parent_velocity")
    omega = _vector(parent_angular_velocity, "parent_angular_velocity")
    radius = _positive(parent_radius, "parent_radius")
    density = _positive(density, "density")
    diameters = np.asarray(fragment_diameters, dtype=np.float64)
    if diameters.ndim != 1:
        raise FragmentationError(f"fragment_diameters must be 1-D, got shape {diameters.shape}")
    if not np.all(np.isfinite(diameters)) or np.any(diameters <= 0.0):
        raise FragmentationError("fragment_diameters must be positive and finite")
    if diameters.size and diameters.max() > 2.0 * radius * (1.0 + VOLUME_RTOL):
        raise FragmentationError(
            f"a fragment of diameter {diameters.max():.6g} m is larger than its parent "
            f"({2.0 * radius:.6g} m)"
        )
    fines_volume = float(fines_volume)
    if not (np.isfinite(fines_volume) and fines_volume >= 0.0):
        raise FragmentationError(f"fines_volume must be finite and >= 0, got {fines_volume!r}")
    parent_volume = 4.0 / 3.0 * np.pi * radius**3
    fragment_volumes = np.pi / 6.0 * diameters**3
    imbalance = float(fragment_volumes.sum()) + fines_volume - parent_volume
    if abs(imbalance) > VOLUME_RTOL * parent_volume:
        raise FragmentationError(
            f"fragment + fines volume differs from the parent's by {imbalance / parent_volume:.3g} "
            f"(relative); the fragment sampler must conserve volume to {VOLUME_RTOL:g}"
        )
    iterations = int(iterations)
    if iterations < 0:
        raise FragmentationError(f"iterations must be >= 0, got {iterations}")
    tolerance = float(tolerance)
    if not (np.isfinite(tolerance) and tolerance >= 0.0):
        raise FragmentationError(f"tolerance must be finite and >= 0, got {tolerance!r}")

    # prepare
    k = diameters.size
    radii = 0.5 * diameters
    masses = density * fragment_volumes
    parent_mass = density * parent_volume
    fines_mass = max(parent_mass - float(masses.sum()), 0.0)
    limits = np.maximum(radius - radii, 0.0)

    # place (relative to the parent centre)
    sweeps = 0
    relative = np.zeros((k, 3))
    if k > 1:
        directions = rng.standard_normal((k, 3))
        norms = np.linalg.norm(directions, axis=1)
        norms[norms == 0.0] = 1.0
        relative = directions / norms[:, None] * (limits * rng.random(k) ** (1.0 / 3.0))[:, None]
        sweeps = int(_relax(relative, radii, masses, limits, iterations, tolerance * radius,
                            np.empty((k, 3)), np.empty(k)))
        _recentre(relative, masses, limits, _CONTAINMENT_SLACK * radius, 10_000, np.empty(3))
    max_overlap = float(_max_overlap_ratio(relative, radii)) if k > 1 else 0.0
    positions = centre + relative

    # motion: rigid body about the fragments' own centroid
    fragment_mass = float(masses.sum())
    if k:
        centroid = masses @ relative / fragment_mass
        lever = relative - centroid
        velocities = velocity + _cross(omega, lever)
        residual = masses @ velocities - fragment_mass * velocity
        velocities = velocities - residual / fragment_mass
    else:
        centroid = np.zeros(3)
        velocities = np.zeros((0, 3))
    spins = np.empty((k, 3))
    spins[:] = omega

    # bookkeeping
    parent_inertia = 0.4 * parent_mass * radius**2
    momentum_after = (
        np.sum(masses[:, None] * _cross(relative, velocities), axis=0)
        + 0.4 * np.sum(masses * radii**2) * omega
    )
    angular_momentum_change = momentum_after - parent_inertia * omega
    kinetic_before = 0.5 * parent_mass * float(velocity @ velocity) + 0.5 * parent_inertia * float(
        omega @ omega
    )
    fines_kinetic = 0.5 * fines_mass * float(velocity @ velocity)
    kinetic_after = (
        0.5 * float(np.sum(masses * np.einsum("ij,ij->i", velocities, velocities)))
        + 0.2 * float(np.sum(masses * radii**2)) * float(omega @ omega)
        + fines_kinetic
    )

    arrays = [positions, velocities, spins, radii, masses, angular_momentum_change]
    fines_momentum = fines_mass * velocity
    for array in [*arrays, fines_momentum]:
        array.setflags(write=False)
    return FragmentPlacement(
        positions=positions,
        velocities=velocities,
        angular_velocities=spins,
        radii=radii,
        masses=masses,
        fines_mass=fines_mass,
        max_sibling_overlap=max_overlap,
        centroid_offset=float(np.linalg.norm(centroid)),
        angular_momentum_change=angular_momentum_change,
        kinetic_energy_before=kinetic_before,
        kinetic_energy_after=kinetic_after,
        fines_kinetic_energy=fines_kinetic,
        fines_momentum=fines_momentum,
        iterations=sweeps,
    )
