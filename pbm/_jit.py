"""All numba options of :mod:`pbm` in one place (``pbm`` may not import :mod:`dem`).

Every kernel of :mod:`pbm` is compiled with :data:`njit` from this module.  The kernels all
live in :mod:`pbm._kernels` and call no njit function of another module, so numba's own
on-disk cache check (keyed by the kernel's source file) is enough to recompile them after
an edit; no source stamp is needed (unlike ``dem._jit``, whose kernels span modules).
"""

from __future__ import annotations

import numba

#: Options shared by every compiled kernel of ``pbm``: ``cache=True`` keeps the compiled
#: code on disk, ``error_model='numpy'`` avoids per-division checks, ``fastmath`` stays off
#: so that every result is reproducible (the same IEEE operations in the same order).
JIT_OPTIONS: dict = {"cache": True, "nogil": True, "error_model": "numpy", "fastmath": False}

njit = numba.njit(**JIT_OPTIONS)
"""Decorator: ``@njit`` compiles a function with :data:`JIT_OPTIONS`."""
