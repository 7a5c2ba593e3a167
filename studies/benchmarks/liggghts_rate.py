"""LIGGGHTS reference speed for the no-breakage bed: particle-steps per second per phase.

Runs the shipped LIGGGHTS-PUBLIC 3.8 input ``bed.in`` (300 spheres, Hertz with tangential
history, dt = 2e-6 s; see ``shared/reference/liggghts/README.md``) in a temporary directory,
pinned to one core, and reads the per-run lines LIGGGHTS prints::

    Loop time of T on 1 procs for N steps with M atoms

The three runs of ``bed.in`` are marked by ``PHASE_A_BEGIN`` / ``PHASE_B_BEGIN`` /
``PHASE_C_BEGIN`` prints:

- A, insertion: the atom count grows 0 -> 300 during the run but the loop line reports the
  final 300, so ``atoms * steps`` would overcount about twofold; phase A is excluded from the
  rates (its loop time is still recorded).
- B, settling with 300 particles (``tsettle / dt`` steps),
- C, platen compression (55 000 steps).

Rate = atoms * steps / loop_time for B and C. Peak resident memory is the child's own
``ru_maxrss`` (from ``os.wait4``, so each repeat is measured alone).

Usage::

    python studies/benchmarks/liggghts_rate.py --repeats 3
    python studies/benchmarks/liggghts_rate.py --repeats 3 --json

Needs the Debian package: ``apt-get update && apt-get install -y liggghts``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ENV_REFERENCE = "MULTISCALE_LIGGGHTS_REFERENCE"
BINARY_NAMES = ("liggghts", "lmp_auto")
INSTALL_HINT = "apt-get update && apt-get install -y liggghts"
BED_ARGS = ("-var", "VEL", "0.05", "-var", "TAG", "v005", "-var", "SEED", "49979687")

_LOOP_RE = re.compile(
    r"^Loop time of\s+(?P<t>[-+0-9.eE]+)\s+on\s+(?P<procs>\d+)\s+procs?\s+for\s+"
    r"(?P<steps>\d+)\s+steps\s+with\s+(?P<atoms>\d+)\s+atoms",
    re.MULTILINE,
)
_PHASE_RE = re.compile(r"^PHASE_(?P<phase>[A-Z])_BEGIN\b", re.MULTILINE)
_SECTION_RE = re.compile(
    r"^(?P<name>Pair|Neigh|Comm|Outpt|Other)\s+time \(%\) = (?P<t>[-+0-9.eE]+)", re.MULTILINE)
_VERSION_RE = re.compile(r"^LIGGGHTS \(Version (?P<v>[^,)]+)", re.MULTILINE)


def parse_loop_times(log_text: str) -> list[dict]:
    """Read every ``Loop time of T on P procs for N steps with M atoms`` line of a LIGGGHTS log.

    Parameters
    ----------
    log_text : str
        Text of ``log.liggghts`` (or the screen output).

    Returns
    -------
    list of dict
        One dict per run, in log order, with ``loop_time`` (s, float), ``procs``, ``steps`` and
        ``atoms`` (int), ``phase`` (the letter of the last ``PHASE_X_BEGIN`` print before the
        loop line, or None when the input prints no phase markers) and ``sections``: the
        seconds (float) of each line of the time breakdown printed after the loop line and
        before the next one, by lower-case name (``pair``, ``neigh``, ``comm``, ``outpt``,
        ``other``; those the log has).

    LIGGGHTS 3.8 prints rank 0's breakdown only. Its ``Other`` is the loop time less the rest:
    the fixes (walls, gravity, integration) and any wait for the other ranks outside ``Comm``.
    """
    phases = [(m.start(), m.group("phase")) for m in _PHASE_RE.finditer(log_text)]
    loops = list(_LOOP_RE.finditer(log_text))
    ends = [m.start() for m in loops[1:]] + [len(log_text)]
    runs = []
    for m, end in zip(loops, ends, strict=True):
        before = [p for pos, p in phases if pos < m.start()]
        runs.append(
            {
                "loop_time": float(m.group("t")),
                "procs": int(m.group("procs")),
                "steps": int(m.group("steps")),
                "atoms": int(m.group("atoms")),
                "phase": before[-1] if before else None,
                "sections": {s.group("name").lower(): float(s.group("t"))
                             for s in _SECTION_RE.finditer(log_text, m.end(), end)},
            }
        )
    return runs


def parse_version(log_text: str) -> str | None:
    """The version string of the log's banner line (e.g. ``LIGGGHTS-PUBLIC 3.8.0``), or None."""
    m = _VERSION_RE.search(log_text)
    return m.group("v").strip() if m else None


