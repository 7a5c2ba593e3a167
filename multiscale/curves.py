"""Analysis of texture-analyser force-displacement curves (paper Fig 3, Table 6).

A single-particle compression curve has four regions (Fig 3): A, the probe approaches and
the force is zero; B, the particle is loaded elastically until it breaks and the force drops
suddenly; C, the fragments rearrange and break again (peaks); D, the compacted fragments
make the force rise steeply. From the curve this module finds

* the primary break: the first local maximum followed, within ``drop_window`` of probe
  travel, by a fall of at least ``drop_fraction`` of its force without the force rising
  above it first. The crushing force is that maximum (Table 3 is built from these peaks);
* the contact point (end of Region A) and Young's modulus, from a least-squares fit of the
  Hertz law for a sphere compressed between two flat platens to the loading part,

      F = F0 + 4/3 E* sqrt(R) ((delta - delta0)_+ / 2)^1.5,
      1/E* = (1 - nu_p^2)/E_p + (1 - nu_w^2)/E_w                      (paper Eq 9),

  with ``delta`` the probe displacement, each of the two contacts taking half of it. The
  contact offset ``delta0``, the scale and a load-cell offset ``F0`` are fitted together
  (the contact point is uncertain in noisy data): ``F0`` and the scale are linear given
  ``delta0``, so ``delta0`` is found by a grid search refined by a bounded scalar
  minimisation of the residual sum of squares.

Defaults follow Table 6: particle Poisson ratio 0.252, wall (steel) 200 GPa and 0.3. The
paper obtained E from the second unloading of a 2-5 N load-unload cycle; this module fits
the first loading up to ``fit_fraction`` of the crushing force (the ``fit_range`` argument
selects another force window, e.g. (2, 5) N).

When no sudden drop is found (mustard seeds deform grossly without fragmenting) the crushing
force is the first prominent maximum (the yield peak) and ``sudden_drop`` is False; when the
force only rises, it is NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr
from scipy.optimize import minimize_scalar

from multiscale.errors import MultiscaleError

__all__ = [
    "CurveAnalysis",
    "analyse_curve",
    "analyse_curves",
    "effective_modulus",
    "hertz_force",
    "synthetic_curve",
]


@dataclass(frozen=True)
class CurveAnalysis:
    """What :func:`analyse_curve` found in one force-displacement curve.

    Attributes
    ----------
    contact_displacement : float
        Probe displacement at first contact (end of Region A), m (fitted ``delta0``).
    contact_index : int
        First sample at or after the contact point.
    break_index : int or None
        Sample of the primary break (None when the force never peaks).
    crushing_force : float
        Force at the primary break, N (NaN when there is none).
    break_displacement : float
        Probe displacement at the break, m.
    deformation_at_break : float
        ``break_displacement - contact_displacement``, m.
    sudden_drop : bool
        The break is followed by a sudden drop (False: gross deformation, yield peak).
    E : float
        Young's modulus of the particle, Pa (NaN when the diameter is unknown).
    E_residual : float
        Root-mean-square force residual of the Hertz fit, N.
    E_relative_residual : float
        ``E_residual`` divided by the largest fitted force.
    force_offset : float
        Fitted load-cell offset ``F0``, N.
    n_fit : int
        Number of samples in the fit window.
    """

    contact_displacement: float
    contact_index: int
    break_index: int | None
    crushing_force: float
    break_displacement: float
    deformation_at_break: float
    sudden_drop: bool
    E: float
    E_residual: float
    E_relative_residual: float
    force_offset: float
    n_fit: int


def effective_modulus(E_p, poisson=0.252, wall_modulus=200e9, wall_poisson=0.3):
    """E* of a particle-wall contact, Pa: 1/E* = (1-nu_p^2)/E_p + (1-nu_w^2)/E_w (Eq 9)."""
    return 1.0 / ((1.0 - poisson**2) / E_p + (1.0 - wall_poisson**2) / wall_modulus)


def hertz_force(displacement, diameter, E, poisson=0.252, wall_modulus=200e9, wall_poisson=0.3):
    """Hertz force of a sphere between two platens, N.

    Parameters
    ----------
    displacement : array_like
        Platen displacement after contact, m (negative values give 0).
    diameter : float
        Sphere diameter, m.
    E : float
        Young's modulus of the sphere, Pa.
    """
    delta = np.clip(np.asarray(displacement, dtype=float), 0.0, None)
    e_star = effective_modulus(E, poisson, wall_modulus, wall_poisson)
    return 4.0 / 3.0 * e_star * np.sqrt(diameter / 2.0) * (delta / 2.0) ** 1.5


def _find_break(x, f, drop_fraction, drop_window, min_force):
    """Index of the first peak followed by a sudden drop, else None."""
    n = f.size
    inner = np.arange(1, n - 1)
    peaks = inner[(f[1:-1] >= f[:-2]) & (f[1:-1] > f[2:]) & (f[1:-1] >= min_force)]
    ends = np.searchsorted(x, x[peaks] + drop_window, side="right")
    for i, end in zip(peaks.tolist(), ends.tolist(), strict=True):
        after = f[i + 1 : max(end, i + 2)]
        above = np.flatnonzero(after > f[i])
        if above.size:
            after = after[: above[0]]
        if after.size and after.min() <= (1.0 - drop_fraction) * f[i]:
            return i
    return None


def _yield_peak(f, min_force, prominence):
    """First local maximum standing ``prominence`` above the following minimum."""
    from scipy.signal import find_peaks

    peaks, _ = find_peaks(f, height=min_force, prominence=prominence)
    return int(peaks[0]) if peaks.size else None


def _fit_hertz(x, f, lo):
    """Least squares of f = F0 + K (x - x0)_+^1.5 over x0 in [lo, x[-1]]; (x0, K, F0, rss)."""

    def solve(x0):
        g = np.clip(x - x0, 0.0, None) ** 1.5
        a = np.column_stack([np.ones_like(g), g])
        coef, *_ = np.linalg.lstsq(a, f, rcond=None)
        r = f - a @ coef
        return float(r @ r), coef

    hi = float(x[-1])
    grid = np.linspace(lo, hi, 200)[:-1]
    rss = np.array([solve(x0)[0] for x0 in grid])
    k = int(np.argmin(rss))
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    if b > a:
        res = minimize_scalar(
            lambda x0: solve(x0)[0],
            bounds=(a, b),
            method="bounded",
            options={"xatol": 1e-6 * (hi - lo)},
        )
        x0 = float(res.x) if res.fun <= rss[k] else float(grid[k])
    else:
        x0 = float(grid[k])
    value, (f0, scale) = solve(x0)
    return x0, float(scale), float(f0), value


def analyse_curve(
    displacement,
    force,
    diameter: float | None,
    poisson: float = 0.252,
    wall_modulus: float = 200e9,
    wall_poisson: float = 0.3,
    *,
    drop_fraction: float = 0.2,
    drop_window: float = 50e-6,
    fit_fraction: float = 0.8,
    fit_range: tuple[float, float] | None = None,
) -> CurveAnalysis:
    """Contact point, primary break and Young's modulus of one compression curve.

    Parameters
    ----------
    displacement, force : array_like (n,)
        Probe displacement (m, increasing while loading) and force (N) of one curve.
    diameter : float or None
        Particle diameter, m (the ``diameter_mm`` column); None or NaN gives E = NaN.
    poisson, wall_modulus, wall_poisson : float
        Particle Poisson ratio and wall modulus (Pa) and Poisson ratio (Table 6).
    drop_fraction : float
        A break is a fall of at least this fraction of the peak force ...
    drop_window : float
        ... within this probe travel after the peak, m.
    fit_fraction : float
        Fit the loading part up to this fraction of the crushing force.
    fit_range : (float, float), optional
        Fit only samples with force in [lo, hi] N (plus the approach before them).

    Returns
    -------
    CurveAnalysis
    """
    x = np.asarray(displacement, dtype=float).ravel()
    f = np.asarray(force, dtype=float).ravel()
    if x.shape != f.shape or x.size < 5:
        raise MultiscaleError("analyse_curve: need displacement and force of equal length >= 5")
    if not (np.isfinite(x).all() and np.isfinite(f).all()):
        raise MultiscaleError("analyse_curve: non-finite displacement or force")
    if (np.diff(x) < 0).any():
        raise MultiscaleError("analyse_curve: displacement must not decrease (loading curve)")
    if not 0 < drop_fraction < 1 or not 0 < fit_fraction <= 1:
        raise MultiscaleError("analyse_curve: drop_fraction and fit_fraction must be in (0, 1]")
    peak_force = float(f.max())
    noise = float(np.std(f[: max(5, f.size // 20)]))
    min_force = max(0.05 * peak_force, 10 * noise)
    i_break = _find_break(x, f, drop_fraction, drop_window, min_force)
    sudden = i_break is not None
    if i_break is None:
        i_break = _yield_peak(f, min_force, prominence=max(0.02 * peak_force, 5 * noise))
    if i_break is None:
        top = int(np.argmax(f))
        crushing = np.nan
        fit_top = fit_fraction * peak_force
    else:
        top = i_break
        crushing = float(f[i_break])
        fit_top = fit_fraction * crushing
    lo_force = -np.inf
    if fit_range is not None:
        lo_force, fit_top = float(fit_range[0]), float(fit_range[1])
    loading = f[: top + 1]
    above = np.flatnonzero(loading > fit_top)
    end = int(above[0]) if above.size else top + 1
    start = 0
    if np.isfinite(lo_force):
        # keep the approach before the window only through the offset: start where force first
        # exceeds the lower bound, minus as many samples as the window is long
        first = np.flatnonzero(loading >= lo_force)
        start = int(first[0]) if first.size else 0
    if end - start < 4:
        raise MultiscaleError("analyse_curve: fewer than 4 samples in the Hertz fit window")
    xs, fs = x[start:end], f[start:end]
    x0, scale, f0, rss = _fit_hertz(xs, fs, float(x[0]))
    n_fit = xs.size
    rms = float(np.sqrt(rss / n_fit))
    span = float(np.max(np.abs(fs - f0))) or 1.0
    if diameter is None or not np.isfinite(diameter) or diameter <= 0 or scale <= 0:
        E = np.nan
    else:
        # scale = 4/3 E* sqrt(R) / 2^1.5
        e_star = scale * 0.75 * 2.0**1.5 / np.sqrt(diameter / 2.0)
        inverse = (1.0 / e_star - (1.0 - wall_poisson**2) / wall_modulus) / (1.0 - poisson**2)
        E = 1.0 / inverse if inverse > 0 else np.inf
    contact_index = int(np.searchsorted(x, x0, side="left"))
    break_x = float(x[i_break]) if i_break is not None else np.nan
    return CurveAnalysis(
        contact_displacement=x0,
        contact_index=contact_index,
        break_index=i_break,
        crushing_force=crushing,
        break_displacement=break_x,
        deformation_at_break=break_x - x0,
        sudden_drop=sudden,
        E=float(E),
        E_residual=rms,
        E_relative_residual=rms / span,
        force_offset=f0,
        n_fit=n_fit,
    )


def analyse_curves(ds: xr.Dataset, **kwargs) -> xr.Dataset:
    """:func:`analyse_curve` for every curve of a :func:`~multiscale.recordings.read_curves`
    Dataset.

    Parameters
    ----------
    ds : xarray.Dataset
        ``displacement`` (m), ``force`` (N), ``diameter`` (m) on ``sample`` with a
        ``particle_id`` coordinate.
    **kwargs
        Passed to :func:`analyse_curve` (Poisson ratios, wall modulus, thresholds).

    Returns
    -------
    xarray.Dataset
        Dimension ``particle_id`` (p,): ``crushing_force`` (N), ``break_displacement``,
        ``contact_displacement``, ``deformation_at_break``, ``diameter`` (m), ``E`` (Pa),
        ``E_residual`` (N), ``E_relative_residual`` (1), ``sudden_drop`` (int8).
    """
    for name in ("displacement", "force", "particle_id"):
        if name not in ds.variables:
            raise MultiscaleError(f"analyse_curves: the Dataset has no {name!r}")
    ids = ds["particle_id"].values
    x_all, f_all = ds["displacement"].values, ds["force"].values
    d_all = ds["diameter"].values if "diameter" in ds else np.full(ids.size, np.nan)
    unique = ids[np.sort(np.unique(ids, return_index=True)[1])]  # in order of appearance
    fields = [
        "crushing_force",
        "break_displacement",
        "contact_displacement",
        "deformation_at_break",
        "E",
        "E_residual",
        "E_relative_residual",
    ]
    out = {k: np.full(unique.size, np.nan) for k in fields}
    diameter = np.full(unique.size, np.nan)
    sudden = np.zeros(unique.size, dtype=np.int8)
    for k, pid in enumerate(unique):
        sel = ids == pid
        diameter[k] = d_all[sel][0]
        try:
            res = analyse_curve(x_all[sel], f_all[sel], diameter[k], **kwargs)
        except MultiscaleError as err:
            raise MultiscaleError(f"curve of particle {pid}: {err}") from err
        for name in fields:
            out[name][k] = getattr(res, name)
        sudden[k] = res.sudden_drop
    meta = {
        "crushing_force": ("N", "crushing force (primary break peak)"),
        "break_displacement": ("m", "probe displacement at the primary break"),
        "contact_displacement": ("m", "probe displacement at first contact (end of Region A)"),
        "deformation_at_break": ("m", "deformation between contact and break"),
        "E": ("Pa", "Young's modulus from the Hertz fit of the loading part"),
        "E_residual": ("N", "rms force residual of the Hertz fit"),
        "E_relative_residual": ("1", "rms residual over the largest fitted force"),
    }
    data = {
        k: ("particle_id", v, {"units": meta[k][0], "long_name": meta[k][1]})
        for k, v in out.items()
    }
    data["diameter"] = ("particle_id", diameter, {"units": "m", "long_name": "particle diameter"})
    data["sudden_drop"] = (
        "particle_id",
        sudden,
        {"units": "1", "long_name": "break followed by a sudden drop"},
    )
    coords = {
        "particle_id": ("particle_id", unique, {"units": "1", "long_name": "particle identifier"})
    }
    attrs = {k: v for k, v in ds.attrs.items() if k != "recording_kind"}
    attrs["analysis"] = "multiscale.curves.analyse_curves (Hertz fit, two platens)"
    return xr.Dataset(data, coords=coords, attrs=attrs)


def synthetic_curve(
    rng: np.random.Generator,
    diameter: float,
    E: float,
    crushing_force: float,
    *,
    poisson: float = 0.252,
    wall_modulus: float = 200e9,
    wall_poisson: float = 0.3,
    speed: float = 1e-3,
    rate: float = 500.0,
    approach: float = 0.2e-3,
    noise: float = 0.01,
    sudden_drop: bool = True,
    max_force: float | None = None,
    resolution: float = 1e-3,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A texture-analyser curve with the four regions of Fig 3, for reconstruction and tests.

    Region A: ``approach`` of probe travel at zero force. Region B: Hertz loading (two
    platens, :func:`hertz_force`) until the force reaches ``crushing_force``; that sample
    carries exactly ``crushing_force`` (no noise), the break. With ``sudden_drop`` the next
    sample falls to 10-35 % of it; Region C is a run of fragment peaks (15-60 % of the
    crushing force) until the fragments are compacted at 55-70 % of the diameter; Region D
    rises steeply until ``max_force`` (default 1.5 x crushing force, at most the 294.3 N of
    the 30 kg load cell), where the probe retracts and the recording ends. Without
    ``sudden_drop`` (gross deformation, mustard seeds) the force declines gently (about
    15 % over 0.3 mm) before compaction. Gaussian noise ``noise`` (N) is added away from the
    break sample, and forces are rounded to ``resolution`` (N).

    Returns
    -------
    time (s), displacement (m), force (N) : ndarray (n,)
        Sampled at ``rate`` (Hz) with the probe moving at ``speed`` (m/s).
    """
    if not (diameter > 0 and E > 0 and crushing_force > 0):
        raise MultiscaleError("synthetic_curve: diameter, E and crushing_force must be > 0")
    step = speed / rate
    if max_force is None:
        max_force = min(1.5 * crushing_force, 294.3)
    # Region B: Hertz loading from contact at x = approach (+ a sub-sample offset)
    contact = approach + rng.uniform(0, step)
    n_max = int(np.ceil((approach + diameter) / step)) + 2
    x = np.arange(n_max) * step
    f = hertz_force(x - contact, diameter, E, poisson, wall_modulus, wall_poisson)
    k_break = int(np.argmax(f >= crushing_force))
    if f[k_break] < crushing_force:
        raise MultiscaleError("synthetic_curve: the particle is never loaded to its strength")
    force = np.empty(n_max)
    force[: k_break + 1] = f[: k_break + 1]
    force[k_break] = crushing_force
    compacted = contact + rng.uniform(0.55, 0.70) * diameter
    k = k_break + 1
    if sudden_drop:
        level = rng.uniform(0.10, 0.35) * crushing_force
        while k < n_max and x[k] < compacted:
            length = rng.uniform(0.02e-3, 0.15e-3)
            height = rng.uniform(0.15, 0.60) * crushing_force
            m = max(2, int(length / step))
            s = np.arange(1, m + 1) / m
            seg = level + (height - level) * s**1.5
            stop = min(n_max, k + m)
            force[k:stop] = seg[: stop - k]
            k = stop
            level = rng.uniform(0.05, 0.30) * crushing_force
    else:
        while k < n_max and x[k] < compacted:
            travelled = x[k] - x[k_break]
            force[k] = crushing_force * max(0.85, 1.0 - 0.15 * travelled / 0.3e-3)
            k += 1
    # Region D: steep (quadratic) rise from the last level to the preset maximum
    start, x_d = force[k - 1], x[k - 1]
    length = rng.uniform(0.15e-3, 0.30e-3)
    while k < n_max:
        force[k] = start + (max_force - start) * ((x[k] - x_d) / length) ** 2
        k += 1
        if force[k - 1] >= max_force:
            force[k - 1] = max_force
            break
    x, force = x[:k], force[:k]
    noisy = force + rng.normal(0.0, noise, k)
    if resolution:
        noisy = np.round(noisy / resolution) * resolution
    noisy[k_break] = crushing_force
    return x / speed, x, noisy
