"""All numba options in one place.

Every kernel in :mod:`dem` (and the fragment sampler of :mod:`multiscale`) is compiled with
:data:`njit` from this module, so that the cache, the error model and fastmath are set once.

numba's on-disk cache is keyed by each function's own source file only: a kernel that calls
njit functions of *another* module keeps its stale machine code when only that module changes
(an edit, or an upgrade that rewrites the files). At import this module therefore compares a
hash of the engine's sources with the stamp stored beside the cache and, when they differ,
drops the engine's cached kernels so that they recompile once.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numba

from dem.results import atomic_write  # numpy-only module: no import cycle with the kernels

#: Options shared by every compiled kernel. ``cache=True`` keeps compiled code on disk so
#: a second run does not recompile; ``error_model='numpy'`` avoids per-division checks;
#: ``fastmath`` stays off so that results are bit-reproducible across runs.
JIT_OPTIONS: dict = {"cache": True, "nogil": True, "error_model": "numpy", "fastmath": False}


def _invalidate_stale_cache() -> None:
    """Remove cached kernels of ``dem/`` when any of its sources changed since they compiled."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256(numba.__version__.encode())
    for source in sorted(here.glob("*.py")):
        digest.update(source.name.encode())
        digest.update(source.read_bytes())
    stamp_text = digest.hexdigest()
    cache = here / "__pycache__"
    stamp = cache / "numba_sources.sha256"
    try:
        if stamp.is_file() and stamp.read_text() == stamp_text:
            return
        for pattern in ("*.nbi", "*.nbc"):
            for f in cache.glob(pattern):
                f.unlink()
        cache.mkdir(exist_ok=True)
        # atomic (temporary name, then rename): concurrent imports never read half a stamp
        atomic_write(stamp, lambda tmp: tmp.write_text(stamp_text, encoding="ascii"))
    except OSError:  # read-only install: numba falls back to its user cache directory
        pass


_invalidate_stale_cache()

njit = numba.njit(**JIT_OPTIONS)
"""Decorator: ``@njit`` compiles a function with :data:`JIT_OPTIONS`."""
