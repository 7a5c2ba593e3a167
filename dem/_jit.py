"""All numba options of the engine in one place.

Every kernel in :mod:`dem` is compiled with :data:`njit` from this module, so that the cache,
the error model and fastmath are set once (:mod:`multiscale` and :mod:`pbm` have their own
``_jit`` modules with the same options: the layers import nothing of each other).

numba's on-disk cache is keyed by each function's own source file only: a kernel that calls
njit functions of *another* module keeps its stale machine code when only that module changes
(an edit, or an upgrade that rewrites the files). The modules whose kernels call (and inline)
other files' kernels are :data:`LINKED_SOURCES`; when the hash of those sources differs from
the stamp stored beside the cache, their cached kernels are dropped so that they recompile
once. The check runs for each cache directory the first time a kernel is decorated there
(before any is loaded), so it also covers ``NUMBA_CACHE_DIR`` and numba's user-wide fallback
for read-only installs. Kernels in self-contained files (``fragmentation.py``) are left to
numba's own per-file check, and edits to files without kernels invalidate nothing.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba

from dem.results import atomic_write  # numpy-only module: no import cycle with the kernels

#: Options shared by every compiled kernel. ``cache=True`` keeps compiled code on disk so
#: a second run does not recompile; ``error_model='numpy'`` avoids per-division checks;
#: ``fastmath`` stays off so that results are bit-reproducible across runs.
JIT_OPTIONS: dict = {"cache": True, "nogil": True, "error_model": "numpy", "fastmath": False}

#: Sources whose kernels inline kernels of other files (and this file, which sets options).
LINKED_SOURCES = ("_jit.py", "contact.py", "contact_block.py", "forces.py", "grid.py", "kernel.py",
                  "parallel.py", "walls.py")

_HERE = Path(__file__).resolve().parent
_checked: set[str] = set()


def _stamp_text() -> str:
    digest = hashlib.sha256(numba.__version__.encode())
    for name in LINKED_SOURCES:
        digest.update(name.encode())
        digest.update((_HERE / name).read_bytes())
    return digest.hexdigest()


def _invalidate_stale_cache(cache: Path) -> None:
    """Remove the cached kernels of :data:`LINKED_SOURCES` in ``cache`` when those sources
    changed since they compiled (their files are named ``<module>.<function>-<line>...``)."""
    stamp_text = _stamp_text()
    stamp = cache / "numba_sources.sha256"
    try:
        if stamp.is_file() and stamp.read_text() == stamp_text:
            return
        stems = tuple(Path(name).stem + "." for name in LINKED_SOURCES)
        for pattern in ("*.nbi", "*.nbc"):
            for f in cache.glob(pattern):
                if f.name.startswith(stems):
                    f.unlink()
        cache.mkdir(parents=True, exist_ok=True)
        # atomic (temporary name, then rename): concurrent imports never read half a stamp
        atomic_write(stamp, lambda tmp: tmp.write_text(stamp_text, encoding="ascii"))
    except OSError:  # a cache directory we cannot write: numba copes on its own
        pass


#: Parallel options of :func:`njit_threads`: only explicit ``prange`` loops run in threads
#: (no implicit parallel NumPy expressions, no loop fusion), so every floating-point operation
#: is the one written in the source and the serial parts stay serial.
PARALLEL_OPTIONS: dict = {"prange": True, "comprehension": False, "setitem": False,
                          "reduction": False, "numpy": False, "stencil": False, "fusion": False}

_numba_njit = numba.njit(**JIT_OPTIONS)
_numba_njit_inline = numba.njit(inline="always", **JIT_OPTIONS)
_numba_njit_threads = numba.njit(parallel=PARALLEL_OPTIONS, **JIT_OPTIONS)

# OpenMP first unless the user chose: its spinning workers start a parallel loop in a few
# microseconds, where TBB took 0.05-0.4 ms per loop on a 2-core host (a time step of a
# 30 000-sphere bed is ~2 ms and has three parallel loops).
if "NUMBA_THREADING_LAYER" not in os.environ and \
        "NUMBA_THREADING_LAYER_PRIORITY" not in os.environ:
    numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]


def njit(function):
    """Decorator: compile ``function`` with :data:`JIT_OPTIONS`, after the stale-cache check
    of the directory numba caches it in (module docstring)."""
    return _with_cache_check(_numba_njit(function))


def njit_inline(function):
    """As :func:`njit`, and inlined by numba into every caller (``inline="always"``): for the
    scalar contact law called once per contact (:func:`dem.contact._contact_force`), which
    LLVM left as a call (~10 % of a 300-sphere step)."""
    return _with_cache_check(_numba_njit_inline(function))


def njit_threads(function):
    """As :func:`njit`, with ``prange`` loops run in threads (:data:`PARALLEL_OPTIONS`). The
    thread count is numba's, set per call with :func:`set_threads`."""
    return _with_cache_check(_numba_njit_threads(function))


def max_threads() -> int:
    """Threads a parallel kernel may use: numba's ``NUMBA_NUM_THREADS`` (all cores unless the
    environment limits it)."""
    return int(numba.config.NUMBA_NUM_THREADS)


def set_threads(threads: int) -> None:
    """Thread count of the next parallel kernel call from this thread."""
    numba.set_num_threads(int(threads))


def _with_cache_check(dispatcher):
    """``dispatcher`` after the stale-cache check of the directory numba caches it in."""
    cache = getattr(getattr(dispatcher, "_cache", None), "_cache_path", None)
    cache = str(cache) if cache else str(_HERE / "__pycache__")
    if cache not in _checked:
        _checked.add(cache)
        _invalidate_stale_cache(Path(cache))
    return dispatcher
