"""Figures in the paper's style (PNG, matplotlib with the non-interactive Agg backend).

Each function takes a report or Dataset produced elsewhere and a path, draws one figure and
returns the path; nothing here computes physics.

* :func:`strength_figure`   -- Fig 4: cumulative breakage probability and the fitted P(F)
* :func:`breakage_figure`   -- Figs 5-6: cumulative normalised mass vs fragment size, B fit
* :func:`curve_figure`      -- Fig 3: force-displacement curves with the Hertz fit
* :func:`impact_figure`     -- size distributions after impact, measured and predicted
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from multiscale.archive import atomic_write  # noqa: E402
from multiscale.comminution.breakage import normalised_mass  # noqa: E402
from multiscale.comminution.strength import empirical_probability  # noqa: E402
from multiscale.curves import hertz_force  # noqa: E402

__all__ = ["breakage_figure", "curve_figure", "impact_figure", "save", "strength_figure"]


def save(fig, path: str | os.PathLike, **savefig) -> Path:
    """Save a figure atomically (parent folders created) and close it.

    The format follows the file's suffix (PNG when it has none); the image is written to a
    temporary name beside ``path`` and renamed (:func:`multiscale.archive.atomic_write`), so
    an interrupted save leaves the previous figure intact. ``savefig`` keywords go to
    :meth:`matplotlib.figure.Figure.savefig` (default ``dpi=130, bbox_inches="tight"``).
    """
    path = Path(path)
    options = {"dpi": 130, "bbox_inches": "tight", "format": path.suffix[1:].lower() or "png"}
    options.update(savefig)
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, **options))
    finally:
        plt.close(fig)
    return path


def strength_figure(report, path: str | os.PathLike, ax=None) -> Path:
    """Fig 4: empirical cumulative breakage probability with every fitted form.

    Parameters
    ----------
    report : multiscale.calibrate.StrengthReport
    path : path-like
        PNG to write.
    """
    fig, ax = plt.subplots(figsize=(5.2, 3.8)) if ax is None else (ax.figure, ax)
    forces, p = empirical_probability(report.forces, report.broken,
                                      plotting_position=report.best.plotting_position)
    ax.plot(forces, p, "o", ms=3.5, mfc="none", color="k", label="tests")
    grid = np.linspace(0.0, report.forces.max() * 1.15, 400)[1:]
    for fit in report.fits:
        ax.plot(grid, fit.distribution.cdf(grid),
                label=f"{fit.form} ({fit.method}), R² = {fit.r2:.4f}")
    ax.set_xlabel("crushing force F (N)")
    ax.set_ylabel("cumulative breakage probability P")
    ax.set_ylim(0, 1.02)
    ax.set_xlim(0, grid[-1])
    title = report.material.replace("_", " ") if report.material else Path(report.source).name
    ax.set_title(f"strength distribution: {title}")
    ax.legend(frameon=False, fontsize=8, loc="lower right")
    return save(fig, path)


def breakage_figure(report, path: str | os.PathLike, max_particles: int = 10) -> Path:
    """Figs 5-6: cumulative normalised mass of each broken particle and its B fit.

    Parameters
    ----------
    report : multiscale.calibrate.BreakageReport
    """
    fit, ds = report.fit, report.fragments
    fig, (ax_n, ax_b) = plt.subplots(1, 2, figsize=(9.5, 3.8))
    pid_all = ds["particle_id"].values
    size_all = ds["fragment_size"].values
    colours = plt.cm.viridis(np.linspace(0, 0.9, min(max_particles, fit.c.size)))
    for k, pid in enumerate(fit.particle_id[:max_particles]):
        sizes = np.sort(size_all[pid_all == pid])
        m = normalised_mass(sizes)
        cum_mass = np.cumsum(m)
        ax_n.step(cum_mass, np.arange(1, sizes.size + 1) / sizes.size, where="post",
                  color=colours[k], lw=1)
        x = sizes / sizes.max()
        ax_b.plot(x, cum_mass, "o", ms=3.5, color=colours[k])
        xx = np.linspace(0, 1, 200)
        ax_b.plot(xx, xx ** fit.c[k], "-", lw=0.8, color=colours[k])
    xx = np.linspace(0, 1, 200)
    ax_b.plot(xx, xx ** fit.c_mean, "k--", lw=1.6, label=f"mean c = {fit.c_mean:.2f}")
    ax_n.set_xlabel("cumulative normalised mass")
    ax_n.set_ylabel("cumulative number fraction")
    ax_n.set_title("fragment size distributions (Fig 5)")
    ax_b.set_xlabel("d_f / d_max")
    ax_b.set_ylabel("cumulative normalised mass B")
    ax_b.set_title("B = (d_f/d_max)^c fits (Fig 6)")
    ax_b.legend(frameon=False, fontsize=8, loc="upper left")
    for a in (ax_n, ax_b):
        a.set_xlim(0, 1.02)
        a.set_ylim(0, 1.02)
    return save(fig, path)


def curve_figure(report, path: str | os.PathLike, poisson: float = 0.252) -> Path:
    """Fig 3: recorded force-displacement curves with the fitted Hertz loading curve.

    Parameters
    ----------
    report : multiscale.calibrate.CurveReport
    """
    from multiscale import recordings

    ds = getattr(report, "data", None)
    ds = ds if ds is not None else recordings.read_curves(report.source)
    a = report.analysis
    fig, ax = plt.subplots(figsize=(5.8, 3.8))
    ids = ds["particle_id"].values
    for k, pid in enumerate(a["particle_id"].values):
        sel = ids == pid
        x = ds["displacement"].values[sel] * 1e3
        (line,) = ax.plot(x, ds["force"].values[sel], lw=0.8,
                          label=f"particle {pid}, E = {a['E'].values[k] / 1e9:.2f} GPa")
        x0 = a["contact_displacement"].values[k]
        xb = x0 + a["deformation_at_break"].values[k]
        xx = np.linspace(x0, xb, 100)
        ax.plot(xx * 1e3, hertz_force(xx - x0, a["diameter"].values[k], a["E"].values[k],
                                      poisson), "--", color=line.get_color(), lw=1.2)
    ax.set_xlabel("probe displacement (mm)")
    ax.set_ylabel("force (N)")
    ax.set_title("force-displacement curves, Hertz fits dashed (Fig 3)")
    ax.legend(frameon=False, fontsize=7)
    return save(fig, path)


def fragment_distribution_figure(ratios_by_material: dict, path: str | os.PathLike) -> Path:
    """Fig 9: cumulative fragment mass against d/d_max in the DEM, beside B = x^c.

    Parameters
    ----------
    ratios_by_material : dict
        ``label -> (x, mass, c)``: the fragments' ``d/d_max`` (pooled over breaks), their
        masses, and the breakage parameter used.
    """
    n = len(ratios_by_material)
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.4), squeeze=False)
    for ax, (label, (x, mass, c)) in zip(axes[0], ratios_by_material.items(), strict=True):
        order = np.argsort(x)
        cum = np.cumsum(np.asarray(mass)[order]) / np.sum(mass)
        ax.step(np.asarray(x)[order], cum, where="post", color="C0", label="DEM fragments")
        xx = np.linspace(0, 1, 200)
        ax.plot(xx, xx ** c, "k--", label=f"B = x^{c:.2f}")
        ax.set_title(label)
        ax.set_xlabel("d / d_max")
        ax.set_xlim(0, 1.02)
        ax.set_ylim(0, 1.02)
    axes[0][0].set_ylabel("cumulative mass fraction")
    axes[0][0].legend(frameon=False, fontsize=8, loc="upper left")
    fig.suptitle("fragment mass distribution after breakage in the DEM (Fig 9)")
    return save(fig, path)


def size_distribution_figure(populations: dict, path: str | os.PathLike) -> Path:
    """Fig 11: initial (cumulative, by mass) size distributions of the beds.

    Parameters
    ----------
    populations : dict
        ``label -> (sizes (m), cumulative mass fraction)``: either a particle population
        (diameters and masses: cumulated here) marked by ``("particles", d, m)`` or a sieve
        analysis ``("sieve", aperture, cumulative_passing)``.
    """
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    for label, (kind, a, b) in populations.items():
        if kind == "particles":
            order = np.argsort(a)
            ax.step(np.asarray(a)[order] * 1e3, np.cumsum(np.asarray(b)[order]) / np.sum(b),
                    where="post", label=label)
        else:
            keep = np.asarray(a) > 0
            ax.plot(np.asarray(a)[keep] * 1e3, np.asarray(b)[keep], "o-", label=label)
    ax.set_xlabel("particle size (mm)")
    ax.set_ylabel("cumulative mass fraction finer")
    ax.set_ylim(0, 1.02)
    ax.set_title("initial size distribution (Fig 11)")
    ax.legend(frameon=False, fontsize=8)
    return save(fig, path)


def _side_view(ax, x, z, d, colours, title):
    from matplotlib.collections import EllipseCollection

    coll = EllipseCollection(d * 1e3, d * 1e3, np.zeros_like(d), offsets=np.c_[x, z] * 1e3,
                             units="xy", offset_transform=ax.transData,
                             facecolors=colours, edgecolors="0.3", linewidths=0.3)
    ax.add_collection(coll)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x (mm)")


def bed_figure(before: dict, after: dict, path: str | os.PathLike,
               die_radius: float = 0.020, slab: float = 0.010) -> Path:
    """Fig 12: side view of a central slab (|y| < slab/2) of the bed before and after
    compression, broken particles and fragments black, unbroken ones white.

    Parameters
    ----------
    before, after : dict
        ``position`` (n, 3) m, ``diameter`` (n,) m and ``broken`` (n,) bool (before: the
        particles that will break; after: fragments).
    """
    top = max(float(np.max(before["position"][:, 2] + before["diameter"])), 1e-3)
    panel = 3.9  # inches per panel; the height follows the bed's aspect (equal axes)
    height = panel * 1.05 * top / (2 * die_radius) + 1.3
    fig, axes = plt.subplots(1, 2, figsize=(2 * panel + 0.7, height), sharey=True,
                             layout="constrained")
    for ax, state, title in ((axes[0], before, "before compression"),
                             (axes[1], after, "after compression")):
        pos, d, broken = state["position"], state["diameter"], np.asarray(state["broken"])
        central = np.abs(pos[:, 1]) < slab / 2  # a central slab, seen from the side
        pos, d, broken = pos[central], d[central], broken[central]
        order = np.argsort(pos[:, 1])  # draw back to front
        colours = np.where(broken[order, None], [[0.1, 0.1, 0.1, 1.0]], [[1.0, 1.0, 1.0, 1.0]])
        _side_view(ax, pos[order, 0], pos[order, 2], d[order], colours, title)
        ax.set_xlim(-die_radius * 1e3, die_radius * 1e3)
        for xw in (-die_radius, die_radius):
            ax.axvline(xw * 1e3, color="k", lw=1)
    axes[0].set_ylim(0, top * 1e3 * 1.05)
    axes[0].set_ylabel("z (mm)")
    fig.suptitle(f"bed, central {slab * 1e3:g} mm slab seen from the side: broken particles and "
                 "fragments black (Fig 12)")
    return save(fig, path)


def sieve_figure(comparison, path: str | os.PathLike) -> Path:
    """Fig 13: mass fraction per size class of every source (bars; DEM spread as error bars).

    Parameters
    ----------
    comparison : xarray.Dataset
        From :func:`multiscale.compare.sieve_comparison`.
    """
    labels = [str(s) for s in comparison["size_class"].values]
    sources = [str(s) for s in comparison["source"].values]
    fig, ax = plt.subplots(figsize=(1.1 * len(labels) + 2.5, 3.8))
    width = 0.8 / len(sources)
    xpos = np.arange(len(labels))
    for k, src in enumerate(sources):
        frac = comparison["mass_fraction"].sel(source=src).values * 100
        sd = comparison["mass_fraction_sd"].sel(source=src).values * 100
        ax.bar(xpos + (k - (len(sources) - 1) / 2) * width, frac, width, label=src,
               yerr=None if np.all(np.isnan(sd)) else np.nan_to_num(sd), capsize=2)
    ax.set_xticks(xpos, labels)
    ax.set_xlabel("size class (mm)")
    ax.set_ylabel("mass (%)")
    ax.set_title("size distribution after compression (Fig 13)")
    ax.legend(frameon=False, fontsize=8)
    return save(fig, path)


def bed_curve_figure(curves, path: str | os.PathLike) -> Path:
    """Platen force against displacement after first contact, every source (band: +-1 sd).

    Parameters
    ----------
    curves : xarray.Dataset
        From :func:`multiscale.compare.curve_comparison`.
    """
    fig, ax = plt.subplots(figsize=(5.4, 3.8))
    x = curves["displacement"].values * 1e3
    for src in curves["source"].values:
        f = curves["force"].sel(source=src).values
        sd = curves["force_sd"].sel(source=src).values
        (line,) = ax.plot(x, f, label=str(src))
        if np.isfinite(sd).any():
            ax.fill_between(x, f - sd, f + sd, color=line.get_color(), alpha=0.25, lw=0)
    ax.set_xlabel("platen displacement after first contact (mm)")
    ax.set_ylabel("platen force (N)")
    ax.set_title("bed compression")
    ax.legend(frameon=False, fontsize=8)
    return save(fig, path)


def impact_figure(predictions: list[dict], path: str | os.PathLike) -> Path:
    """Measured (markers) and predicted (lines) size distributions after impact, one panel
    per angle, one colour per speed; the naive nearest-speed answer dashed where given.

    Parameters
    ----------
    predictions : list of dict
        ``ImpactFit.predictions`` entries (keys ``speed_m_s``, ``angle_deg``, ``size``,
        ``measured``, ``predicted``, ``kolmogorov``, optional ``naive``), from one or several
        fits (e.g. each held-out speed in turn).
    """
    angles = sorted({round(p["angle_deg"], 3) for p in predictions})
    speeds = sorted({p["speed_m_s"] for p in predictions})
    colours = dict(zip(speeds, plt.cm.viridis(np.linspace(0.0, 0.85, len(speeds))),
                       strict=True))
    lo = min(min(q["size"]) for q in predictions) * 1e6
    hi = max(max(q["size"]) for q in predictions) * 1e6
    ticks = [t for t in (10, 20, 50, 100, 200, 500) if 0.8 * lo <= t <= 1.25 * hi]
    cols = min(4, len(angles))
    rows = -(-len(angles) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 2.6 * rows), sharex=True,
                             sharey=True, squeeze=False)
    for ax, angle in zip(axes.flat, angles, strict=False):
        for p in (q for q in predictions if round(q["angle_deg"], 3) == angle):
            c = colours[p["speed_m_s"]]
            size = np.asarray(p["size"]) * 1e6
            ax.plot(size, p["measured"], "o", ms=3, mfc="none", color=c)
            ax.plot(size, p["predicted"], "-", color=c, lw=1.2,
                    label=f"{p['speed_m_s']:g} m/s, D {p['kolmogorov']:.2f}")
            if p.get("naive") is not None:
                ax.plot(size, p["naive"], "--", color=c, lw=0.9, alpha=0.7)
        ax.set_title(f"{angle:g} deg", fontsize=9)
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        ax.set_xticks(ticks)
        ax.legend(frameon=False, fontsize=6, loc="lower right")
    for ax in axes.flat[len(angles):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("size (um)")
    for ax in axes[:, 0]:
        ax.set_ylabel("cumulative fraction")
    fig.suptitle("after impact: measured (o), predicted (-), nearest other speed (--)",
                 fontsize=10)
    fig.tight_layout()
    return save(fig, path)