def phase_rates(runs: list[dict]) -> dict[str, float]:
    """Particle-steps per second of the settling (B) and compression (C) runs.

    Parameters
    ----------
    runs : list of dict
        Output of :func:`parse_loop_times` for one ``bed.in`` log.

    Returns
    -------
    dict
        ``settle_particle_steps_per_s`` and ``compress_particle_steps_per_s``,
        each ``atoms * steps / loop_time``.
    """
    by_phase = {r["phase"]: r for r in runs}
    if "B" not in by_phase or "C" not in by_phase:
        raise RuntimeError(
            f"LIGGGHTS log lacks the settling (B) or compression (C) run; phases found: "
            f"{sorted(p for p in by_phase if p)}"
        )
    out = {}
    for key, phase in (("settle", "B"), ("compress", "C")):
        r = by_phase[phase]
        if r["loop_time"] <= 0.0:
            raise RuntimeError(f"phase {phase}: non-positive loop time {r['loop_time']}")
        out[f"{key}_particle_steps_per_s"] = r["atoms"] * r["steps"] / r["loop_time"]
    return out


def find_binary() -> str:
    """Path of the LIGGGHTS executable; RuntimeError with the install hint if there is none."""
    for name in BINARY_NAMES:
        path = shutil.which(name)
        if path:
            return path
    raise RuntimeError(
        f"LIGGGHTS is not installed (none of {', '.join(BINARY_NAMES)} on PATH). "
        f"Install the Debian package: {INSTALL_HINT}"
    )


def find_reference_dir(reference_dir: Path | None = None) -> Path:
    """Folder holding ``bed.in`` and ``platen.stl``.

    Order: the argument, then the environment variable ``MULTISCALE_LIGGGHTS_REFERENCE``, then
    ``<repo>/../shared/reference/liggghts`` relative to this file.
    """
    if reference_dir is None and os.environ.get(ENV_REFERENCE):
        reference_dir = Path(os.environ[ENV_REFERENCE])
    if reference_dir is None:
        repo = Path(__file__).resolve().parents[2]
        reference_dir = repo.parent / "shared" / "reference" / "liggghts"
    reference_dir = Path(reference_dir)
    missing = [n for n in ("bed.in", "platen.stl") if not (reference_dir / n).is_file()]
    if missing:
        raise RuntimeError(
            f"LIGGGHTS reference folder {reference_dir} lacks {', '.join(missing)}; pass "
            f"reference_dir or set {ENV_REFERENCE}"
        )
    return reference_dir


