"""Figures in the paper's style (PNG, matplotlib with the non-interactive Agg backend).

Each function takes a report or Dataset produced elsewhere and a path, draws one figure and
returns the path; nothing here computes physics.

* :func:`strength_figure`   -- Fig 4: cumulative breakage probability and the fitted P(F)
* :func:`breakage_figure`   -- Figs 5-6: cumulative normalised mass vs fragment size, B fit
* :func:`curve_figure`      -- Fig 3: force-displacement curves with the Hertz fit
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from multiscale.comminution.breakage import normalised_mass  # noqa: E402
from multiscale.comminution.strength import empirical_probability  # noqa: E402
from multiscale.curves import hertz_force  # noqa: E402

__all__ = ["breakage_figure", "curve_figure", "save", "strength_figure"]


def save(fig, path: str | os.PathLike) -> Path:
    """Save a figure as PNG (parent folders created) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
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

    ds = recordings.read_curves(report.source)
    a = report.analysis
    fig, ax = plt.subplots(figsize=(5.8, 3.8))
    ids = ds["particle_id"].values
    for k, pid in enumerate(a["particle_id"].values):
        sel = ids == pid
        x = ds["displacement"].values[sel] * 1e3
        (line,) = ax.plot(x, ds["force"].values[sel], lw=0.8,
                          label=f"particle {int(pid)}, E = {a['E'].values[k] / 1e9:.2f} GPa")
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
