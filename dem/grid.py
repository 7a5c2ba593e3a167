"""Neighbour search: a cell list builds a Verlet pair list with a skin.

The pair list is flat and grouped by the first particle (CSR: pairs of i are
``pair_start[i]:pair_start[i+1]``, each with ``j > i``), with a shear history per pair. It
holds every pair closer than r_i + r_j + skin; it is rebuilt when a particle has moved more
than skin/2 since the last build, so no contact is missed. Shear histories of pairs present
before and after a rebuild are carried over. The contact's constants are not stored: the
pair loop computes them from the two spheres (:func:`dem.contact._pair_constants`, in
:mod:`dem.contact_block`), which costs less than reading them from a list that 30 000
spheres do not keep in cache.

Cell size = 2 r_max + skin: with 1 mm fragments beside 5 mm parents a cell holds more small
particles, but each candidate test is a few flops and rebuilds are rare (every ~skin/2 of
motion), so a single-level grid stays efficient for the size ratios of this project (<= 5).
"""

from __future__ import annotations

import math

import numpy as np

from dem._jit import njit


def cell_order(x: np.ndarray, box: np.ndarray, cell_size: float) -> np.ndarray:
    """Particles in rows of cells of the search grid: the order in which the pair loop runs
    fastest.

    With the axes ranked by the particles' extent (``a0`` the longest, ``a2`` the shortest),
    the particles are ordered by their cell along ``a0`` (slowest), then by their cell
    along ``a2``, then by their coordinate along ``a1``: each row of cells along ``a1`` is
    swept in order, and each thread's range of particles is a slab across the longest axis,
    whose faces (where pairs cross from one range into the next) are the smallest.

    Parameters
    ----------
    x : ndarray, shape (n, 3)
        Positions (m), inside ``box``.
    box : ndarray, shape (2, 3)
        Lower and upper corner of the search grid (m).
    cell_size : float
        Edge of a cell (m), as :func:`_sort_into_cells` divides ``box``.

    Returns
    -------
    order : ndarray of int64, shape (n,)
        ``order[k]`` is the particle that comes k-th (ties by index).

    On 30 000 spheres of a flat bed numbered at random (``studies/benchmarks/numbering.py``,
    one process, orders taking turns, particle-steps per second on one / two threads): this
    order 1.28e7 / 2.2e7, the benchmark's tile order 1.18e7 / 2.17e7; the cells numbered x
    fastest (LAMMPS's ``atom_modify sort`` bins) 9.5e6 with the particles of a cell in
    index order and 1.25e7 / 1.67e7 with them by x (slabs across the short axis cut many
    pairs on two threads); rows along the short axis 8.6e6 on one; a Morton (Z-curve)
    order, which puts a pair's two spheres closest in the arrays (median 8 rows apart),
    8.5e6; at random 6.2e6 / 6.5e6.
    """
    x = np.asarray(x, dtype=float)
    n_cells = np.maximum(((box[1] - box[0]) / cell_size).astype(np.int64), 1)
    edge = (box[1] - box[0]) / n_cells
    ijk = np.clip(np.floor((x - box[0]) / edge).astype(np.int64), 0, n_cells - 1)
    extent = x.max(axis=0) - x.min(axis=0) if x.shape[0] else np.zeros(3)
    a0, a1, a2 = np.argsort(-extent, kind="stable")
    return np.lexsort((x[:, a1], ijk[:, a2], ijk[:, a0])).astype(np.int64)


