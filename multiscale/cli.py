"""The ``multiscale`` command line.

Sub-commands
------------
``multiscale fit strength FILE``   strength distribution from ``crushing.csv`` (Eqs 1-3, Table 4)
``multiscale fit breakage FILE``   breakage function from ``fragments.csv`` (Eqs 4-7, Table 5)
``multiscale fit curve FILE``      modulus and crushing force from ``curves.csv`` (Table 6)
``multiscale fit impact FILE``     strength and breakage from impact tests (equivalence function)
``multiscale study NAME|FILE``     the main job: the study named by a built-in name or a TOML file
``multiscale show ARCHIVE``        summary of a study archive, figures redrawn
``multiscale diagnose DIR``        locate and explain a mismatch between simulation and recordings
``multiscale inspect DIR``         what the readers understand of a folder (kinds, columns, units)

The CLI only parses arguments, calls the public API and prints; every computation lives in
the modules it calls.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from multiscale import __version__
from multiscale.errors import MultiscaleError


def _check_file_options(args: argparse.Namespace, *names: str) -> None:
    """``--output``/``--plot`` of the sub-commands that take them (``common`` in the parser)
    name files: a folder there (or a file where their folder should be) is the user's fault,
    reported before any work rather than as an OSError after it."""
    for name in names:
        path = getattr(args, name, None)
        if path is None:
            continue
        option = "--" + name
        if path.is_dir():
            raise MultiscaleError(f"{path}: {option} is a folder; give a file name")
        parent = next((q for q in path.parents if q.exists()), None)
        if parent is not None and not parent.is_dir():
            raise MultiscaleError(f"{path}: {option}: {parent} is a file, not a folder")


def _with_understanding(args: argparse.Namespace, result) -> dict | str:
    """A fit's output with what the readers understood of its file or folder."""
    from multiscale.folders import format_report

    if args.json:
        out = result.to_json()
        if result.understanding is not None:
            out["recordings"] = result.understanding
        return out
    head = format_report(result.understanding) + "\n\n" if result.understanding else ""
    return head + result.table()


def _inspect(args: argparse.Namespace) -> dict | str:
    from multiscale.folders import format_report, read_folder

    if not args.folder.is_dir():
        raise MultiscaleError(f"{args.folder}: not a folder (inspect reads a folder of "
                              "recordings)")
    report = read_folder(args.folder)["report"]
    return report if args.json else format_report(report)


def _fit_strength(args: argparse.Namespace) -> dict | str:
    from multiscale import calibrate

    result = calibrate.fit_strength_file(
        args.file, form=args.form, method=args.method, seed=args.seed, output=args.output
    )
    if args.plot:
        from multiscale import figures

        figures.strength_figure(result, args.plot)
    return _with_understanding(args, result)


def _fit_breakage(args: argparse.Namespace) -> dict | str:
    from multiscale import calibrate

    result = calibrate.fit_breakage_file(args.file, output=args.output)
    if args.plot:
        from multiscale import figures

        figures.breakage_figure(result, args.plot)
    return _with_understanding(args, result)


def _fit_curve(args: argparse.Namespace) -> dict | str:
    from multiscale import calibrate

    result = calibrate.fit_curve_file(args.file, output=args.output)
    if args.plot:
        from multiscale import figures

        figures.curve_figure(result, args.plot)
    return _with_understanding(args, result)


def _fit_impact(args: argparse.Namespace) -> dict | str:
    from multiscale.comminution.equivalence import TARGETS, Equivalence
    from multiscale.impact import fit_impact_file

    eq = Equivalence(args.particle_modulus, args.particle_poisson, args.particle_density,
                     *TARGETS[args.target], tangential_weight=args.kappa)
    result = fit_impact_file(args.file, form=args.form, hold_out_speed=args.hold_out_speed,
                             equivalence=eq, fit_tangential=not args.normal_only,
                             strength_from=args.strength_from, output=args.output)
    if args.plot:
        from multiscale import figures

        figures.impact_figure(result.predictions, args.plot)
    return _with_understanding(args, result)


def _study(args: argparse.Namespace) -> dict | str:
    from multiscale import study

    result = study.run_study(
        args.study,
        output=args.output,
        quick=args.quick,
        recordings=args.recordings,
        realisations=args.realisations,
        scheduler=args.scheduler,
        seed=args.seed,
        resume=args.resume,
    )
    return result.to_json() if args.json else result.summary()


def _show(args: argparse.Namespace) -> dict | str:
    from multiscale import study

    return study.show_archive(args.archive, figures_dir=args.figures)


