"""A numba discrete-element engine for spheres with Hertz-Mindlin contact and break events.

``dem`` never imports :mod:`multiscale` or :mod:`pbm`; it takes the comminution
functions as small protocol objects (see :mod:`dem.protocols`).
"""
