"""Breakage function: the fragment-size distribution of a broken particle (paper Eqs 4-7).

``B(x) = x^c`` with ``x = d_f / d_max`` (Eq 4) is the cumulative mass fraction of the
fragments smaller than ``d_f``; ``d_max`` is the largest fragment, ``c`` an empirical
parameter (Table 5).

From measured Feret diameters (paper, Eqs 5-7): each fragment's relative mass is that of a
sphere of its Feret diameter, ``m_rel = (d_f/d_p)^3`` (Eq 6); because real fragments are
not spheres the ``m_rel`` sum to more than one, so they are normalised,
``m_norm = m_rel / sum(m_rel)`` (Eq 7). ``c`` is fitted per broken particle by least squares
of ``x^c`` to the cumulative normalised mass at each distinct fragment size (Fig 6) and
summarised per material as range and mean (Table 5).

Largest-fragment ratio ``dmax_ratio = d_max / d_p``. A sampler of *spheres* that conserves
the parent's volume needs the sphere-equivalent ratio: a fragment of normalised mass
``m_norm`` is the sphere of diameter ``d_p m_norm^(1/3)``, so per particle
``dmax_ratio = m_norm,max^(1/3)`` (the Feret ratio ``d_f,max/d_p`` of non-spheres would not
conserve volume). Note ``x = d_f/d_max`` is the same for Feret and sphere-equivalent sizes.

Fragment sampler (:meth:`BreakageFunction.fragments`) -- "mass-space tiling". Mass space is
``s = B(x)`` in ``[0, 1]`` (the cumulative mass fraction, so ``x = s^(1/c)``); a fragment of
size ``x`` occupies a width ``w(x) = (dmax_ratio x)^3`` of it (its volume fraction of the
parent). Starting from the top ``e = 1``, each fragment's label ``s`` sits at a uniform
random position inside its own interval ``[e - w(x(s)), e]`` (``s + v w(x(s)) = e``,
``v ~ U(0, 1)``, solved for ``s``), then ``e -= w``. Were ``w`` independent of ``s`` this
would make the mass-weighted label density exactly uniform, i.e. the pooled mass
distribution exactly ``B``; with ``w`` varying slowly across one interval it is so to second
order only while one fragment is a small part of the parent. Measured sup distance between
the pooled mass CDF and ``x^c``: ~0.002 for ``dmax_ratio^3 = 0.027``, 0.01-0.065 for the
paper's materials (largest fragment 23-46 % of the parent): a few volume-conserving spheres
cannot follow the smooth ``x^c`` exactly (their per-parent CDF is a step function, as is
the paper's own per-particle data). Documented accuracy: sup <= 0.2 dmax_ratio^3.

Tiling stops at the first label below ``B(d_min/d_max)``;
the mass below the last fragment is the fines (mass below ``d_min``), or, when one whole
fragment of the drawn size does not fit in the rest, the rest becomes one last fragment
(when it is at least ``d_min``) or fines. Volume is conserved exactly: fines =
parent volume - sum of fragment volumes (>= 0, exact up to one rounding).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from multiscale._jit import njit
from multiscale.errors import MultiscaleError

__all__ = [
    "BreakageFit",
    "BreakageFunction",
    "fit_breakage",
    "fit_c",
    "normalised_mass",
    "relative_mass",
]

_MAX_FRAGMENTS = 1_000_000


@njit
def _tile_kernel(uniforms, e, c, r3, s_min, out_x):
    """Tile mass space from ``e`` downwards with one uniform per fragment.

    Parameters: ``uniforms`` (m,) in [0, 1); ``e`` the current top of mass space; ``c``;
    ``r3 = dmax_ratio^3``; ``s_min = (d_min/d_max)^c``; ``out_x`` (m,) receives x = d/d_max.

    Returns ``(k, e, status)``: fragments written, new top, status 0 = uniforms exhausted,
    1 = done (the rest ``e`` is fines), 2 = done with a last fragment holding the rest
    (already written, e = 0).
    """
    p = 3.0 / c
    k = 0
    for i in range(uniforms.size):
        v = uniforms[i]
        # solve g(s) = s + v r3 s^p - e = 0 on [0, e]; g increasing, g(0) <= 0 <= g(e)
        lo, hi = 0.0, e
        s = e
        for _ in range(200):
            sp = s**p
            g = s + v * r3 * sp - e
            if g > 0.0:
                hi = s
            else:
                lo = s
            dg = 1.0 + v * r3 * p * sp / s if s > 0.0 else 1.0
            s_new = s - g / dg
            if not (lo < s_new < hi):
                s_new = 0.5 * (lo + hi)
            if abs(s_new - s) <= 1e-15 * e or hi - lo <= 1e-15 * e:
                s = s_new
                break
            s = s_new
        if s < s_min:
            return k, e, 1
        w = r3 * s**p
        if w > e:  # a whole fragment of this size does not fit in the rest
            x_rest = (e / r3) ** (1.0 / 3.0)
            if x_rest**c >= s_min:
                out_x[k] = x_rest
                return k + 1, 0.0, 2
            return k, e, 1
        out_x[k] = s ** (1.0 / c)
        k += 1
        e -= w
    return k, e, 0


@dataclass(frozen=True)
class BreakageFunction:
    """``B = (d_f / d_max)^c`` (Eq 4) with ``d_max = dmax_ratio * d_p``, and its sampler.

    Parameters
    ----------
    c : float
        Breakage parameter (Table 5), > 0.
    dmax_ratio : float
        Sphere-equivalent largest-fragment ratio ``d_max/d_p`` in (0, 1] (module docstring).
    dmax_ratio_samples : tuple of float, optional
        Per-particle ratios (e.g. from :func:`fit_breakage`); when given, each parent draws
        one of them at random instead of using ``dmax_ratio``.
    """

    c: float
    dmax_ratio: float
    dmax_ratio_samples: tuple = field(default=(), repr=False)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.c) and self.c > 0):
            raise MultiscaleError(f"breakage parameter c must be > 0, got {self.c}")
        ratios = (self.dmax_ratio, *self.dmax_ratio_samples)
        if not all(np.isfinite(r) and 0 < r <= 1 for r in ratios):
            raise MultiscaleError(f"dmax_ratio must be in (0, 1], got {ratios}")
        object.__setattr__(self, "c", float(self.c))
        object.__setattr__(self, "dmax_ratio", float(self.dmax_ratio))
        object.__setattr__(self, "dmax_ratio_samples",
                           tuple(float(r) for r in self.dmax_ratio_samples))

    def cumulative(self, x) -> np.ndarray:
        """``B(x) = x^c``, ``x = d_f/d_max`` clipped to [0, 1]: mass fraction below ``x``."""
        return np.clip(np.asarray(x, dtype=float), 0.0, 1.0) ** self.c

    def expected_fragment_count(self, d_min_ratio: float, dmax_ratio: float | None = None
                                ) -> float:
        """Expected number of fragments >= ``d_min`` per parent, ``d_min_ratio = d_min/d_max``.

        ``E[N] = int_{x_min}^1 B'(x) / (dmax_ratio x)^3 dx`` (mass density over fragment
        volume fraction), the number the tiling sampler draws on average.
        """
        r = self.dmax_ratio if dmax_ratio is None else dmax_ratio
        c, x0 = self.c, min(max(d_min_ratio, 0.0), 1.0)
        if x0 >= 1.0:
            return 0.0
        if abs(c - 3.0) < 1e-12:
            return c / r**3 * -math.log(x0) if x0 > 0 else math.inf
        if x0 == 0.0 and c < 3.0:
            return math.inf
        return c / r**3 * (1.0 - x0 ** (c - 3.0)) / (c - 3.0)

    def fragments(
        self, rng: np.random.Generator, parent_diameter: float, d_min: float
    ) -> tuple[np.ndarray, float]:
        """Fragment diameters of one broken parent, volume-conserving (module docstring).

        Parameters
        ----------
        rng : numpy.random.Generator
        parent_diameter : float
            ``d_p`` (m), > 0.
        d_min : float
            Smallest simulated fragment (m), > 0. Mass in smaller fragments is fines.

        Returns
        -------
        diameters : ndarray, shape (k,)
            Fragment diameters (m), ``d_min <= d <= dmax_ratio * d_p``, in drawing order
            (largest first, roughly descending).
        fines_volume : float
            Volume (m^3) below ``d_min``; ``sum(pi/6 d^3) + fines_volume == pi/6 d_p^3``.
        """
        d_p, d_min = float(parent_diameter), float(d_min)
        if not (np.isfinite(d_p) and d_p > 0):
            raise MultiscaleError(f"parent_diameter must be > 0 m, got {parent_diameter}")
        if not (np.isfinite(d_min) and d_min > 0):
            raise MultiscaleError(f"d_min must be > 0 m, got {d_min}")
        r = self.dmax_ratio
        if self.dmax_ratio_samples:
            r = self.dmax_ratio_samples[rng.integers(len(self.dmax_ratio_samples))]
        d_max = r * d_p
        v_parent = math.pi / 6.0 * d_p**3
        if d_min > d_max:
            return np.empty(0), v_parent
        x_min = d_min / d_max
        expected = self.expected_fragment_count(x_min, r)
        if expected > _MAX_FRAGMENTS:
            raise MultiscaleError(
                f"d_min = {d_min:g} m would give ~{expected:.3g} fragments; raise d_min")
        r3, s_min = r**3, x_min**self.c
        chunk = int(1.5 * expected) + 8
        pieces, e = [], 1.0
        while True:
            out = np.empty(chunk)
            k, e, status = _tile_kernel(rng.random(chunk), e, self.c, r3, s_min, out)
            pieces.append(out[:k])
            if status != 0:
                break
        x = pieces[0] if len(pieces) == 1 else np.concatenate(pieces)
        diameters = np.clip(x * d_max, d_min, d_max)
        fines = v_parent - float(np.sum(math.pi / 6.0 * diameters**3))
        return diameters, max(fines, 0.0)


# --------------------------------------------------------------------------------------
# Eqs 5-7 and the fits
# --------------------------------------------------------------------------------------
def relative_mass(feret, parent_diameter) -> np.ndarray:
    """Eq (6): ``m_rel = (d_f / d_p)^3`` (spheres of the Feret diameters, same density)."""
    feret = np.asarray(feret, dtype=float)
    d_p = np.asarray(parent_diameter, dtype=float)
    if np.any(~np.isfinite(feret)) or np.any(feret <= 0):
        raise MultiscaleError("fragment sizes must be finite and > 0")
    if np.any(~np.isfinite(d_p)) or np.any(d_p <= 0):
        raise MultiscaleError("parent diameters must be finite and > 0")
    return (feret / d_p) ** 3


def normalised_mass(feret, parent_diameter=1.0) -> np.ndarray:
    """Eq (7): ``m_norm = m_rel / sum(m_rel)`` over one parent's fragments, shape (k,)."""
    m_rel = relative_mass(feret, parent_diameter)
    return m_rel / m_rel.sum()