def _diagnose(args: argparse.Namespace) -> dict | str:
    from multiscale.diagnose import diagnose

    report = diagnose(Path(args.recordings), simulation=args.simulation, rng_seed=args.seed,
                      confirm_dem=args.confirm_dem, dem_seeds=tuple(range(args.dem_seeds)))
    if args.output:
        from multiscale.archive import write_dataset

        write_dataset(report.to_dataset(), args.output)
    if args.plot:
        report.plot(args.plot)
    if args.json:
        out = report.to_json_dict()
        out["recordings_understood"] = report.understanding
        return out
    from multiscale.folders import format_report

    head = format_report(report.understanding) + "\n\n" if report.understanding else ""
    return head + report.summary()


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="multiscale",
        description="Particle breakage: comminution functions, DEM with breakage, PBM, diagnosis.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p: argparse.ArgumentParser, *, plot: bool = True) -> None:
        p.add_argument("--json", action="store_true", help="print the result as one JSON object")
        p.add_argument("--output", type=Path, help="write the result to this netCDF file")
        if plot:
            p.add_argument("--plot", type=Path, help="draw the paper-style figure to this PNG")
        p.set_defaults(file_options=("output", "plot") if plot else ("output",))
        p.add_argument("--seed", type=int, default=20261212, help="seed of every random draw")

    fit = sub.add_parser("fit", help="fit a comminution function or a curve from a recording")
    fit_sub = fit.add_subparsers(dest="what", required=True)
    p = fit_sub.add_parser("strength", help="strength distribution from crushing tests")
    p.add_argument("file", type=Path, help="a crushing-test file (any name) or a folder")
    p.add_argument(
        "--form", default="logistic", choices=["logistic", "weibull", "lognormal", "all"]
    )
    p.add_argument(
        "--method", default="mle", choices=["mle", "lsq"],
        help="mle honours censored tests (broken = 0); lsq is the paper's procedure",
    )
    common(p)
    p.set_defaults(handler=_fit_strength)
    p = fit_sub.add_parser("breakage", help="breakage function from fragment sizes")
    p.add_argument("file", type=Path, help="a fragments file (any name) or a folder")
    common(p)
    p.set_defaults(handler=_fit_breakage)
    p = fit_sub.add_parser("curve", help="modulus and crushing force from curves")
    p.add_argument("file", type=Path, help="a curves file (any name) or a folder")
    common(p)
    p.set_defaults(handler=_fit_curve)
    # the equivalence module is numpy-only: building the parser stays light
    from multiscale.comminution.equivalence import DEFAULT_PARTICLE, TARGETS

    p = fit_sub.add_parser("impact", help="strength and breakage from impact tests through the "
                           "equivalence function")
    p.add_argument("file", type=Path, help="size distributions before/after impact with speed "
                   "and angle columns (any name), or a folder")
    p.add_argument("--hold-out-speed", type=float, metavar="V",
                   help="leave out the tests at V m/s and predict them")
    p.add_argument("--form", default="logistic", choices=["logistic", "weibull", "lognormal"])
    p.add_argument("--particle-modulus", type=float, default=DEFAULT_PARTICLE[0], metavar="PA",
                   help="particle Young's modulus (Pa; default glass, an ASSUMPTION)")
    p.add_argument("--particle-poisson", type=float, default=DEFAULT_PARTICLE[1])
    p.add_argument("--particle-density", type=float, default=DEFAULT_PARTICLE[2],
                   metavar="KG_M3")
    p.add_argument("--target", default="stainless_steel", choices=sorted(TARGETS))
    p.add_argument("--normal-only", action="store_true",
                   help="ignore the tangential speed (kappa = 0: pure Hertz normal impact)")
    p.add_argument("--strength-from", type=Path, metavar="DIR",
                   help="predict the impacts from the strength and breakage fitted to these "
                   "compression recordings (crushing tests, fragments) instead of fitting")
    p.add_argument("--kappa", type=float, default=0.0,
                   help="tangential weight used with --strength-from (default 0)")
    common(p)
    p.set_defaults(handler=_fit_impact)

    p = sub.add_parser("inspect", help="what the readers understand of a recordings folder")
    p.add_argument("folder", type=Path, help="folder of recording files (any names, CSV/TSV/xlsx)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(handler=_inspect)

    p = sub.add_parser("study", help="run a study (built-in name or TOML file)")
    p.add_argument("study", help="built-in study name (e.g. peppercorn) or a TOML file")
    p.add_argument("--output", type=Path, help="output directory (default results/<study>/)")
    p.add_argument("--quick", action="store_true", help="a small, fast variant")
    p.add_argument("--recordings", type=Path, help="recording folder replacing the built-in one")
    p.add_argument("--realisations", type=int, default=1, help="DEM seeds run in parallel (dask)")
    p.add_argument("--scheduler", help="address of an existing dask scheduler")
    p.add_argument("--seed", type=int, default=None, help="override the study's seed")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted study from its newest valid checkpoints")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(handler=_study)

    p = sub.add_parser("show", help="summarise a study archive and redraw its figures")
    p.add_argument("archive", type=Path)
    p.add_argument("--figures", type=Path, help="directory for the redrawn figures")
    p.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    p.set_defaults(handler=_show)

    p = sub.add_parser("diagnose", help="locate and explain a simulation/recording mismatch")
    p.add_argument("recordings", type=Path, help="folder of recording files")
    p.add_argument("--simulation", type=Path, help="a study archive to compare with")
    p.add_argument("--confirm-dem", action="store_true",
                   help="confirm a bed-data winner with the bed DEM (costs DEM runs)")
    p.add_argument("--dem-seeds", type=int, default=1, metavar="N",
                   help="DEM seeds 0..N-1 of --confirm-dem (two runs each)")
    common(p)
    p.set_defaults(handler=_diagnose)
    return parser


def _strict_json(value):
    """NaN and infinities (an undefined spread, a fit that failed) as ``null``: ``--json``
    output is standard JSON that any parser (``jq``, JavaScript) reads."""
    if isinstance(value, dict):
        return {k: _strict_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_strict_json(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit code (2 for bad input, 128 + signal
    for a study stopped by SIGINT/SIGTERM after writing its checkpoints)."""
    args = _parser().parse_args(argv)
    from multiscale.interrupt import StudyInterrupted

    try:
        _check_file_options(args, *getattr(args, "file_options", ()))
        out = args.handler(args)
    except StudyInterrupted as err:
        print(f"multiscale: interrupted: {err}", file=sys.stderr)
        return err.exit_code
    except MultiscaleError as err:
        print(f"multiscale: error: {err}", file=sys.stderr)
        return 2
    if isinstance(out, dict):
        out = _strict_json(json.loads(json.dumps(out, default=float)))
        print(json.dumps(out, indent=None, allow_nan=False))
    elif out:
        print(out)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
