"""Diagnosis component of sieve analyses before/after bed compression (``sieve.csv``).

Base model: the population-balance model of :mod:`pbm` (one stage: every particle is loaded
once to the bed stress, a single-break PBM) with the selection of
:class:`multiscale.comminution.selection.Selection` (strength from the crushing tests when
present) and the breakage function ``B = x^c`` (:class:`~multiscale.comminution.breakage.
BreakageFunction`, ``c`` fitted to the products; the matrix and the stage are compiled in
:mod:`multiscale.diagnose._sieve_kernels`, equal to :func:`pbm.matrix.breakage_matrix` of a
``BreakageFunction`` and to :class:`pbm.compression.CompressionModel`'s stage to rounding,
tested).  The feed of each sieved sample is its
recorded ``before`` analysis; the prediction is compared with its ``after`` analysis by a
Dirichlet-multinomial likelihood on the class mass fractions of the before mass, plus the
mass unaccounted for (before - after; pseudo-counts ``N p`` with ``N = 1000``, concentration
``A`` fitted).  Units are sieved samples.

Base parameters: ``c`` and the largest-fragment ratio ``d_max/d_p`` (taken from the fragments
when ``fragments.csv`` is there, else fitted), the selection's strength shape ``b`` (started
from the crushing fit), the stress
multiplier ``lambda`` (bed stress ``lambda sigma_0`` per unit strength scale;
``sigma_0`` = peak bed-curve force over the die area, or ``max_stress_Pa`` of
``recording.toml``), ``A``.  When a smallest fragment ``d_min`` is set (``recording.toml``
``smallest_fragment_mm`` or the simulation archive), mass below it is missing from the base
prediction, as in a DEM that does not track it.

Extensions:

* ``secondary_breakage``: a fraction ``s`` of the fresh fragments (mass) breaks once more
  by ``B``, ``rebroken = s (B broken)`` (they sit in the force chain that broke their
  parent, so their selection is not the fresh-particle selection);
* ``wall_friction``: Janssen, sample at depth ``z`` sees ``lambda sigma_0 exp(-4 muK z / D)``
  (``z`` from ``depth_mm``, or ``(layer - 1/2) H / L`` with ``layer`` 1 at the top, ``L``
  layers, ``H`` = ``bed_height_mm``; ``D`` = ``die_diameter_mm``, default 40 mm);
* ``fines_truncation``: mass below ``d_cut`` missing (fitted ``d_cut`` instead of the base's).
"""

from __future__ import annotations

import bisect

import numpy as np

from multiscale.comminution.selection import Selection
from multiscale.comminution.strength import make_strength
from multiscale.diagnose._sieve_kernels import (
    _power_matrices,
    _selection_rows,
    _stage,
    _stage_grad,
)
from multiscale.diagnose.covariates import Covariate, factor, family, is_covariate, parse, resolve
from multiscale.diagnose.covariates import split as split_mechanism
from multiscale.diagnose.locate import (
    Comparison,
    class_residuals,
    dirichlet_counts_term,
    dirichlet_multinomial_grad,
    dirichlet_multinomial_loglik,
    trend_comparison,
)
from multiscale.diagnose.mechanisms import Parameter
from multiscale.diagnose.pvalues import norm_sf
from multiscale.sieves import class_labels
from pbm.grid import SizeGrid
from pbm.matrix import gauss_legendre_unit, parent_sizes

__all__ = ["SieveComponent"]

_N_PSEUDO = 1000.0
#: smallest predicted unaccounted mass fraction (balance resolution, sieving losses)
_LOST_FLOOR = 1e-4
#: the derivative of the selection in b beyond the grid of b: none
_NO_DP = np.zeros(0)
#: Gauss-Legendre points across a parent class of the breakage matrix (the PBM's default)
_PARENT_POINTS = 8