def _cumulative_points(fragment_sizes):
    sizes = np.asarray(fragment_sizes, dtype=float).ravel()
    m = normalised_mass(sizes)
    distinct, inverse = np.unique(sizes, return_inverse=True)
    cum = np.cumsum(np.bincount(inverse, weights=m))
    return distinct / distinct[-1], cum


def fit_c(fragment_sizes) -> tuple[float, float]:
    """Fit ``c`` of Eq (4) to one broken particle's fragments (paper Fig 6).

    Least squares of ``x^c`` to the cumulative normalised mass (Eq 7) at each distinct
    fragment size, ``x = d_f / d_f,max`` (the largest point, x = 1, B = 1, included).

    Parameters
    ----------
    fragment_sizes : ndarray, shape (k,)
        Feret diameters of the fragments (any length unit).

    Returns
    -------
    c, r2 : float
        The parameter and the coefficient of determination of the cumulative mass.
    """
    x, cum = _cumulative_points(fragment_sizes)
    if x.size < 2:
        raise MultiscaleError("fitting c needs fragments of at least two distinct sizes")
    logx = np.log(x)

    def sse(log_c):
        return float(np.sum((np.exp(np.exp(log_c) * logx) - cum) ** 2))

    lo, hi = math.log(1e-3), math.log(1e3)
    res = optimize.minimize_scalar(sse, bounds=(lo, hi), method="bounded",
                                   options={"xatol": 1e-10})
    log_c = float(res.x)
    # the sum of squares can have two minima in log c, and the bounded search may settle in
    # the worse (sizes 5, 2.84, 3.83, 4.88: c = 7.58, SSE 0.0633, where c = 16.97 gives
    # 0.0628): a grid of the whole range finds the best basin, refined there; a search that
    # found it is kept as it was
    grid = np.linspace(lo, hi, 241)
    values = np.sum((np.exp(np.exp(grid)[:, None] * logx[None, :]) - cum) ** 2, axis=1)
    k = int(np.argmin(values))
    if values[k] < sse(log_c) * (1.0 - 1e-9):
        near = optimize.minimize_scalar(sse, bounds=(grid[max(k - 1, 0)],
                                                     grid[min(k + 1, grid.size - 1)]),
                                        method="bounded", options={"xatol": 1e-10})
        log_c = float(near.x) if near.fun <= values[k] else float(grid[k])
    c = math.exp(log_c)
    ss_tot = float(np.sum((cum - cum.mean()) ** 2))
    r2 = 1.0 - sse(log_c) / ss_tot if ss_tot > 0 else float("nan")
    return c, r2