@njit
def _sort_into_cells(n, x, box, cell_size, err):
    """The cell of each particle and a counting sort of the particles by cell: (cell (n,),
    start (ncell + 1,), order (n,), nx, ny, nz); nx = -1 if a particle is outside ``box`` or
    not finite (err[0] = the first such index). box (2, 3): lower and upper corner of the
    search grid."""
    nx = max(1, int((box[1, 0] - box[0, 0]) / cell_size))
    ny = max(1, int((box[1, 1] - box[0, 1]) / cell_size))
    nz = max(1, int((box[1, 2] - box[0, 2]) / cell_size))
    cx = (box[1, 0] - box[0, 0]) / nx
    cy = (box[1, 1] - box[0, 1]) / ny
    cz = (box[1, 2] - box[0, 2]) / nz
    ncell = nx * ny * nz
    cell = np.empty(n, dtype=np.int64)
    start = np.zeros(ncell + 1, dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        ix = int(math.floor((x[i, 0] - box[0, 0]) / cx))
        iy = int(math.floor((x[i, 1] - box[0, 1]) / cy))
        iz = int(math.floor((x[i, 2] - box[0, 2]) / cz))
        if ix < 0 or iy < 0 or iz < 0 or ix >= nx or iy >= ny or iz >= nz or not (
                x[i, 0] == x[i, 0] and x[i, 1] == x[i, 1] and x[i, 2] == x[i, 2]):
            err[0] = i
            return cell, start, order, -1, ny, nz
        cell[i] = ix + nx * (iy + ny * iz)
    for i in range(n):
        start[cell[i] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    for i in range(n):
        order[fill[cell[i]]] = i
        fill[cell[i]] += 1
    return cell, start, order, nx, ny, nz


@njit
def _old_list(n, pair_j, pair_h, pair_start, n_old, n_built):
    """Copies of the previous list, whose shear histories the new one carries over: (start,
    j, histories, particles it was built for; 0 if there was none)."""
    nb = min(n_built, n)
    return (pair_start[: nb + 1].copy(), pair_j[:n_old].copy(), pair_h[:n_old].copy(),
            nb if n_old > 0 else n - n)


@njit
def _build_pairs(n, x, radius, x_ref, box, cell_size, skin, pair_i, pair_j, pair_h, pair_start,
                 n_old, n_built, err):
    """Rebuild the pair list in place. Returns the new pair count, -1 if the arrays are too
    small (nothing modified; err[1] = pairs needed) or -3 if a particle is outside ``box``
    (err[0] = its index). box (2, 3): lower and upper corner of the search grid. ``n_old``
    pairs of the previous list, built for the first ``n_built`` particles, give the histories.
    :func:`dem.parallel._build_pairs_threads` builds the same list in threads.
    """
    cell, start, order, nx, ny, nz = _sort_into_cells(n, x, box, cell_size, err)
    if nx < 0:
        return -3
    empty_i = np.zeros(1, dtype=np.int64)
    empty_h = np.zeros((1, 3))
    # runtime values, not literals: numba compiles a call with a literal argument once per
    # literal value, so False/True and 0 made two specialisations of _traverse
    count_only, write, zero = n < 0, n >= 0, n - n
    count = _traverse(count_only, zero, n, zero, x, radius, cell, start, order, nx, ny, nz,
                      skin, pair_i, pair_j, pair_h, pair_start, empty_i, empty_i, empty_h, zero)
    if count > pair_i.shape[0]:
        err[1] = count
        return -1
    old_start, old_j, old_h, nb = _old_list(n, pair_j, pair_h, pair_start, n_old, n_built)
    count = _traverse(write, zero, n, zero, x, radius, cell, start, order, nx, ny, nz, skin,
                      pair_i, pair_j, pair_h, pair_start, old_start, old_j, old_h, nb)
    pair_start[n] = count
    for i in range(n):
        x_ref[i, 0] = x[i, 0]
        x_ref[i, 1] = x[i, 1]
        x_ref[i, 2] = x[i, 2]
    return count


@njit
def _traverse(write, i0, i1, count, x, radius, cell, start, order, nx, ny, nz, skin, pair_i,
              pair_j, pair_h, pair_start, old_start, old_j, old_h, n_built):
    """Visit every pair (i, j) closer than r_i + r_j + skin with i0 <= i < i1 (j > i, 27
    cells); count them, or write them from pair ``count`` on (and pair_start[i0:i1]). Returns
    ``count`` plus their number.

    The three cells of a row along x (x fastest in the cell index) are one slice of
    ``order``, so the 27 cells are visited as 9 slices, in the same order; a count adds each
    candidate's test without a branch. At 30 000 spheres in tiles (0.55 per cell) a count
    took 12 ms with a slice per cell and a branch per test and takes 5.4-6.5 ms so, a write
    13 and 8.6-9.7 ms (``studies/benchmarks/README.md``).
    """
    nxy = nx * ny
    for i in range(i0, i1):
        if write:
            pair_start[i] = count
        c = cell[i]
        iz = c // nxy
        iy = (c - iz * nxy) // nx
        ix = c - iz * nxy - iy * nx
        jx0 = max(ix - 1, 0)
        jx1 = min(ix + 1, nx - 1) + 1
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        ri = radius[i]
        for jz in range(max(iz - 1, 0), min(iz + 1, nz - 1) + 1):
            for jy in range(max(iy - 1, 0), min(iy + 1, ny - 1) + 1):
                row = nx * (jy + ny * jz)
                for s in range(start[row + jx0], start[row + jx1]):
                    j = order[s]
                    cut = ri + radius[j] + skin
                    d0 = xi0 - x[j, 0]
                    d1 = xi1 - x[j, 1]
                    d2 = xi2 - x[j, 2]
                    near = (j > i) & (not d0 * d0 + d1 * d1 + d2 * d2 >= cut * cut)  # NaN: near
                    if write and near:
                        pair_i[count] = i
                        pair_j[count] = j
                        pair_h[count, 0] = 0.0
                        pair_h[count, 1] = 0.0
                        pair_h[count, 2] = 0.0
                        if i < n_built:
                            for q in range(old_start[i], old_start[i + 1]):
                                if old_j[q] == j:
                                    pair_h[count, 0] = old_h[q, 0]
                                    pair_h[count, 1] = old_h[q, 1]
                                    pair_h[count, 2] = old_h[q, 2]
                                    break
                    count += near
    return count


@njit
def _wall_constants(n, radius, mass, consts, pw_c):
    """Per-particle wall-contact constants (R* = r, m* = m): kn_c, cn_c, kt_c, ct_c."""
    for i in range(n):
        sr = math.sqrt(radius[i])
        kn_c = 4.0 / 3.0 * consts[1, 0] * sr
        kt_c = 8.0 * consts[1, 1] * sr
        pw_c[i, 0] = kn_c
        pw_c[i, 1] = consts[1, 2] * math.sqrt(kn_c * mass[i])
        pw_c[i, 2] = kt_c
        pw_c[i, 3] = consts[1, 3] * math.sqrt(kt_c * mass[i])
