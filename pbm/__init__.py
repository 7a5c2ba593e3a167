"""A population-balance model of bed compression on sieve classes.

``pbm`` never imports :mod:`multiscale` or :mod:`dem`; it receives the selection and
breakage functions as protocol objects.
"""

from pbm.compression import Compression, CompressionModel, compress, selection_table
from pbm.errors import PBMError
from pbm.grid import SizeGrid
from pbm.matrix import breakage_matrix
from pbm.protocols import BedCompressibility, CumulativeBreakage, SelectionFunction
from pbm.results import regroup, to_dataset, write_netcdf
from pbm.stress import PowerLawBed, StressPath

__all__ = [
    "BedCompressibility",
    "Compression",
    "CompressionModel",
    "CumulativeBreakage",
    "PBMError",
    "PowerLawBed",
    "SelectionFunction",
    "SizeGrid",
    "StressPath",
    "breakage_matrix",
    "compress",
    "regroup",
    "selection_table",
    "to_dataset",
    "write_netcdf",
]
