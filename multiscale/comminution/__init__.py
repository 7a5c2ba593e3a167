"""The comminution functions of Kalman et al. (2009), one module per function.

``strength``  strength distribution P(F) (paper Eqs 1-3, Table 1)
``breakage``  cumulative breakage function B = (d_f/d_max)^c (Eqs 4-7) and fragment sampler
``selection`` probability that a particle in a loaded bed breaks
``equivalence`` impact <-> equivalent (Hertz peak) force, and selection in impact
``fatigue``   damage accumulation under loads below the strength

The same objects drive the DEM (:mod:`dem`) and the PBM (:mod:`pbm`).
"""