class _GridSelection:
    """Selection of a logistic strength of shape ``b`` (scale 1 N), tabulated in ``sigma d^2``.

    Without a size law the selection depends on ``sigma d^2`` only, so one table per ``b``
    (``b`` on a log grid, linear interpolation between neighbours, tables computed lazily
    with :class:`~multiscale.comminution.selection.Selection`) serves every class and stress.
    """

    B_GRID = np.geomspace(0.8, 40.0, 61)
    #: ``ln B_GRID``, and as a list for :func:`bisect.bisect_left` (``np.searchsorted`` of one
    #: scalar costs more than the rest of a lookup)
    _LOG_B_GRID = np.log(B_GRID)
    _LOG_B_LIST = _LOG_B_GRID.tolist()

    def __init__(self, d_ref: float, form: str = "logistic"):
        self.d_ref = d_ref
        self.form = form
        self.log_s = np.linspace(np.log(1e-4), np.log(1e8), 1200)
        self._d_log_s = np.diff(self.log_s)
        self._tables: dict[int, np.ndarray] = {}

    def _table(self, j: int) -> np.ndarray:
        if j not in self._tables:
            sel = Selection(make_strength(self.form, 1.0, float(self.B_GRID[j])))
            self._tables[j] = np.asarray(sel.probability(self.d_ref, np.exp(self.log_s)),
                                         dtype=float)
        return self._tables[j]

    def _bracket(self, b: float) -> tuple[int, float, bool]:
        """``(j, t, inside)``: ``b`` lies at ``t`` of the way from ``B_GRID[j]`` to
        ``B_GRID[j + 1]`` in log b, ``inside`` the grid (not clipped; an end counts)."""
        # scalar clips (np.clip of a scalar costs more than the rest of the lookup)
        lb = np.log(min(max(b, self.B_GRID[0]), self.B_GRID[-1]))
        g = self._LOG_B_GRID
        # np.searchsorted(g, lb) (side left), which puts NaN after every value
        at = bisect.bisect_left(self._LOG_B_LIST, lb) if lb == lb else g.size
        j = min(max(at - 1, 0), g.size - 2)
        return j, (lb - g[j]) / (g[j + 1] - g[j]), self.B_GRID[0] <= b <= self.B_GRID[-1]

    def _at(self, b: float) -> np.ndarray:
        """The selection against ``log_s`` at shape ``b`` (interpolated in log b; the last
        few kept: a fit moves ``b`` in one of its parameters only)."""
        b = float(b)
        memo = self.__dict__.setdefault("_at_b", {})
        p = memo.get(b)
        if p is None:
            j, t, _ = self._bracket(b)
            p = (1 - t) * self._table(j) + t * self._table(j + 1)
            if len(memo) >= 8:
                memo.pop(next(iter(memo)))
            memo[b] = p
        return p

    def table(self, diameters: np.ndarray, stress: np.ndarray, b: float) -> np.ndarray:
        """``(k, n + 1)`` table, pan column 0, for stresses ``(k,)`` (Pa per N of scale).

        The last few tables are kept (a fit's steps in the other parameters, and the grid of
        an extension that does not act on the stress, ask for the same one again); do not
        modify the returned array.
        """
        key = (diameters.tobytes(), stress.tobytes(), float(b))
        memo = self.__dict__.setdefault("_tables_at", {})
        out = memo.get(key)
        if out is None:
            out = np.empty((stress.size, diameters.size + 1))
            _selection_rows(np.ascontiguousarray(diameters, dtype=float),
                            np.ascontiguousarray(stress, dtype=float), float(self.d_ref),
                            self.log_s, self._at(b), self._d_log_s, False, out, out)
            if len(memo) >= 8:
                memo.pop(next(iter(memo)))
            memo[key] = out
        return out

    def derivatives(self, diameters: np.ndarray, stress: np.ndarray, b: float
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Derivatives of :meth:`table` in ``ln sigma`` and in ``b``, each ``(k, n + 1)``.

        The table is piecewise linear in ``ln(sigma d^2)`` (``np.interp`` on ``log_s``) and
        in ``ln b`` (between the tables at ``B_GRID[j]``, ``B_GRID[j + 1]``), so

            dT/d ln sigma = (P_{m+1} - P_m) / (s_{m+1} - s_m),
            dT/db = interp(arg, (P^{(j+1)} - P^{(j)}) / (g_{j+1} - g_j)) / b,

        with ``m`` the ``log_s`` interval of the argument (0 outside the table and where the
        argument is floored) and 0 for ``b`` beyond an end of ``B_GRID`` (at an end, the
        derivative into the grid). At a node of ``log_s`` the derivative is the right-hand
        one, at one of ``B_GRID`` the left-hand one. The pan column is 0. Compiled
        (:func:`multiscale.diagnose._sieve_kernels._selection_rows`).
        """
        slope, dp = self._slopes(float(b))
        d_log = np.empty((stress.size, diameters.size + 1))
        d_b = np.empty_like(d_log)
        _selection_rows(np.ascontiguousarray(diameters, dtype=float),
                        np.ascontiguousarray(stress, dtype=float), float(self.d_ref),
                        self.log_s, _NO_DP if dp is None else dp, slope, True, d_log, d_b)
        return d_log, d_b

    def _slopes(self, b: float) -> tuple[np.ndarray, np.ndarray | None]:
        """Per ``log_s`` interval the slope of the selection at ``b``, and its derivative
        in ``b`` against ``log_s`` (None for ``b`` beyond the grid); the last few kept."""
        memo = self.__dict__.setdefault("_slopes_at", {})
        out = memo.get(b)
        if out is None:
            slope = np.diff(self._at(b)) / self._d_log_s
            j, _, b_inside = self._bracket(b)
            dp = None
            if b_inside:
                g = self._LOG_B_GRID
                dp = (self._table(j + 1) - self._table(j)) / (g[j + 1] - g[j]) / b
            if len(memo) >= 8:
                memo.pop(next(iter(memo)))
            out = memo[b] = (slope, dp)
        return out


class SieveComponent:
    """PBM of sieved bed samples; units are sieved samples (tests)."""

    kind = "sieve"
    n_nuisance = 0

    def __init__(self, apertures, before, after, covariates=None, setup=None, strength=None,
                 sigma0: float = 1e6, dmax_ratio: float = 1.0, c0: float = 3.0,
                 d_cut0: float = 0.0, simulated=None, breakage_fixed: bool = False,
                 covariate_info: dict | None = None):
        """
        Parameters
        ----------
        apertures : ndarray, shape (a,)
            Descending, pan (0) last (m).
        before, after : ndarray, shape (t, a)
            Mass retained (kg) per sample before/after compression.
        covariates : dict[str, ndarray (t,)]
        setup : dict
            ``recording.toml`` (die_diameter_mm, bed_height_mm, ...).
        strength : StrengthDistribution, optional
            Default: the paper's peppercorn logistic shape (b = 3.57) at a = 1 N (the stress
            multiplier absorbs the scale).
        simulated : ndarray, shape (t, a) or (a,), optional
            A simulation's predicted after-fractions, compared as well.
        """
        setup = setup or {}
        self.apertures = np.asarray(apertures, dtype=float)
        self.grid = SizeGrid.sieves(self.apertures)
        self.before = np.nan_to_num(np.asarray(before, dtype=float))
        after = np.nan_to_num(np.asarray(after, dtype=float))
        self.after = after
        # categories: the sieve classes after compression and the mass unaccounted for
        # (before - after, >= 0): losing fines shows in both
        lost = np.clip(self.before.sum(axis=1) - after.sum(axis=1), 0.0, None)
        cats = np.concatenate([after, lost[:, None]], axis=1)
        self.fractions = cats / cats.sum(axis=1, keepdims=True)
        self.counts = self.fractions * _N_PSEUDO
        self.covariates = {k: np.asarray(v, dtype=float) for k, v in (covariates or {}).items()}
        info = dict(covariate_info or {})
        #: the covariates as the family of :mod:`multiscale.diagnose.covariates` sees them
        self.family_covariates = {k: Covariate(k, v, *info.get(k, ("1", k)))
                                  for k, v in self.covariates.items()}
        self.n_units = self.before.shape[0]
        #: the bed stress each sample was loaded to (Pa), one value or one per sample
        self.sigma0 = np.broadcast_to(np.asarray(sigma0, dtype=float), (self.n_units,)).copy()
        self.dmax_ratio = float(dmax_ratio)
        self.c0 = float(c0)
        self.d_cut0 = float(d_cut0)
        #: ``c`` and ``d_max/d_p`` from the single-particle fragments (not refitted to the bed)
        self.breakage_fixed = bool(breakage_fixed)
        self.die = float(setup.get("die_diameter_mm", 40.0)) * 1e-3
        self.height = float(setup.get("bed_height_mm", 0.45 * self.die * 1e3)) * 1e-3
        self.depth = self._depth()
        # the strength *scale* is absorbed by the stress multiplier, its shape b is fitted
        # (from the crushing tests' b as start): a mechanism of the single-particle tests
        # must not leak into the bed model through a misfitted strength
        self.strength = strength
        self.a0 = float(strength.params["a"]) if strength is not None else 1.0
        self.b0 = float(strength.params["b"]) if strength is not None else 3.57
        self._selection = _GridSelection(float(self.grid.diameters[0]))
        self.simulated = None if simulated is None else np.broadcast_to(
            np.asarray(simulated, dtype=float), (self.n_units, self.apertures.size))
        self.base_parameters = (
            Parameter("c", 0.3, 60.0, 1.0, "1", "breakage parameter c (Eq 4)"),
            Parameter("stress_multiplier", 1e-4, 1e4, 1.0, "1", "bed stress / sigma_0, per "
                      "unit strength scale a"),
            Parameter("concentration", 1.0, 1e6, 100.0, "1", "Dirichlet concentration"),
            Parameter("strength_shape", 0.8, 40.0, 3.57, "1", "b of the selection's strength"),
        )
        if not self.breakage_fixed:
            self.base_parameters = self.base_parameters + (
                Parameter("dmax_ratio", 0.2, 1.0, 0.63, "1", "largest fragment over parent"),)
        else:
            self.base_parameters = self.base_parameters[1:]
        self._start = None
        self._models: dict = {}
        self.assumptions: list[str] = []

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_recordings(cls, recordings: dict, setup: dict, simulation=None,
                        breakage: tuple[float, float] | None = None) -> SieveComponent:
        """From a :func:`multiscale.recordings.read_recording_folder` dict.

        ``breakage``: ``(c, d_max/d_p)`` of the single-particle fragments; the bed's base
        model then uses them as they are (a single-break PBM built from the single-particle
        functions), otherwise ``c`` and ``d_max/d_p`` are fitted to the sieve products.
        """
        ds = recordings["sieve"]
        stages = list(ds["stage"].values)
        assumptions = []
        if float(ds["aperture"].values[-1]) != 0.0:
            ds, text = _unreported_pan(ds)
            assumptions.append(text)
        mass = ds["mass_retained"].values
        info: dict = {}
        if "before" not in stages:
            mass, feed_assumption = _intact_feed(ds)
            assumptions += feed_assumption
            stages = ["before", *stages]
        if len(stages) < 2:
            from multiscale.errors import MultiscaleError

            raise MultiscaleError("the sieve table needs a stage after the feed")
        i_b = stages.index("before")
        i_a = stages.index("after") if "after" in stages else len(stages) - 1
        cov = {}
        for k in ds.data_vars:
            if k != "mass_retained" and ds[k].dims == ("test", "stage") and \
                    ds[k].dtype.kind in "fiu":
                cov[str(k)] = ds[k].values[:, list(ds["stage"].values).index(stages[i_a])]
                info[str(k)] = (ds[k].attrs.get("units", "1"),
                                ds[k].attrs.get("file_column", str(k)))
        sigma0 = float(setup.get("max_stress_Pa", 0.0))
        area = np.pi * (float(setup.get("die_diameter_mm", 40.0)) * 1e-3) ** 2 / 4
        if "bed_curve" in recordings:
            bc = recordings["bed_curve"]
            tid = bc["test_id"].values
            peaks = [bc["force"].values[tid == t].max() for t in np.unique(tid)]
            sigma0 = float(np.median(peaks)) / area
        elif not sigma0 and "max_force_N" in setup:
            sigma0 = float(setup["max_force_N"]) / area
        sigma0 = sigma0 or 1e6
        applied = _applied_stress(cov, info, area)
        if applied is not None:  # the bed stress each test was loaded to: the base model's
            sigma0, column = applied
            assumptions.append(f"the bed stress of each test from its {column} column"
                               + (" over the die area" if info[column][0] == "N" else ""))
            cov = {k: v for k, v in cov.items() if k != column}
        strength = None
        if "crushing" in recordings:
            from multiscale.comminution.strength import fit_strength

            cr = recordings["crushing"]
            f = fit_strength(cr["crushing_force"].values, cr["broken"].values.astype(int),
                             n_boot=0)
            strength = f.distribution
        dmax_ratio, c0, fixed = 0.7, 3.0, False
        if breakage is not None:
            (c0, dmax_ratio), fixed = breakage, True
        dmax_ratio = float(setup.get("dmax_ratio", dmax_ratio))
        d_cut0 = float(setup.get("smallest_fragment_mm", 0.0)) * 1e-3
        simulated = None
        if simulation:
            simulated, d_sim = _simulated_fractions(simulation, ds["aperture"].values)
            if d_sim is not None:
                d_cut0 = d_sim
        comp = cls(ds["aperture"].values, mass[:, i_b, :], mass[:, i_a, :], cov, setup,
                   strength, sigma0, dmax_ratio, c0, d_cut0, simulated, fixed, info)
        comp.assumptions = assumptions
        return comp

    def _unpack(self, base) -> tuple[float, float, float, float, float]:
        """``(c, dmax_ratio, stress_multiplier, concentration, strength_shape)``."""
        if self.breakage_fixed:
            return self.c0, self.dmax_ratio, float(base[0]), float(base[1]), float(base[2])
        return (float(base[0]), float(base[4]), float(base[1]), float(base[2]),
                float(base[3]))

    def _depth(self) -> np.ndarray | None:
        if "depth" in self.covariates:
            return self.covariates["depth"]
        if "layer" in self.covariates:
            layer = self.covariates["layer"]
            n = np.nanmax(layer)
            return (layer - 0.5) / n * self.height
        return None

    # ------------------------------------------------------------------ protocol
    def base_start(self) -> np.ndarray:
        if self._start is None:
            best = None
            for lam in np.geomspace(1e-2, 1e2, 9) / self.a0:
                b = np.array([self.c0, lam, 300.0, self.b0, self.dmax_ratio])
                b = b[1:4] if self.breakage_fixed else b
                ll = float(np.sum(self.loglik(b, np.zeros(0), None)))
                if best is None or ll > best[0]:
                    best = (ll, b)
            self._start = best[1]
        return self._start.copy()

    def candidates(self) -> dict[str, str | None]:
        depth_ok = self.depth is not None and np.ptp(self.depth[np.isfinite(self.depth)]) > 0
        out = {
            "secondary_breakage": None,
            "wall_friction": None if depth_ok else "no varying layer / depth_mm covariate",
            "fines_truncation": None,
        }
        params = ("bed_stress",) if self.breakage_fixed else ("bed_stress", "c", "dmax_ratio")
        out.update(family(self.kind, self.family_covariates, params))
        return out

    def _model(self, c: float, r: float, d_cut: float
               ) -> tuple[np.ndarray, np.ndarray, bool, np.ndarray]:
        """The breakage matrix of the single-break PBM of ``B = x^c``, ``d_max = r d_p``
        (shape (n + 1, n + 1)), on the sieve grid with the
        pan split at ``d_cut`` when that lies between 0.1 um and the finest sieve; its class
        edges (descending, the pan below the last), whether it is cut, and the classes'
        diameters (the selection's). The last few are kept: a
        fit's steps in the other parameters ask for the same one again.

        The matrix is :func:`_test_matrices`'s (compiled), so a fitted cut diameter or
        breakage gets a model of its own at every step.
        """
        cut = 1e-7 < d_cut < self.apertures[-2]
        key = (c, r, d_cut if cut else 0.0)
        out = self._models.get(key)
        if out is None:
            edges = np.append(self.grid.edges, d_cut) if cut else self.grid.edges.copy()
            matrix = _test_matrices(edges, np.array([c]), np.array([r]), _PARENT_POINTS)[0]
            if len(self._models) >= 64:
                self._models.pop(next(iter(self._models)))
            # the classes' diameters, as SizeGrid(edges).diameters[:-1]
            out = self._models[key] = (matrix, edges, cut, np.sqrt(edges[:-1] * edges[1:]))
        return out

    def _parts(self, mechanism: str | None) -> list[tuple[str, int, int, tuple | None]]:
        """``(part, first, last ext index, parse(part) or None)`` of each part of a
        (combined) mechanism, kept per mechanism (the likelihood asks for them every call)."""
        memo = self.__dict__.setdefault("_parts_of", {})
        out = memo.get(mechanism)
        if out is None:
            out, i = [], 0
            for part in split_mechanism(mechanism):
                n = resolve(part).n_parameters
                out.append((part, i, i + n, parse(part) if is_covariate(part) else None))
                i += n
            memo[mechanism] = out
        return out

    def _inputs(self, base, ext, mechanism) -> tuple:
        """What :meth:`predict` needs before the mass balance: the mechanism's parameters
        by part ``named``, the PBM's breakage ``matrix``, its class ``edges``, whether a cut
        class is added
        (``cut``), the selection's ``diameters``, the bed ``stress`` per sample (Pa per N of
        strength scale), the shape ``b``, and per-test breakage (``per_test``, ``c_t``,
        ``r_t``, shapes (t,))."""
        c, r, lam, _, b = self._unpack(base)
        parts = self._parts(mechanism)
        named = {part: ext[i:j] for part, i, j, _ in parts}
        d_cut = float(named["fines_truncation"][0]) if "fines_truncation" in named \
            else self.d_cut0
        # a cut above the finest sieve loses the whole pan (and the sieve data cannot say
        # more): clamp just below it
        d_cut = min(d_cut, 0.999 * self.apertures[-2])
        matrix, edges, cut, diameters = self._model(c, r, d_cut)
        stress = lam * self.sigma0
        if "wall_friction" in named:
            stress = stress * np.exp(-4.0 * float(named["wall_friction"][0]) * self.depth /
                                     self.die)
        per_test = False
        c_t = r_t = None
        if any(pp is not None and pp[1] != "bed_stress" for *_, pp in parts):
            c_t = np.full(self.n_units, c)
            r_t = np.full(self.n_units, r)
        for _part, i, _, pp in parts:
            if pp is not None:  # a base parameter depends on a covariate of the test
                _, parameter, name, form = pp
                f = factor(form, self.family_covariates[name], float(ext[i]))
                if parameter == "bed_stress":
                    stress = stress * f
                elif parameter == "c":
                    c_t = c_t * f
                else:
                    r_t = np.clip(r_t * f, 0.05, 1.0)
                per_test = per_test or parameter != "bed_stress"
        per_test = per_test and (np.ptp(c_t) > 0 or np.ptp(r_t) > 0)
        return named, matrix, edges, cut, diameters, stress, b, per_test, c_t, r_t

    def _feed(self, cut: bool) -> np.ndarray:
        """The feed per sample, with an empty class below the cut when there is one."""
        return np.concatenate([self.before, np.zeros((self.n_units, 1))], axis=1) if cut \
            else self.before

    def predict(self, base, ext, mechanism) -> np.ndarray:
        """Predicted after-fractions per sample and the unaccounted mass, shape (t, a + 1)."""
        return self._forward(self._inputs(base, ext, mechanism))[1]

    def _forward(self, inputs: tuple) -> tuple:
        """The stage (:func:`multiscale.diagnose._sieve_kernels._stage`) at :meth:`_inputs`
        ``inputs``: ``(mass, probs, again, feed, s)``, the mass after the stage, the
        predicted fractions, the mass change per unit of secondary breakage (with it), the
        feed, and ``s`` (-1 without secondary breakage)."""
        named, matrix, edges, cut, diameters, stress, b, per_test, c_t, r_t = inputs
        table = self._selection.table(diameters, stress, b)
        feed = self._feed(cut)
        if per_test:  # one breakage matrix per test (breakage varying with a covariate)
            matrices = _test_matrices(edges, np.clip(c_t, 0.05, 200.0), r_t, _PARENT_POINTS)
        else:
            matrices = matrix.reshape((1,) + matrix.shape)
        s = float(named["secondary_breakage"][0]) if "secondary_breakage" in named else -1.0
        mass = np.empty_like(feed)
        again = np.empty_like(feed)
        probs = np.empty((feed.shape[0], feed.shape[1] + (0 if cut else 1)))
        _stage(feed, matrices, table, s, cut, _LOST_FLOOR, mass, probs, again)
        return mass, probs, again, feed, s

    def loglik(self, base, ext, mechanism) -> np.ndarray:
        if getattr(self, "_counts_term_of", None) is not self.counts:
            self._counts_term = dirichlet_counts_term(self.counts)
            self._counts_term_of = self.counts
        return dirichlet_multinomial_loglik(self.counts, self.predict(base, ext, mechanism),
                                            self._unpack(base)[3], self._counts_term)

    def loglik_grad(self, base, ext, mechanism) -> np.ndarray | None:
        """Derivatives of :meth:`loglik` in the parameters ``(base, ext)``, shape
        (t, n_base + n_ext); a column of NaN where the derivative is not analytic (``c`` and
        ``d_max/d_p``, whose breakage matrix is rebuilt, the cut diameter, covariate
        exponents); None for a mechanism that makes breakage differ between tests.

        Backwards through :meth:`predict` (each sample's likelihood depends on its own row
        only): the Dirichlet-multinomial derivative in the predicted fractions
        (:func:`multiscale.diagnose.locate.dirichlet_multinomial_grad`), the
        renormalisation ``p = q / sum q``, the floored unaccounted mass, the clip and the
        feed total give ``dl/dm``; the one-stage balance ``m = f + (f T)(M^T - I)`` (and
        ``+ s (f T M^T)_{pan 0} (M^T - I)`` with secondary breakage) gives ``dl/dT`` and
        ``dl/ds``; the selection's derivatives (:meth:`_GridSelection.derivatives`) the
        stress multiplier's and shape's columns, Janssen's coefficient acting through
        ``ln sigma`` as the stress multiplier does. The balance's part is compiled
        (:func:`multiscale.diagnose._sieve_kernels._stage_grad`).
        """
        parts = self._parts(mechanism)
        if any(pp is not None and pp[1] != "bed_stress" for *_, pp in parts):
            return None
        inputs = self._inputs(base, ext, mechanism)
        named, matrix, _, cut, diameters, stress, b, _, _, _ = inputs
        _, _, lam, conc, _ = self._unpack(base)
        mass, probs, again, feed, s = self._forward(inputs)
        g_p, g_conc = dirichlet_multinomial_grad(self.counts, probs, conc)
        d_log, d_b = self._selection.derivatives(diameters, stress, b)
        g = np.empty((feed.shape[0], 3))
        _stage_grad(feed, matrix, s, cut, _LOST_FLOOR, mass, probs, again, g_p, d_log, d_b, g)
        g_log = g[:, 1]  # per unit change of ln sigma
        by_name = {"concentration": g_conc, "stress_multiplier": g_log / lam,
                   "strength_shape": g[:, 2]}
        if s >= 0.0:
            by_name["secondary_breakage"] = g[:, 0]
        if "wall_friction" in named:
            by_name["wall_friction"] = g_log * (-4.0 * self.depth / self.die)
        names = [p.name for p in self.base_parameters]
        for part, i, j, _ in parts:
            names += [part] if part in by_name else [None] * (j - i)
        # np.stack of the columns (NaN where not analytic), filled in place
        out = np.full((self.n_units, len(names)), np.nan)
        for k, name in enumerate(names):
            if name in by_name:
                out[:, k] = by_name[name]
        return out

    def simulate(self, base, rng: np.random.Generator, ext=None, mechanism=None
                 ) -> SieveComponent:
        """Same beds; after-fractions drawn from the (extended) model."""
        p = self.predict(base, np.zeros(0) if ext is None else ext, mechanism)
        sim = object.__new__(SieveComponent)
        sim.__dict__.update(self.__dict__)
        a = self._unpack(base)[3]
        frac = np.array([rng.dirichlet(np.maximum(a * q, 1e-9)) for q in p])
        sim.fractions = frac
        sim.counts = frac * _N_PSEUDO
        sim._start = np.asarray(base, dtype=float).copy()
        sim._models = {}
        return sim

    def comparisons(self, base, ext, mechanism, rng) -> list[Comparison]:
        p = self.predict(base, ext, mechanism)
        a = self._unpack(base)[3]
        labels = class_labels(self.apertures) + ["unaccounted mass (before - after)"]
        obs, exp, z = class_residuals(self.counts, p, a)
        out = [Comparison("sieve_class", lab, self.kind, float(o), float(e), float(zz),
                          float(2 * norm_sf(abs(zz))))
               for lab, o, e, zz in zip(labels, obs, exp, z, strict=True)]
        if self.simulated is not None and mechanism is None:
            frac = self.fractions[:, :-1] / self.fractions[:, :-1].sum(axis=1, keepdims=True)
            obs, exp, z = class_residuals(frac * _N_PSEUDO, self.simulated, a)
            out += [Comparison("sieve_class_vs_simulation", lab, self.kind, float(o), float(e),
                               float(zz), float(2 * norm_sf(abs(zz))))
                    for lab, o, e, zz in zip(labels, obs, exp, z, strict=False)]
        # per-sample breakage excess: fraction below the feed's smallest class, obs - model
        fine = self._fine_mask()
        excess = self.fractions[:, fine].sum(axis=1) - p[:, fine].sum(axis=1)
        for name, values in self.covariates.items():
            c = trend_comparison(excess, values, name, self.kind)
            if c is not None:
                out.append(c)
        return out

    def _fine_mask(self) -> np.ndarray:
        fed = np.flatnonzero(self.before.sum(axis=0) > 0)
        last = fed.max() if fed.size else 0
        mask = np.zeros(self.apertures.size + 1, dtype=bool)
        mask[last + 1:] = True
        return mask

    def describe(self, base, ext, mechanism) -> dict:
        c, r, lam, a, b = self._unpack(base)
        return {"model": "PBM, single break", "c": c, "breakage_from": "fragments.csv" if
                self.breakage_fixed else "fitted to the sieve products",
                "bed_stress_Pa": float(np.median(lam * self.sigma0 * self.a0)),
                "strength_shape_b": b, "concentration": a,
                "dmax_ratio": r, "smallest_fragment_m": self.d_cut0,
                "n_samples": self.n_units, "assumptions": list(self.assumptions)}

    def figure(self, before, after) -> dict:
        """Pooled after-compression mass fraction per sieve class."""
        x = np.arange(self.apertures.size + 1)
        obs = self.fractions.mean(axis=0)
        b = self.predict(before.base, before.ext, None).mean(axis=0)
        a = None if after is None else self.predict(after.base, after.ext,
                                                    after.mechanism).mean(axis=0)
        return {"x": x, "observed": obs, "before": b, "after": a,
                "xlabel": "sieve class (0 = top; " + ", ".join(class_labels(self.apertures))
                + ", unaccounted)", "ylabel": "mass fraction after compression",
                "title": "sieve: after-compression size distribution"}


_LOAD_WORDS = ("load", "force", "stress", "pressure")


def _applied_stress(cov: dict, info: dict, area: float):
    """``(stress per test in Pa, column)`` of a load or stress column of the sieve table (a
    bed compressed to a recorded load), or None. A force is taken over the die area."""
    for name, values in cov.items():
        units = info.get(name, ("1",))[0]
        if units not in ("N", "Pa") or not any(w in name for w in _LOAD_WORDS):
            continue
        v = np.asarray(values, dtype=float)
        if not (np.all(np.isfinite(v)) and np.all(v > 0)):
            continue
        return (v / area if units == "N" else v), name
    return None


def _unreported_pan(ds):
    """A table without a pan: the pan (aperture 0) holds the mass the classes do not report
    (``mass_unreported``, material below the finest sieve and losses; 0 when not given)."""
    import xarray as xr

    unreported = (np.nan_to_num(ds["mass_unreported"].values) if "mass_unreported" in ds
                  else np.zeros(ds["mass_retained"].shape[:2]))
    pan = xr.DataArray(unreported[:, :, None], dims=("test", "stage", "aperture"),
                       coords={"aperture": [0.0]})
    mass = xr.concat([ds["mass_retained"], pan], dim="aperture")
    out = ds.drop_vars(["mass_retained", "mass_unreported"], errors="ignore")
    out = out.drop_dims("aperture").assign(mass_retained=mass)
    finest = float(ds["aperture"].values[-1])
    return out, (f"no pan in the table: the pan (below {finest * 1e3:g} mm) holds the "
                 "unreported mass" + ("" if "mass_unreported" in ds else " (none given: 0)"))


def _intact_feed(ds) -> tuple[np.ndarray, list[str]]:
    """The feed of a sieve table without a 'before' stage: each test's whole mass (its classes
    plus any unreported mass) as one intact specimen in the top class - the set-up of single-
    specimen fragmentation tests (a split-Hopkinson bar sieves the fragments of one cylinder).
    Returns the (test, stage + 1, aperture) masses with the feed first, and the assumption."""
    mass = ds["mass_retained"].values
    total = np.nansum(mass[:, 0, :], axis=1)
    if "mass_unreported" in ds:
        total = total + np.nan_to_num(ds["mass_unreported"].values[:, 0])
    feed = np.zeros((mass.shape[0], 1, mass.shape[2]))
    feed[:, 0, 0] = total
    top = float(ds["aperture"].values[0])
    text = (f"no 'before' stage: each test's feed is taken as one intact specimen retained "
            f"on the top sieve ({top * 1e3:g} mm), its mass the classes' sum plus any "
            "unreported mass")
    for name in ("sample_diameter", "diameter", "specimen_diameter"):
        if name in ds and ds[name].dtype.kind == "f":
            d = np.nanmin(ds[name].values)
            text += (f"; the smallest specimen ({d * 1e3:.3g} mm, {name}) "
                     f"{'is' if d >= top else 'is NOT'} above that sieve")
            break
    return np.concatenate([feed, mass], axis=1), [text]


def _test_matrices(edges: np.ndarray, c: np.ndarray, r: np.ndarray, parent_points: int
                   ) -> np.ndarray:
    """Breakage matrices of B = (d/d_max)^c, d_max = r d_p, one per test, on the classes of
    the descending ``edges`` (n + 1,) and a pan: shape (t, n + 1, n + 1).

    The class integration of :func:`pbm.matrix.breakage_matrix` (Gauss-Legendre points in
    log d_p across each parent class, the pan as the residual), compiled
    (:func:`multiscale.diagnose._sieve_kernels._power_matrices`); for equal parameters it
    equals that matrix to rounding (tested).
    """
    t, w = gauss_legendre_unit(parent_points)
    c = np.ascontiguousarray(c, dtype=float)
    out = np.empty((c.size, edges.size, edges.size))
    _power_matrices(edges, c, np.ascontiguousarray(r, dtype=float), parent_sizes(edges, t), w,
                    out)
    return out


def _simulated_fractions(simulation: dict, apertures: np.ndarray):
    """A simulation archive's predicted after-fractions on the recorded apertures, and its
    smallest fragment (m) when recorded."""
    for ds in simulation.values():
        if "aperture" not in getattr(ds, "dims", {}):
            continue
        var = "mass_fraction" if "mass_fraction" in ds else (
            "mass_retained" if "mass_retained" in ds else None)
        if var is None:
            continue
        da = ds[var]
        for dim in da.dims:
            if dim != "aperture":
                da = da.isel({dim: -1})
        da = da.sel(aperture=apertures, method="nearest")
        frac = da.values / da.values.sum()
        d_min = None
        for key in ("smallest_fragment", "smallest_fragment_m", "d_min"):
            if key in ds.attrs:
                d_min = float(ds.attrs[key])
        return frac, d_min
    return None, None
