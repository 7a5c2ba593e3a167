"""The science layer's numba settings: every kernel of :mod:`multiscale` compiles with them.

:mod:`multiscale` (the comminution functions) knows nothing of the engines it drives, so it
does not take its compiler options from :mod:`dem._jit`; importing
:mod:`multiscale.comminution` must not import :mod:`dem` (``tests/test_layers.py``). The options
are the engine's, written a second time here on purpose (four keys; the test checks that the
two dictionaries stay equal): ``cache=True`` keeps compiled code on disk, ``nogil=True``
releases the GIL, ``error_model='numpy'`` avoids per-division checks and ``fastmath=False``
keeps results bit-reproducible.

No stale-cache invalidation is needed here, unlike :mod:`dem._jit`: numba's on-disk cache is
keyed by the source file of each compiled function, and it goes stale only for a kernel that
calls compiled functions of *another* file. The kernels of this layer
(``multiscale.comminution.breakage._tile_kernel``,
``multiscale.comminution.selection._interpolate_in_place``, the diagnosis's in
``multiscale.diagnose._sieve_kernels``, ``_fragments_kernel``, ``_curves_kernel``,
``_crushing_kernel`` and ``multiscale.diagnose.locate``) call none, so numba's own check
of their file's modification time and size is enough. A kernel added here that calls
compiled code of another module must bring that invalidation with it.

:func:`njit` compiles at the first call (numba is imported then, see :class:`_Kernel`), so a
kernel of this layer is a Python object until then: compiled code cannot call it.
"""

from __future__ import annotations

import functools

#: Options of every compiled kernel of :mod:`multiscale` (equal to ``dem._jit.JIT_OPTIONS``).
JIT_OPTIONS: dict = {"cache": True, "nogil": True, "error_model": "numpy", "fastmath": False}


class _Kernel:
    """A function compiled with :data:`JIT_OPTIONS` at its first call.

    numba is imported then, not when the module defining the kernel is: its import and
    the first dispatch of any compiled function (~0.3 s each on one core) are paid only by
    a run that calls a kernel. The compiled dispatcher (numba's, with its on-disk cache) is
    :attr:`dispatcher`.
    """

    def __init__(self, py_func) -> None:
        functools.update_wrapper(self, py_func)
        self.py_func = py_func
        self._dispatcher = None

    @property
    def dispatcher(self):
        """numba's dispatcher of the kernel (compiled, or loaded from cache, on first use)."""
        if self._dispatcher is None:
            import numba

            self._dispatcher = numba.njit(**JIT_OPTIONS)(self.py_func)
        return self._dispatcher

    def __call__(self, *args):
        return self.dispatcher(*args)


def njit(py_func) -> _Kernel:
    """Decorator: ``@njit`` compiles a function with :data:`JIT_OPTIONS` (at its first call)."""
    return _Kernel(py_func)
