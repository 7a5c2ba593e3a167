"""Diagnosis component of fragment sizes of broken particles (``fragments.csv``).

Base model: the breakage function ``B(x) = x^c`` of :mod:`multiscale.comminution.breakage`
(paper Eq 4), ``x = d_f / d_max`` with ``d_max`` each particle's largest fragment (as in the
paper's Fig 9).  ``B`` is a *mass* distribution; the *number* density of fragment sizes that
carries it is ``n(x) ~ B'(x) / x^3`` (a fragment of size ``x`` holds a volume ~ ``x^3``;
this is the density the volume-conserving sampler
:meth:`~multiscale.comminution.breakage.BreakageFunction.fragments` draws from).  Every
fragment of a particle except its largest (at ``x = 1`` by definition) is taken as a draw from
``n(x)`` on ``[x_det, 1]``, where ``x_det = d_det / d_max`` and ``d_det`` 1.25 times the
smallest recorded fragment of the file (the detection limit, with a margin so that the record
is complete above it; smaller fragments are left out).  Units
are broken particles (whole particles are held out).

    n(x) = b(x) x^-3 / Z,   Z = int_{x_det}^1 b(x) x^-3 dx,   b = dB/dx

Extension ``bimodal_breakage`` (chipping plus body breakage):
``B(x) = (1 - w) x^c + w x^c_f``, so ``b = (1 - w) c x^(c-1) + w c_f x^(c_f-1)``.
``(w, c, c_f)`` and ``(1 - w, c_f, c)`` are the same ``B``; the catalogue bounds the chip
fraction to the minor mode, ``w < 1/2``, so the modes cannot swap labels and ``w``, ``c_f``
(the generator's parameters) are identified.

The number of fragments is data too: a particle with largest-fragment volume fraction
``r^3`` (Eqs 6-7) carries ``E[N] = Z / r^3`` fragments above the detection limit besides the
largest (``Z`` the normaliser above), scored as Poisson (conservative: the volume-conserving
sampler is less dispersed).  Chipping shows mostly here: many more small fragments.

``fines_truncation`` is not scored on fragments: mass below the detection limit is part of
the base model, and mass lost above it cannot be told from Eq-7-normalised fragments (their
relative masses sum to more than one for non-spherical fragments anyway); it is scored on
sieve analyses.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from multiscale.comminution.breakage import BreakageFunction, fit_breakage
from multiscale.diagnose._fragments_kernel import _fragments_rows
from multiscale.diagnose.locate import Comparison, trend_comparison
from multiscale.diagnose.mechanisms import Parameter
from multiscale.diagnose.pvalues import norm_ppf, norm_sf

__all__ = ["FragmentsComponent"]

#: classes of x = d_f / d_max for the located comparisons (geometric, 8 classes)
_N_CLASSES = 8
#: the detection limit is taken this far above the smallest recorded fragment, so that the
#: record is complete above it (near the limit, size-measurement scatter thins the record)
_DETECTION_MARGIN = 1.25


def _power_integral(p: float, lo: np.ndarray) -> np.ndarray:
    """``int_lo^1 x^p dx`` (vectorised in ``lo``)."""
    if abs(p + 1.0) < 1e-9:
        return -np.log(lo)
    return (1.0 - lo ** (p + 1.0)) / (p + 1.0)


class FragmentsComponent:
    """Breakage model of fragment sizes; units are broken particles.

    Parameters
    ----------
    particle_id, parent_diameter, fragment_size : ndarray, shape (m,)
        One row per fragment (m for lengths).
    """

    kind = "fragments"
    n_nuisance = 0

    def __init__(self, particle_id, parent_diameter, fragment_size):
        pid = np.asarray(particle_id)
        d_p = np.asarray(parent_diameter, dtype=float)
        size = np.asarray(fragment_size, dtype=float)
        self._fit = fit_breakage(pid, d_p, size)
        self.c0 = float(self._fit.c_mean)
        self.ids = pid[np.sort(np.unique(pid, return_index=True)[1])]  # order of appearance
        self.n_units = self.ids.size
        self.d_detect = _DETECTION_MARGIN * float(size.min())
        self.parent = np.array([d_p[pid == i][0] for i in self.ids])
        self.x, self.unit = [], []
        self.x_det = np.empty(self.n_units)
        #: volume fraction of each particle's largest fragment, (d_max / d_p)^3 sphere-equivalent
        self.r3 = np.empty(self.n_units)
        for u, i in enumerate(self.ids):
            s = np.sort(size[pid == i])
            self.r3[u] = s[-1] ** 3 / np.sum(s**3)
            self.x_det[u] = min(self.d_detect / s[-1], 0.999)
            small = s[:-1][s[:-1] >= self.d_detect]
            self.x.append(small / s[-1])
            self.unit.append(np.full(small.size, u))
        self.x = np.concatenate(self.x)
        self.unit = np.concatenate(self.unit)
        self.n_small = np.bincount(self.unit, minlength=self.n_units)
        self._edges = np.geomspace(max(float(self.x_det.min()), 1e-3) * 1.2, 1.0, _N_CLASSES + 1)
        self.base_parameters = (
            Parameter("c", 0.05, 100.0, 1.0, "1", "breakage parameter c (Eq 4)"),
        )
        self.use_counts = True

    @classmethod
    def from_dataset(cls, ds: xr.Dataset) -> FragmentsComponent:
        """From :func:`multiscale.recordings.read_fragments` output."""
        return cls(ds["particle_id"].values, ds["parent_diameter"].values,
                   ds["fragment_size"].values)

    # ------------------------------------------------------------------ protocol
    def base_start(self) -> np.ndarray:
        return np.array([self.c0])

    def candidates(self) -> dict[str, str | None]:
        few = self.n_small.sum() < 5
        return {"bimodal_breakage": "fewer than 5 fragments besides the largest" if few else None,
                "fines_truncation": "scored on sieve analyses: below the detection limit the "
                                    "fragment record is truncated by the base model already"}

    def _terms(self, base, ext, mechanism) -> list[tuple[float, float]]:
        """``b(x) = sum_j weight_j * c_j x^(c_j - 1)`` as (weight*c_j, c_j) pairs."""
        c = float(base[0])
        if mechanism == "bimodal_breakage":
            w, cf = float(ext[0]), float(ext[1])
            return [((1.0 - w) * c, c), (w * cf, cf)]
        return [(c, c)]

    def _log_density(self, base, ext, mechanism, x, x_det_unit) -> np.ndarray:
        terms = self._terms(base, ext, mechanism)
        num = sum(k * x ** (cj - 4.0) for k, cj in terms)
        z = sum(k * _power_integral(cj - 4.0, x_det_unit) for k, cj in terms)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.log(num) - np.log(z)

    def expected_count(self, base, ext, mechanism) -> np.ndarray:
        """Expected number of recorded fragments besides the largest, per particle.

        The fragments carry the mass ``B`` and a fragment of size ``x`` holds the volume
        fraction ``r^3 x^3`` of its parent, so ``E[N] = Z / r^3`` with ``Z`` the normaliser of
        ``n(x)`` and ``r^3`` the largest fragment's volume fraction (Eqs 6-7).
        """
        terms = self._terms(base, ext, mechanism)
        z = sum(k * _power_integral(cj - 4.0, self.x_det) for k, cj in terms)
        return z / self.r3

    def loglik(self, base, ext, mechanism) -> np.ndarray:
        return self._rows(self._term_derivatives(base, ext, mechanism), False)

    def _rows(self, terms, grad: bool) -> np.ndarray:
        """:func:`multiscale.diagnose._fragments_kernel._fragments_rows` of the terms of
        :meth:`_term_derivatives`: the log-likelihood per particle (n_units,) or, with
        ``grad``, its derivatives (n_units, n_parameters)."""
        k = np.array([t[0] for t in terms])
        c = np.array([t[1] for t in terms])
        dk = np.array([t[2] for t in terms])
        dc = np.array([t[3] for t in terms])
        n_u = self.n_units
        out = np.empty((n_u, dk.shape[1] if grad else 1))
        _fragments_rows(self.x, self.unit, self.x_det, self.n_small.astype(float), self.r3,
                        k, c, self.use_counts, grad, dk, dc, np.empty((n_u, k.size, 2)),
                        np.empty(n_u), np.empty((n_u, dk.shape[1])), out)
        return out if grad else out[:, 0]

    def _term_derivatives(self, base, ext, mechanism) -> list[tuple[float, float, list, list]]:
        """Per term of :meth:`_terms`: ``(k_j, c_j, dk_j, dc_j)``, the derivatives in the
        parameters ``(c, [w, c_f])``."""
        (k1, c1), *rest = self._terms(base, ext, mechanism)
        if not rest:
            return [(k1, c1, [1.0], [1.0])]
        c, w, cf = float(base[0]), float(ext[0]), float(ext[1])
        (k2, c2), = rest
        return [(k1, c1, [1.0 - w, -c, 0.0], [1.0, 0.0, 0.0]),
                (k2, c2, [0.0, cf, w], [0.0, 0.0, 1.0])]

    def loglik_grad(self, base, ext, mechanism) -> np.ndarray:
        """Derivatives of :meth:`loglik` in ``(c, [w, c_f])``, shape (n_units, 1 or 3).

        With ``b(x) = sum_j k_j x^(c_j - 4)`` and ``Z = sum_j k_j I(c_j - 4)``,
        ``I(p) = int_{x_det}^1 x^p dx``: each fragment adds
        ``d ln b - d ln Z``, ``d b = sum_j (dk_j + k_j ln x dc_j) x^(c_j - 4)``,
        ``d Z = sum_j dk_j I + k_j I'(c_j - 4) dc_j``; the count term
        ``(N / mu - 1) d mu``, ``mu = Z / r^3`` (compiled, as :meth:`loglik`:
        :mod:`multiscale.diagnose._fragments_kernel`).
        """
        return self._rows(self._term_derivatives(base, ext, mechanism), True)

    def _cdf(self, base, ext, mechanism, x, x_det_unit) -> np.ndarray:
        """Number fraction of the small fragments below ``x`` (same shapes)."""
        terms = self._terms(base, ext, mechanism)
        lo = np.minimum(x, 1.0)
        part = sum(k * (_power_integral(cj - 4.0, x_det_unit) - _power_integral(cj - 4.0,
                                                                                np.maximum(lo,
                                                                                x_det_unit)))
                   for k, cj in terms)
        z = sum(k * _power_integral(cj - 4.0, x_det_unit) for k, cj in terms)
        return np.clip(part / z, 0.0, 1.0)

    def simulate(self, base, rng: np.random.Generator, ext=None, mechanism=None
                 ) -> FragmentsComponent:
        """Same particles; fragment counts (Poisson) and sizes drawn from the base model (or
        the base extended by ``mechanism`` with parameters ``ext``)."""
        ext = np.zeros(0) if ext is None else np.asarray(ext, dtype=float)
        sim = object.__new__(FragmentsComponent)
        sim.__dict__.update(self.__dict__)
        n = (rng.poisson(self.expected_count(base, ext, mechanism)) if self.use_counts
             else self.n_small)
        xs, units = [], []
        for u in range(self.n_units):
            grid = np.geomspace(self.x_det[u], 1.0, 400)
            cdf = self._cdf(base, ext, mechanism, grid, np.full(grid.size, self.x_det[u]))
            xs.append(np.interp(rng.random(n[u]), cdf, grid))
            units.append(np.full(n[u], u))
        sim.x, sim.unit = np.concatenate(xs), np.concatenate(units)
        sim.n_small = np.asarray(n)
        return sim

    def comparisons(self, base, ext, mechanism, rng) -> list[Comparison]:
        e = self._edges
        cdf_hi = np.stack([self._cdf(base, ext, mechanism, np.full(self.n_units, v), self.x_det)
                           for v in e], axis=1)
        expected = (np.diff(cdf_hi, axis=1) * self.n_small[:, None]).sum(axis=0)
        observed = np.histogram(self.x, e)[0].astype(float)
        out = []
        for j in range(e.size - 1):
            z = (observed[j] - expected[j]) / np.sqrt(max(expected[j], 1e-9))
            out.append(Comparison("fragment_class", f"d_f/d_max in [{e[j]:.3f}, {e[j + 1]:.3f})",
                                  self.kind, observed[j], float(expected[j]), float(z),
                                  float(2 * norm_sf(abs(z)))))
        # per-particle PIT mean: fines excess of each particle, trend with its size
        u = self._cdf(base, ext, mechanism, self.x, self.x_det[self.unit])
        score = np.bincount(self.unit, weights=norm_ppf(np.clip(u, 1e-9, 1 - 1e-9)),
                            minlength=self.n_units) / np.maximum(self.n_small, 1)
        c = trend_comparison(score, self.parent * 1e3, "parent_diameter", self.kind, "mm")
        if c is not None:
            out.append(c)
        return out

    def describe(self, base, ext, mechanism) -> dict:
        return {"c": float(base[0]), "n_particles": self.n_units,
                "n_fragments": int(self.n_small.sum() + self.n_units),
                "detection_limit_m": self.d_detect, "c_mean_table5_method": self.c0,
                "dmax_ratio": float(self._fit.dmax_ratio_mean)}

    def figure(self, before, after) -> dict:
        """Pooled cumulative normalised mass against x = d_f / d_max (Fig 9 style)."""
        x = np.geomspace(max(self.x_det.min(), 1e-3), 1.0, 40)
        d3 = (self.x ** 3)
        tot = np.bincount(self.unit, weights=d3, minlength=self.n_units) + 1.0  # + largest
        w = d3 / tot[self.unit]
        obs = np.array([w[self.x <= v].sum() for v in x]) / self.n_units
        obs[-1] = 1.0

        def model(f):
            terms = self._terms(f.base, f.ext, f.mechanism)
            return sum(k / cj * x**cj for k, cj in terms)  # B(x) = sum w_j x^c_j

        return {"x": x, "observed": obs, "before": model(before),
                "after": None if after is None else model(after),
                "xlabel": "x = d_f / d_max", "ylabel": "cumulative normalised mass B",
                "title": "fragments: breakage function"}

    def function(self, base) -> BreakageFunction:
        """The fitted base breakage function."""
        return BreakageFunction(float(base[0]), float(self._fit.dmax_ratio_mean))