@dataclass(frozen=True)
class BreakageFit:
    """Per-particle and per-material breakage parameters (Table 5).

    Attributes
    ----------
    particle_id, parent_diameter, c, r2, n_fragments, dmax_ratio : ndarray, shape (p,)
        One entry per fitted particle; ``dmax_ratio = m_norm,max^(1/3)`` (sphere-equivalent).
    c_range : tuple(float, float)
    c_mean : float
        The paper's summary (Table 5).
    dmax_ratio_mean : float
    skipped : tuple
        Ids of particles with fewer than two distinct fragment sizes (c undefined).
    """

    particle_id: np.ndarray
    parent_diameter: np.ndarray
    c: np.ndarray
    r2: np.ndarray
    n_fragments: np.ndarray
    dmax_ratio: np.ndarray
    skipped: tuple = ()

    @property
    def c_range(self) -> tuple[float, float]:
        return float(self.c.min()), float(self.c.max())

    @property
    def c_mean(self) -> float:
        return float(self.c.mean())

    @property
    def dmax_ratio_mean(self) -> float:
        return float(self.dmax_ratio.mean())

    @property
    def function(self) -> BreakageFunction:
        """Table 5's mean ``c`` with the mean sphere-equivalent ``dmax_ratio``."""
        return BreakageFunction(self.c_mean, self.dmax_ratio_mean,
                                tuple(float(r) for r in self.dmax_ratio))


