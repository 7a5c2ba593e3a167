"""Selection function: probability that a particle in a loaded bed breaks.

A particle of diameter ``d`` in a bed under stress ``sigma`` (Pa) breaks when the
*largest* normal contact force on it reaches its strength ``S`` (the DEM's criterion).
The largest contact force is modelled as ``F = X * f_mean(d, sigma)`` with

    f_mean(d, sigma) = alpha * sigma * d^2                       (mean largest force, N)

and ``X >= 0`` a random variable of unit mean, the *shape* of the force distribution:
:class:`ExponentialForce` (the exponential tail ``q(f) ~ exp(-f/<f>)`` of granular force
networks, Radjai et al. 1996; Mueth et al. 1998) by default, or :class:`EmpiricalForce`, a
normalised quantile table measured in a DEM run (the coupling calibrates ``alpha`` and the
shape).  The (cumulative) selection is

    P(d, sigma) = E_X[ P_S(X * f_mean(d, sigma); d) ]                             (*)

with ``P_S(F; d)`` the strength distribution (paper Eqs 1-3, size effect through ``d``).
``(*)`` is the probability that a particle *never loaded before* has broken once the stress
reached ``sigma``; :mod:`pbm.compression` adds the load memory (survivors break again only
above their running maximum load).  ``Selection`` satisfies ``pbm.SelectionFunction``.

Default ``alpha``
-----------------
From the stress of a packing of spheres, ``sigma = phi Z <f_c> / (pi d^2)`` (Cauchy stress
of the contact forces of an isotropic packing, packing fraction ``phi``, coordination number
``Z``), so the mean contact force is ``<f_c> = pi d^2 sigma / (phi Z)``.  The largest of
``Z`` independent exponential contact forces has mean ``H_Z <f_c>`` (harmonic number), so

    alpha = pi H_Z / (phi Z)     (phi = 0.6, Z = 6:  alpha = 2.14)

An estimate only (it treats the axial platen stress as isotropic and the contacts as
independent); the DEM coupling replaces it by a calibrated value.

Quadrature of ``(*)``
---------------------
Exponential shape: trapezoidal rule in ``u = ln x`` on ``[ln x_min, ln x_max]`` with
weights ``h x e^{-x}`` (the integrand is smooth and decays at both ends in ``u``, where the
trapezoidal rule converges exponentially), renormalised so that the weights sum to one and
the nodes have mean exactly one.  Empirical shape: equal-probability midpoints of the
piecewise-linear quantile function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import fft as sp_fft
from scipy import special

from multiscale._jit import njit
from multiscale.errors import MultiscaleError

__all__ = [
    "ContactForceModel",
    "EmpiricalForce",
    "ExponentialForce",
    "Selection",
    "default_alpha",
]


def default_alpha(packing_fraction: float = 0.6, coordination: float = 6.0) -> float:
    """``alpha = pi H_Z / (phi Z)``: mean largest contact force over ``sigma d^2``.

    ``H_Z = digamma(Z + 1) + euler_gamma`` (the harmonic number, for any real ``Z >= 1``).
    """
    if not (0 < packing_fraction < 1):
        raise MultiscaleError(f"packing_fraction must be in (0, 1), got {packing_fraction}")
    if not (np.isfinite(coordination) and coordination >= 1):
        raise MultiscaleError(f"coordination must be >= 1, got {coordination}")
    h_z = float(special.digamma(coordination + 1.0) + np.euler_gamma)
    return float(np.pi * h_z / (packing_fraction * coordination))


def _normalise(nodes: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w = weights / weights.sum()
    x = nodes / np.dot(w, nodes)
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


@njit
def _interpolate_in_place(lt, u0, inv_h, big_h):
    """``lt[m] <- H(lt[m])``, ``H`` linear between the values ``big_h`` at ``u0 + i h``.

    ``j = max((lt - u0) / h, 0)`` (multiplied by ``inv_h = 1 / h``), ``i = floor(j)`` (at most
    ``big_h.size - 2``; truncation, ``j >= 0``), ``H = big_h[i] + (j - i) (big_h[i + 1] -
    big_h[i])``: the operations of the NumPy version this replaced, element by element, in
    one pass and no array of ``lt``'s size besides it.  NaN (zero force) gives 0.

    Parameters
    ----------
    lt : (m,) float64, C-contiguous, overwritten;  u0, inv_h : float;
    big_h : (n_u,) float64, n_u >= 2.
    """
    top = big_h.size - 2
    for m in range(lt.size):
        x = lt[m]
        if x != x:  # NaN: no force, no break
            lt[m] = 0.0
            continue
        j = (x - u0) * inv_h
        if j < 0.0:
            j = 0.0
        i = int(j)
        if i > top:
            i = top
        lt[m] = big_h[i] + (j - i) * (big_h[i + 1] - big_h[i])


#: Largest argument interpolated by :func:`_interpolate_numpy` rather than the compiled
#: kernel: the same bits, and a run that only tabulates small selections (the diagnosis)
#: imports no numba
_NUMPY_INTERPOLATION_MAX = 4096


def _interpolate_numpy(lt, u0, inv_h, big_h):
    """:func:`_interpolate_in_place` in NumPy: the same operations on whole arrays."""
    nan = np.isnan(lt)
    j = (lt - u0) * inv_h
    j = np.where(j < 0.0, 0.0, j)
    i = np.minimum(np.where(nan, 0.0, j).astype(np.int64), big_h.size - 2)
    lt[:] = big_h[i] + (j - i) * (big_h[i + 1] - big_h[i])
    lt[nan] = 0.0


@dataclass(frozen=True)
class ExponentialForce:
    """Exponential distribution of the normalised largest contact force, ``P(X > x) = e^-x``.

    Parameters
    ----------
    step : float
        Trapezoidal step in ``ln x``.
    x_min, x_max : float
        Range of the quadrature in ``x``.
    """

    step: float = 0.1
    x_min: float = 1e-8
    x_max: float = 40.0
    name: str = field(default="exponential", init=False)

    def __post_init__(self) -> None:
        if not (self.step > 0 and 0 < self.x_min < 1 < self.x_max):
            raise MultiscaleError("ExponentialForce needs step > 0 and 0 < x_min < 1 < x_max")

    def cdf(self, x) -> np.ndarray:
        """``P(X <= x)``."""
        return -np.expm1(-np.maximum(np.asarray(x, dtype=float), 0.0))

    def quadrature(self) -> tuple[np.ndarray, np.ndarray]:
        """Nodes ``x_k`` and weights ``w_k`` (sum 1, ``sum w x = 1``), shape (K,) each."""
        n = int(np.ceil(np.log(self.x_max / self.x_min) / self.step)) + 1
        u = np.linspace(np.log(self.x_min), np.log(self.x_max), n)
        x = np.exp(u)
        w = x * np.exp(-x)
        w[[0, -1]] *= 0.5
        return _normalise(x, w)

    def log_weights(self, step: float) -> tuple[float, np.ndarray]:
        """Weights on the uniform grid ``ln x = v0 + k step`` (sum 1, unit mean).

        Trapezoidal rule in ``ln x`` (weights ``step x e^{-x}``); returns ``(v0, w)``.
        """
        n = int(np.ceil(np.log(self.x_max / self.x_min) / step)) + 1
        v = np.log(self.x_min) + step * np.arange(n)
        x = np.exp(v)
        w = x * np.exp(-x)
        w /= w.sum()
        return float(v[0] - np.log(np.dot(w, x))), w


@dataclass(frozen=True, eq=False)
class EmpiricalForce:
    """Normalised largest-contact-force distribution given as a quantile table.

    Parameters
    ----------
    probability : array_like, shape (m,)
        Increasing probabilities in [0, 1].
    force : array_like, shape (m,)
        Non-decreasing normalised forces ``x = F / <F>`` (>= 0) at those probabilities.
    n_nodes : int
        Equal-probability quadrature nodes.
    """

    probability: np.ndarray
    force: np.ndarray
    n_nodes: int = 256
    name: str = field(default="empirical", init=False)

    def __post_init__(self) -> None:
        q = np.asarray(self.probability, dtype=float)
        x = np.asarray(self.force, dtype=float)
        if q.ndim != 1 or q.shape != x.shape or q.size < 2:
            raise MultiscaleError("probability and force must be 1-D of equal length >= 2")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(x))):
            raise MultiscaleError("quantile table must be finite")
        if np.any(np.diff(q) <= 0) or q[0] < 0 or q[-1] > 1:
            raise MultiscaleError("probabilities must increase within [0, 1]")
        if np.any(np.diff(x) < 0) or x[0] < 0:
            raise MultiscaleError("forces must be >= 0 and non-decreasing")
        if x[-1] <= 0:
            raise MultiscaleError("forces must not all be zero")
        if int(self.n_nodes) < 2:
            raise MultiscaleError("n_nodes must be >= 2")
        object.__setattr__(self, "probability", q)
        object.__setattr__(self, "force", x)

    @classmethod
    def from_samples(cls, forces, n_quantiles: int = 101, n_nodes: int = 256) -> EmpiricalForce:
        """Quantile table of measured largest contact forces (N), normalised by their mean."""
        f = np.asarray(forces, dtype=float).ravel()
        if f.size < 2 or not np.all(np.isfinite(f)) or np.any(f < 0) or f.mean() <= 0:
            raise MultiscaleError("need >= 2 finite forces >= 0 with a positive mean")
        q = np.linspace(0.0, 1.0, int(n_quantiles))
        return cls(q, np.quantile(f / f.mean(), q), n_nodes)

    def cdf(self, x) -> np.ndarray:
        """``P(X <= x)`` by linear interpolation of the table."""
        return np.interp(np.asarray(x, dtype=float), self.force, self.probability, 0.0, 1.0)

    def quadrature(self) -> tuple[np.ndarray, np.ndarray]:
        """Equal-probability midpoints of the quantile function, renormalised to mean one."""
        k = int(self.n_nodes)
        q = (np.arange(k) + 0.5) / k
        lo, hi = self.probability[0], self.probability[-1]
        x = np.interp(lo + q * (hi - lo), self.probability, self.force)
        return _normalise(x, np.full(k, 1.0 / k))

    def log_weights(self, step: float) -> tuple[float, np.ndarray]:
        """Probability of each bin ``[v - step/2, v + step/2)`` of ``ln x``, ``v = v0 + k step``.

        The atom at ``x = 0`` (particles that carry no load never break) has no bin: the
        weights sum to ``1 - P(X = 0)``, and the grid is shifted so that the whole
        distribution, zeros included, has unit mean.  Returns ``(v0, w)``.
        """
        pos = self.force > 0
        x_lo = self.force[pos][0] if np.any(pos) else self.force[-1]
        lo, hi = np.log(x_lo), np.log(self.force[-1])
        n = int(np.ceil((hi - lo) / step)) + 2
        v = lo + step * (np.arange(n) - 0.5)
        edges = np.exp(np.concatenate([v - 0.5 * step, [v[-1] + 0.5 * step]]))
        w = np.diff(self.cdf(edges))
        w[0] += self.cdf(edges[0]) - self.cdf(0.0)  # below the first bin: lump into it
        w = np.maximum(w, 0.0)
        zero = self.probability[self.force <= 0]
        loaded = 1.0 - (float(zero.max()) if zero.size else 0.0)
        w *= loaded / w.sum()
        mean = np.dot(w, np.exp(v))
        return float(v[0] - np.log(mean)), w


@dataclass(frozen=True)
class ContactForceModel:
    """Largest contact force on a particle in a bed, ``F = X alpha sigma d^2``.

    Parameters
    ----------
    alpha : float
        Mean largest contact force over ``sigma d^2`` (default :func:`default_alpha`).
    shape : ExponentialForce or EmpiricalForce
        Distribution of ``X`` (unit mean).
    """

    alpha: float = field(default_factory=default_alpha)
    shape: ExponentialForce | EmpiricalForce = field(default_factory=ExponentialForce)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.alpha) and self.alpha > 0):
            raise MultiscaleError(f"alpha must be finite and > 0, got {self.alpha}")

    def mean_force(self, diameter, stress) -> np.ndarray:
        """Mean largest contact force (N) on a particle of ``diameter`` (m) at ``stress`` (Pa)."""
        d = np.asarray(diameter, dtype=float)
        s = np.asarray(stress, dtype=float)
        return self.alpha * s * d**2

    def log_mean_force_terms(self, diameter, stress) -> tuple[np.ndarray, np.ndarray]:
        """``(ln alpha + ln sigma, 2 ln d)`` on the inputs' own shapes (one log per input
        value, not per broadcast pair; -inf at zero stress): their sum is
        :meth:`log_mean_force`."""
        d = np.asarray(diameter, dtype=float)
        s = np.asarray(stress, dtype=float)
        with np.errstate(divide="ignore"):
            return math.log(self.alpha) + np.log(s), 2.0 * np.log(d)

    def log_mean_force(self, diameter, stress) -> np.ndarray:
        """``ln`` of :meth:`mean_force` as ``ln alpha + ln sigma + 2 ln d`` (-inf at zero
        stress), the broadcast sum of :meth:`log_mean_force_terms`."""
        stress_term, diameter_term = self.log_mean_force_terms(diameter, stress)
        return stress_term + diameter_term


@dataclass(frozen=True)
class Selection:
    """Cumulative selection ``P(d, sigma) = E_X[P_S(X alpha sigma d^2; d)]`` (module doc).

    Parameters
    ----------
    strength : StrengthDistribution
        Anything with ``cdf(force, diameter=None)`` (``multiscale.comminution.strength``).
    force : ContactForceModel
    method : {"auto", "direct", "convolution"}
        ``direct``: quadrature of ``(*)`` at every point (``len(d) x K`` strength
        evaluations).  ``convolution``: for strengths that are scale families in the force,
        ``cdf(F, d) = G(F / scale(d))`` (all of Table 1 with the size law), ``(*)`` depends
        on ``t = f_mean / scale(d)`` only and is tabulated once by a log-grid convolution
        (fast; see :meth:`_convolution`).  ``auto``: convolution when the strength has
        ``scale(diameter)`` and passes the scale-family check, else direct.
    log_step : float
        Grid step in ``ln F`` of the convolution.
    """

    strength: object
    force: ContactForceModel = field(default_factory=ContactForceModel)
    method: str = "auto"
    log_step: float = 0.005
    #: Per-instance memo (the fields are frozen, so these never go stale): the force-shape
    #: weights, their Fourier transforms by length, and the scale-family verdict.
    _memo: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not callable(getattr(self.strength, "cdf", None)):
            raise MultiscaleError("strength must have cdf(force, diameter=None)")
        if self.method not in ("auto", "direct", "convolution"):
            raise MultiscaleError(f"method must be auto, direct or convolution, not {self.method}")
        if not (0 < self.log_step <= 0.1):
            raise MultiscaleError(f"log_step must be in (0, 0.1], got {self.log_step}")

    def _scale_family(self, d: np.ndarray) -> tuple[np.ndarray, float, float] | None:
        """``scale(d)`` (on ``d``'s own shape) and a reference ``(d0, s0)`` when
        ``cdf(F, d) = G(F / scale(d))``.

        The strength forms of Table 1 (with the size law ``a(d)``) are scale families in
        ``F``; this is checked on a few points and ``None`` returned when it fails or the
        strength has no ``scale(diameter)``.
        """
        scale_fn = getattr(self.strength, "scale", None)
        if not callable(scale_fn):
            return None
        scale = np.asarray(scale_fn(d), dtype=float)
        d0 = float(d.flat[0])
        s0 = float(np.asarray(scale_fn(d0)))
        d_lo, d_hi = float(d.min()), float(d.max())
        checked = self._memo.get("family_range")  # diameters already shown to scale
        if checked is not None and checked[0] <= d_lo and d_hi <= checked[1] \
                and checked[0] <= d0 <= checked[1]:
            return scale, d0, s0
        probe_d = np.array([d_lo, d_hi, d0])
        probe_z = np.array([0.3, 1.0, 2.5])
        sc = np.asarray(scale_fn(probe_d), dtype=float)
        lhs = np.asarray(self.strength.cdf(probe_z * sc, probe_d), dtype=float)
        rhs = np.asarray(self.strength.cdf(probe_z * s0, np.full(3, d0)), dtype=float)
        if not np.allclose(lhs, rhs, rtol=1e-10, atol=1e-13):
            return None
        if checked is not None:
            d_lo, d_hi = min(d_lo, checked[0]), max(d_hi, checked[1])
        self._memo["family_range"] = (d_lo, d_hi)
        return scale, d0, s0

    def _convolution(self, lt, pos, d0, s0) -> np.ndarray:
        """``(*)`` as a discrete convolution on a uniform grid of ``ln(F / scale(d))``.

        ``P = H(ln t)``, ``t = f_mean / scale(d)``, ``H(u) = sum_k w_k G(u + v_k)``: with the
        force-shape weights on the grid ``v_k = v0 + k h`` and ``H`` tabulated on
        ``u_j = u0 + j h``, ``G`` is needed only at ``u0 + v0 + m h`` (one strength
        evaluation per grid point), the sum is an FFT correlation, and ``H`` is linearly
        interpolated in ``ln t`` (error ~ h^2/8 |H''|, about 1e-6 at h = 0.005). ``lt`` is
        ``ln t``, NaN where the force is zero (so that ``fmin``/``fmax`` skip those points
        without a mask and :func:`_interpolate_in_place` gives them 0), a fresh C-contiguous
        array overwritten with ``P`` and returned; ``pos`` (broadcasting to ``lt``) where the
        force is positive, ``(d0, s0)`` the reference diameter and scale.
        """
        h = self.log_step
        if not np.any(pos):
            return np.zeros(lt.shape)
        if "weights" not in self._memo:
            self._memo["weights"] = self.force.shape.log_weights(h)
        v0, w = self._memo["weights"]
        u0 = float(np.fmin.reduce(lt, axis=None)) - h  # NaN (zero force) skipped
        n_u = int(np.ceil((float(np.fmax.reduce(lt, axis=None)) - u0) / h)) + 2
        y = u0 + v0 + self._steps(n_u + w.size - 1)
        with np.errstate(over="ignore", under="ignore"):  # far tails of the grid: 0 or 1
            cdf_log = getattr(self.strength, "cdf_log", None)  # P on the ln F grid directly
            g = np.asarray(cdf_log(math.log(s0) + y, d0) if cdf_log is not None else
                           self.strength.cdf(s0 * np.exp(y), np.full(y.shape, d0)), dtype=float)
        big_h = self._correlate(g, w, n_u)  # H_j = sum_k w_k g[j + k], j < n_u
        big_h = np.clip(big_h, 0.0, 1.0)
        # linear interpolation on the uniform grid u_j = u0 + j h, compiled: the index is
        # computed, not searched (np.interp's binary search was a fifth of a PBM prediction);
        # j >= 1 for every positive force by the choice of u0, so truncation is the floor
        flat = lt.reshape(-1)  # lt is C-contiguous
        if flat.size <= _NUMPY_INTERPOLATION_MAX:
            _interpolate_numpy(flat, u0, 1.0 / h, big_h)
        else:
            _interpolate_in_place(flat, u0, 1.0 / h, big_h)
        return lt[()]  # a scalar for scalar inputs

    def _steps(self, n: int) -> np.ndarray:
        """``h * arange(n)`` (``h = log_step``), sliced from a memoised longer one (the same
        products)."""
        steps = self._memo.get("steps")
        if steps is None or steps.size < n:
            steps = self._memo["steps"] = self.log_step * np.arange(max(n, 2 * (
                0 if steps is None else steps.size)))
            steps.setflags(write=False)
        return steps[:n]

    def _correlate(self, g: np.ndarray, w: np.ndarray, n_out: int) -> np.ndarray:
        """``sum_k w_k g[j + k]`` for ``j < n_out`` (``n_out = g.size - w.size + 1``), by a
        circular FFT correlation of length ``L >= g.size`` (no wrap-around reaches the
        outputs kept); the transform of ``w`` is memoised per ``L``."""
        n = sp_fft.next_fast_len(g.size, real=True)
        key = ("w_hat", n)
        if key not in self._memo:
            self._memo[key] = np.conj(sp_fft.rfft(w, n))
        spectrum = sp_fft.rfft(g, n)
        np.multiply(spectrum, self._memo[key], out=spectrum)
        return sp_fft.irfft(spectrum, n, overwrite_x=True)[:n_out]

    def probability(self, diameter, stress) -> np.ndarray:
        """Probability that an untested particle has broken at bed stress ``stress``.

        Parameters
        ----------
        diameter : array_like
            Particle diameter (m), > 0.
        stress : array_like
            Bed stress (Pa), >= 0; broadcasts with ``diameter``.

        Returns
        -------
        ndarray, the broadcast shape of ``diameter`` and ``stress``.
        """
        d_in = np.asarray(diameter, dtype=float)
        s_in = np.asarray(stress, dtype=float)
        # checks and the element-wise laws on the inputs as given (e.g. (1, n) and (k, 1) for
        # a PBM table): the same values as on the broadcast arrays, k + n operations, not k n
        if not (np.all(np.isfinite(d_in)) and np.all(d_in > 0)):
            raise MultiscaleError("diameters must be finite and > 0 m")
        if not (np.all(np.isfinite(s_in)) and np.all(s_in >= 0)):
            raise MultiscaleError("bed stress must be finite and >= 0 Pa")
        shape = np.broadcast_shapes(d_in.shape, s_in.shape)
        if self.method != "direct" and math.prod(shape):
            family = self._scale_family(d_in)  # d_in.flat[0] is the broadcast's first diameter
            if family is not None:
                scale_in, d0, s0 = family
                # ln t = ln f_mean - ln scale(d), summed straight into one array of the
                # broadcast shape (the same two roundings as forming ln f_mean first)
                # (NaN, not -inf, at zero force: see _convolution)
                stress_term, diameter_term = self.force.log_mean_force_terms(d_in, s_in)
                pos = s_in > 0
                lt = np.add(np.where(pos, stress_term, np.nan), diameter_term,
                            out=np.empty(shape))
                np.subtract(lt, np.log(scale_in), out=lt)
                return self._convolution(lt, pos, d0, s0)
            if self.method == "convolution":
                raise MultiscaleError("method='convolution' needs a scale-family strength")
        d = np.broadcast_to(d_in, shape)
        f_mean = np.broadcast_to(self.force.mean_force(d_in, s_in), shape)
        x, w = self.force.shape.quadrature()
        forces = f_mean[..., None] * x  # (..., K)
        p = np.asarray(
            self.strength.cdf(forces, np.broadcast_to(d[..., None], forces.shape)), dtype=float
        )
        return np.clip(p @ w, 0.0, 1.0)

    def stage_selection(self, diameter, stress_before, stress_after) -> np.ndarray:
        """Fraction of the survivors of ``stress_before`` that break on raising to ``stress_after``.

        ``(P(d, G1) - P(d, G0)) / (1 - P(d, G0))`` with ``G0 = stress_before``,
        ``G1 = max(stress_before, stress_after)``: 0 when the load does not exceed the one
        already survived (load memory).
        """
        s0 = np.asarray(stress_before, dtype=float)
        s1 = np.maximum(s0, np.asarray(stress_after, dtype=float))
        p0 = self.probability(diameter, s0)
        p1 = self.probability(diameter, s1)
        left = 1.0 - p0
        out = np.ones(np.broadcast(p0, p1).shape)
        np.divide(p1 - p0, left, out=out, where=left > 0)
        return np.clip(out, 0.0, 1.0)
