"""All numba options in one place.

Every kernel in :mod:`dem` is compiled with :data:`njit` from this module, so that the
cache, the error model and fastmath are set once for the whole engine.
"""

from __future__ import annotations

import numba

#: Options shared by every compiled kernel. ``cache=True`` keeps compiled code on disk so
#: a second run does not recompile; ``error_model='numpy'`` avoids per-division checks;
#: ``fastmath`` stays off so that results are bit-reproducible across runs.
JIT_OPTIONS: dict = {"cache": True, "nogil": True, "error_model": "numpy", "fastmath": False}

njit = numba.njit(**JIT_OPTIONS)
"""Decorator: ``@njit`` compiles a function with :data:`JIT_OPTIONS`."""