def _pin_prefix() -> list[str]:
    """``taskset -c <one allowed core>`` when available, else nothing."""
    taskset = shutil.which("taskset")
    if taskset is None:
        return []
    core = min(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 0
    return [taskset, "-c", str(core)]


def run_bed_once(binary: str, reference_dir: Path, tsettle: float = 0.4) -> dict:
    """Run ``bed.in`` once in a temporary folder and measure it.

    Returns
    -------
    dict
        ``settle_particle_steps_per_s``, ``compress_particle_steps_per_s``, ``wall_s``,
        ``peak_rss_mb`` (MiB), ``liggghts_version``, ``loops`` (from :func:`parse_loop_times`)
        and ``force_sha256`` (hash of the platen force file, to check that repeats agree).
    """
    with tempfile.TemporaryDirectory(prefix="liggghts_bed_") as tmp:
        work = Path(tmp)
        for name in ("bed.in", "platen.stl"):
            shutil.copy(reference_dir / name, work / name)
        # No "-screen none": this Debian build crashes with it.
        cmd = [*_pin_prefix(), binary, "-in", "bed.in", *BED_ARGS, "-var", "TSETTLE", repr(tsettle)]
        env = dict(os.environ, OMP_NUM_THREADS="1")
        with open(work / "screen.txt", "wb") as screen:
            t0 = time.perf_counter()
            proc = subprocess.Popen(cmd, cwd=work, stdout=screen, stderr=subprocess.STDOUT, env=env)
            _, status, usage = os.wait4(proc.pid, 0)
            wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        log_path = work / "log.liggghts"
        log_text = log_path.read_text(errors="replace") if log_path.exists() else ""
        if proc.returncode != 0:
            tail = (work / "screen.txt").read_text(errors="replace")[-2000:]
            raise RuntimeError(f"LIGGGHTS exited with {proc.returncode}: {' '.join(cmd)}\n{tail}")
        loops = parse_loop_times(log_text)
        force = work / "force_v005.txt"
        digest = hashlib.sha256(force.read_bytes()).hexdigest() if force.exists() else None
    rusage_to_mib = 1024.0 if sys.platform != "darwin" else 1024.0 * 1024.0  # kB (Linux), B (macOS)
    return {
        **phase_rates(loops),
        "wall_s": wall,
        "peak_rss_mb": usage.ru_maxrss / rusage_to_mib,
        "liggghts_version": parse_version(log_text),
        "loops": loops,
        "force_sha256": digest,
    }


def measure_liggghts(
    repeats: int = 1, tsettle: float = 0.4, reference_dir: Path | None = None
) -> dict:
    """LIGGGHTS particle-steps per second on the reference bed, medians over ``repeats`` runs.

    Parameters
    ----------
    repeats : int
        Number of full ``bed.in`` runs (each ~12 s with the default ``tsettle``).
    tsettle : float
        Settling time after insertion [s] (``-var TSETTLE``); 0.4 s = 200 000 steps.
    reference_dir : Path, optional
        Folder with ``bed.in`` and ``platen.stl`` (see :func:`find_reference_dir`).

    Returns
    -------
    dict
        ``settle_particle_steps_per_s``, ``compress_particle_steps_per_s``, ``wall_s``,
        ``peak_rss_mb`` (medians), ``liggghts_version``, ``deterministic`` (all repeats wrote the
        same platen force file), and ``runs`` (the per-run dicts of :func:`run_bed_once`).

    Raises
    ------
    RuntimeError
        If LIGGGHTS is not installed (with the apt-get hint), the reference inputs are missing,
        or a run fails.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    if not tsettle > 0.0:
        raise ValueError(f"tsettle must be > 0, got {tsettle}")
    binary = find_binary()
    ref = find_reference_dir(reference_dir)
    runs = [run_bed_once(binary, ref, tsettle) for _ in range(repeats)]
    keys = ("settle_particle_steps_per_s", "compress_particle_steps_per_s", "wall_s", "peak_rss_mb")
    result = {k: statistics.median(r[k] for r in runs) for k in keys}
    result["liggghts_version"] = runs[0]["liggghts_version"]
    result["deterministic"] = len({r["force_sha256"] for r in runs}) == 1
    result["runs"] = runs
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--tsettle", type=float, default=0.4)
    parser.add_argument("--reference-dir", type=Path, default=None)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    try:
        res = measure_liggghts(args.repeats, args.tsettle, args.reference_dir)
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(res))
        return 0
    print(f"{res['liggghts_version']}, {args.repeats} run(s), medians:")
    print(f"  settling     {res['settle_particle_steps_per_s']:.3e} particle-steps/s")
    print(f"  compression  {res['compress_particle_steps_per_s']:.3e} particle-steps/s")
    print(f"  wall         {res['wall_s']:.2f} s")
    print(f"  peak RSS     {res['peak_rss_mb']:.1f} MiB")
    print(f"  repeats identical (platen force file): {res['deterministic']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