def fit_breakage(particle_id, parent_diameter, fragment_size) -> BreakageFit:
    """Fit ``c`` per broken particle and summarise (Table 5).

    Parameters
    ----------
    particle_id : ndarray, shape (m,)
        Parent of each fragment.
    parent_diameter : ndarray, shape (m,)
        Parent diameter (m) on each fragment's row.
    fragment_size : ndarray, shape (m,)
        Feret diameter (m) of each fragment.
    """
    pid = np.asarray(particle_id).ravel()
    d_p = np.asarray(parent_diameter, dtype=float).ravel()
    size = np.asarray(fragment_size, dtype=float).ravel()
    if not (pid.shape == d_p.shape == size.shape) or pid.size == 0:
        raise MultiscaleError("particle_id, parent_diameter, fragment_size: same non-zero length")
    relative_mass(size, d_p)  # validates
    rows = {name: [] for name in ("particle_id", "parent_diameter", "c", "r2", "n_fragments",
                                  "dmax_ratio")}
    skipped = []
    for p in pid[np.sort(np.unique(pid, return_index=True)[1])]:  # in order of appearance
        sel = pid == p
        if np.unique(size[sel]).size < 2:
            skipped.append(p.item())
            continue
        c, r2 = fit_c(size[sel])
        rows["particle_id"].append(p)
        rows["parent_diameter"].append(d_p[sel][0])
        rows["c"].append(c)
        rows["r2"].append(r2)
        rows["n_fragments"].append(int(sel.sum()))
        rows["dmax_ratio"].append(float(normalised_mass(size[sel]).max() ** (1.0 / 3.0)))
    if not rows["c"]:
        raise MultiscaleError("no particle has fragments of two distinct sizes: c undefined")
    return BreakageFit(**{k: np.asarray(v) for k, v in rows.items()}, skipped=tuple(skipped))
