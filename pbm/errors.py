"""The population-balance model's own error type."""

from __future__ import annotations


class PBMError(ValueError):
    """A fault in the input to :mod:`pbm` (bad grid, bad feed, bad stress path, bad function)."""
