"""A population-balance model of bed compression on sieve classes.

``pbm`` never imports :mod:`multiscale` or :mod:`dem`; it receives the selection and
breakage functions as protocol objects.
"""
