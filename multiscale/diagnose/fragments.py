"""Diagnosis component of fragment sizes of broken particles (``fragments.csv``).

Base model: the breakage function ``B(x) = x^c`` of :mod:`multiscale.comminution.breakage`
(paper Eq 4) with ``x = d_f / (r d_p)`` and ``r`` the mean sphere-equivalent largest-fragment
ratio of :func:`~multiscale.comminution.breakage.fit_breakage`.  Each broken particle is one
unit: its normalised fragment masses (Eqs 6-7) are pooled into fixed classes of ``x`` and
scored with a Dirichlet-multinomial likelihood (pseudo-counts = number of fragments times
the class mass fractions; one concentration parameter ``A`` fitted in every model), see
:mod:`multiscale.diagnose.locate`.

Extensions:

* ``bimodal_breakage``: ``B(x) = (1 - w) x^c + w x^c_f`` (chipping plus body breakage);
* ``fines_truncation``: mass below ``d_cut`` not recorded, the rest renormalised (Eq 7):
  ``B_t(x) = (B(x) - B(x_t))_+ / (1 - B(x_t))``, ``x_t = d_cut / (r d_p)``.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from multiscale.comminution.breakage import BreakageFunction, fit_breakage, normalised_mass
from multiscale.diagnose.locate import (
    Comparison,
    class_residuals,
    dirichlet_multinomial_loglik,
    trend_comparison,
)
from multiscale.diagnose.mechanisms import Parameter

__all__ = ["FragmentsComponent"]

#: class edges as cumulative mass quantiles of the initial fit: x_k = q_k^(1/c0)
_MASS_QUANTILES = (0.01, 0.05, 0.15, 0.35, 0.6)


class FragmentsComponent:
    """Breakage model of fragment sizes; units are broken particles.

    Parameters
    ----------
    particle_id, parent_diameter, fragment_size : ndarray, shape (m,)
        One row per fragment (m for lengths).
    """

    kind = "fragments"
    n_nuisance = 0

    def __init__(self, particle_id, parent_diameter, fragment_size, edges=None):
        pid = np.asarray(particle_id)
        d_p = np.asarray(parent_diameter, dtype=float)
        size = np.asarray(fragment_size, dtype=float)
        self._raw = (pid, d_p, size)
        fit = fit_breakage(pid, d_p, size)
        self.c0 = float(fit.c_mean)
        self.r = float(fit.dmax_ratio_mean)
        ids = np.unique(pid)
        self.ids = ids
        self.parent = np.array([d_p[pid == i][0] for i in ids])
        self.n_units = ids.size
        if edges is None:
            edges = np.array(_MASS_QUANTILES) ** (1.0 / self.c0)
        self.edges = np.asarray(edges, dtype=float)
        k = self.edges.size + 1
        self.fractions = np.zeros((self.n_units, k))
        self.n_fragments = np.zeros(self.n_units)
        for u, i in enumerate(ids):
            sel = pid == i
            m = normalised_mass(size[sel], d_p[sel])
            x = np.minimum(size[sel] / (self.r * d_p[sel][0]), 1.0)
            cls = np.searchsorted(self.edges, x, side="right")
            self.fractions[u] = np.bincount(cls, weights=m, minlength=k)
            self.n_fragments[u] = sel.sum()
        self.counts = self.fractions * self.n_fragments[:, None]
        self.base_parameters = (
            Parameter("c", 0.05, 100.0, 1.0, "1", "breakage parameter c (Eq 4)"),
            Parameter("concentration", 0.05, 1e4, 10.0, "1", "Dirichlet concentration"),
        )
        self._start = None

    @classmethod
    def from_dataset(cls, ds: xr.Dataset) -> FragmentsComponent:
        """From :func:`multiscale.recordings.read_fragments` output."""
        return cls(ds["particle_id"].values, ds["parent_diameter"].values,
                   ds["fragment_size"].values)

    # ------------------------------------------------------------------ protocol
    def base_start(self) -> np.ndarray:
        if self._start is None:
            self._start = np.array([self.c0, 10.0])
        return self._start.copy()

    def candidates(self) -> dict[str, str | None]:
        return {"bimodal_breakage": None, "fines_truncation": None}

    def _cumulative(self, base, ext, mechanism, x: np.ndarray) -> np.ndarray:
        """Model cumulative mass below ``x`` for every particle, shape (n_units, len(x))."""
        c = float(base[0])
        bx = BreakageFunction(c, 1.0).cumulative(x)
        out = np.broadcast_to(bx, (self.n_units, x.size)).copy()
        if mechanism == "bimodal_breakage":
            w, cf = float(ext[0]), float(ext[1])
            out = (1.0 - w) * out + w * BreakageFunction(cf, 1.0).cumulative(x)
        elif mechanism == "fines_truncation":
            xt = np.minimum(float(ext[0]) / (self.r * self.parent), 1.0 - 1e-9)
            bt = BreakageFunction(c, 1.0).cumulative(xt)[:, None]
            out = np.clip(out - bt, 0.0, None) / (1.0 - bt)
        return out

    def probs(self, base, ext, mechanism) -> np.ndarray:
        """Class probabilities per particle, shape (n_units, k)."""
        cum = self._cumulative(base, ext, mechanism, self.edges)
        cum = np.concatenate([np.zeros((self.n_units, 1)), cum,
                              np.ones((self.n_units, 1))], axis=1)
        return np.diff(cum, axis=1)

    def loglik(self, base, ext, mechanism) -> np.ndarray:
        return dirichlet_multinomial_loglik(self.counts, self.probs(base, ext, mechanism),
                                            float(base[1]))

    def simulate(self, base, rng: np.random.Generator) -> FragmentsComponent:
        """Class fractions per particle drawn from the Dirichlet-multinomial of the base."""
        p = self.probs(base, np.zeros(0), None)
        sim = object.__new__(FragmentsComponent)
        sim.__dict__.update(self.__dict__)
        counts = np.zeros_like(self.counts)
        a = float(base[1])
        for u in range(self.n_units):
            q = rng.dirichlet(np.maximum(a * p[u], 1e-9))
            counts[u] = q * self.n_fragments[u]
        sim.counts = counts
        sim.fractions = counts / self.n_fragments[:, None]
        sim._start = np.asarray(base, dtype=float).copy()
        return sim

    def _labels(self) -> list[str]:
        e = np.concatenate([[0.0], self.edges, [1.0]])
        return [f"x = d_f/d_max in [{lo:.2f}, {hi:.2f})" for lo, hi in zip(e[:-1], e[1:],
                                                                        strict=True)]

    def comparisons(self, base, ext, mechanism, rng) -> list[Comparison]:
        p = self.probs(base, ext, mechanism)
        obs, exp, z = class_residuals(self.counts, p, float(base[1]))
        from scipy import stats

        out = [Comparison("fragment_class", lab, self.kind, float(o), float(e), float(zz),
                          float(2 * stats.norm.sf(abs(zz))))
               for lab, o, e, zz in zip(self._labels(), obs, exp, z, strict=True)]
        # per-particle fines excess (mass in the two finest classes, observed - model)
        excess = self.fractions[:, :2].sum(axis=1) - p[:, :2].sum(axis=1)
        c = trend_comparison(excess, self.parent * 1e3, "parent_diameter", self.kind, "mm")
        if c is not None:
            out.append(c)
        return out

    def describe(self, base, ext, mechanism) -> dict:
        return {"c": float(base[0]), "dmax_ratio": self.r, "concentration": float(base[1]),
                "n_particles": self.n_units, "c_mean_table5_method": self.c0}

    def figure(self, before, after) -> dict:
        """Pooled cumulative normalised mass against x = d_f / d_max (Fig 6 / Fig 9 style)."""
        x = np.concatenate([self.edges, [1.0]])
        obs = np.cumsum(self.fractions.mean(axis=0))[:-1]
        obs = np.concatenate([obs, [1.0]])

        def model(f):
            return self._cumulative(f.base, f.ext, f.mechanism, x).mean(axis=0)

        return {"x": x, "observed": obs, "before": model(before),
                "after": None if after is None else model(after),
                "xlabel": "x = d_f / d_max", "ylabel": "cumulative normalised mass B",
                "title": "fragments: breakage function"}
