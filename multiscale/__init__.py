"""Multiscale particle breakage: comminution functions, recordings, studies and diagnosis.

The science layer. It fits the comminution functions of Kalman et al. (2009) from
single-particle recordings and drives the two engines, :mod:`dem` and :mod:`pbm`,
with the very same function objects.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("multiscale-breakage")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

from multiscale.errors import MultiscaleError, RecordingError

__all__ = ["MultiscaleError", "RecordingError", "__version__"]
