"""Elastic material data for the DEM engine (SI units).

The paper (Singh, McGlinchey & Crapper, Table 6) gives Young's modulus and Poisson's ratio
of the particles and of the steel walls but no density. ``dem`` takes E, nu and density as
parameters; the defaults below are documented literature/reference values, not paper data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dem.errors import DemInputError


@dataclass(frozen=True)
class ElasticMaterial:
    """An isotropic elastic material.

    Parameters
    ----------
    youngs_modulus : float
        E in Pa.
    poisson_ratio : float
        nu, in [0, 0.5).
    density : float
        rho in kg/m^3 (only used for particles).
    name : str
        Label written into result attributes.
    """

    youngs_modulus: float
    poisson_ratio: float
    density: float
    name: str = "material"

    def __post_init__(self) -> None:
        if not (self.youngs_modulus > 0 and math.isfinite(self.youngs_modulus)):
            raise DemInputError(f"{self.name}: Young's modulus must be > 0 Pa, "
                                f"got {self.youngs_modulus}")
        if not (0.0 <= self.poisson_ratio < 0.5):
            raise DemInputError(f"{self.name}: Poisson's ratio must be in [0, 0.5), "
                                f"got {self.poisson_ratio}")
        if not (self.density > 0 and math.isfinite(self.density)):
            raise DemInputError(f"{self.name}: density must be > 0 kg/m^3, got {self.density}")

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + nu)) in Pa."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))


#: Peppercorn, Table 6 of the paper (E = 0.54 GPa, nu = 0.252). Density 1200 kg/m^3 is an
#: ASSUMPTION (the paper gives none): it is the value of the LIGGGHTS reference inputs and lies in
#: the range reported for whole black pepper (true density about 1.1-1.3 g/cm^3).
PEPPERCORN = ElasticMaterial(0.54e9, 0.252, 1200.0, "peppercorn")

#: Steel walls and platen, Table 6 of the paper (E = 200 GPa, nu = 0.3); density 7850 kg/m^3
#: (typical carbon steel, unused by the walls, which move kinematically).
STEEL = ElasticMaterial(200.0e9, 0.3, 7850.0, "steel")


def effective_modulus(a: ElasticMaterial, b: ElasticMaterial) -> float:
    """Hertz effective modulus 1/E* = (1 - nu_a^2)/E_a + (1 - nu_b^2)/E_b (Eq 9), in Pa."""
    return 1.0 / ((1.0 - a.poisson_ratio**2) / a.youngs_modulus
                  + (1.0 - b.poisson_ratio**2) / b.youngs_modulus)


def effective_shear_modulus(a: ElasticMaterial, b: ElasticMaterial) -> float:
    """Mindlin effective shear modulus 1/G* = 2(2-nu_a)(1+nu_a)/E_a + 2(2-nu_b)(1+nu_b)/E_b, Pa."""
    return 1.0 / (2.0 * (2.0 - a.poisson_ratio) * (1.0 + a.poisson_ratio) / a.youngs_modulus
                  + 2.0 * (2.0 - b.poisson_ratio) * (1.0 + b.poisson_ratio) / b.youngs_modulus)


def rayleigh_time(radius: float, material: ElasticMaterial) -> float:
    """Rayleigh time T_R = pi R sqrt(rho/G) / (0.1631 nu + 0.8766) of a sphere, in s."""
    g = material.shear_modulus
    return math.pi * radius * math.sqrt(material.density / g) / (
        0.1631 * material.poisson_ratio + 0.8766)
