"""The small protocol objects :mod:`pbm` takes (it never imports :mod:`multiscale`).

The same objects that drive the DEM satisfy them: ``multiscale.comminution.breakage.
BreakageFunction`` is a :class:`CumulativeBreakage`, ``multiscale.comminution.selection.
Selection`` is a :class:`SelectionFunction`.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class CumulativeBreakage(Protocol):
    """Cumulative breakage function B of Kalman et al. (2009), paper Eq 4.

    ``cumulative(x)`` is the cumulative MASS fraction of the fragments of one parent below
    ``x = d_f / d_max`` (non-decreasing, 0 at ``x = 0``, 1 at ``x >= 1``), and
    ``dmax_ratio = d_max / d_p`` in (0, 1] is the largest fragment relative to the parent.
    """

    dmax_ratio: float

    def cumulative(self, x: np.ndarray) -> np.ndarray: ...


@runtime_checkable
class SelectionFunction(Protocol):
    """Cumulative selection: probability that a particle has broken under a bed stress.

    ``probability(diameter, stress)`` (broadcasting arrays, m and Pa) is the probability
    that a particle of that diameter, never loaded before, breaks when the bed stress rises
    to ``stress``: its largest contact force reaches its strength.  It must be 0 at zero
    stress and non-decreasing in ``stress``.  :mod:`pbm` adds the load memory on top
    (see :mod:`pbm.compression`).
    """

    def probability(self, diameter: np.ndarray, stress: np.ndarray) -> np.ndarray: ...


@runtime_checkable
class BedCompressibility(Protocol):
    """A bed compressibility law: bed stress (Pa) as a function of platen displacement (m)."""

    def stress(self, displacement: np.ndarray) -> np.ndarray: ...


#: The members of each protocol, as ``isinstance`` on a runtime-checkable protocol checks them.
_MEMBERS: dict[type, tuple[str, ...]] = {
    CumulativeBreakage: ("cumulative", "dmax_ratio"),
    SelectionFunction: ("probability",),
    BedCompressibility: ("stress",),
}


def satisfies(obj: object, protocol: type) -> bool:
    """``isinstance(obj, protocol)`` for the protocols of this module, without its cost.

    ``isinstance`` against a runtime-checkable :class:`~typing.Protocol` collects the
    protocol's members on every call (about 40 us on Python 3.11, as long as a PBM stage
    loop); this checks the same thing, that ``obj`` has every member, from a fixed list.
    """
    return all(hasattr(obj, name) for name in _MEMBERS[protocol])
