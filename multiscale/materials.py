"""The paper's four materials, its wall and its bulk test, from package data.

Tables 2-6 of Singh, McGlinchey & Crapper live in ``multiscale/data/paper_tables.toml``
(read with :mod:`tomllib`, units in the key names); this module converts them to SI:

* Table 2 size range (m), Table 3 crushing-force statistics (N), Table 4 logistic ``a`` (N),
  ``b``, ``R^2``, Table 5 ``c`` range and mean, Table 6 ``E`` (Pa) and ``nu``;
* density (kg/m^3): the paper gives none; each value is a labelled literature value or
  assumption (``density_kind``, ``density_source``);
* ``dmax_ratio`` (sphere-equivalent ``d_max/d_p``): not in the paper, an estimate from the
  text's fragment counts (labelled likewise);
* mustard seeds deform without fragmenting (``fragments = False``): they have a strength
  distribution but no breakage function and no modulus in Table 6.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from functools import cache
from importlib import resources

from multiscale.comminution.breakage import BreakageFunction
from multiscale.comminution.strength import Logistic
from multiscale.errors import MultiscaleError

__all__ = ["BULK_TEST", "MATERIALS", "WALL", "BulkTest", "Material", "Wall", "get_material",
           "paper_tables"]

_MM, _GPA = 1e-3, 1e9


@cache
def _tables() -> dict:
    text = resources.files("multiscale").joinpath("data/paper_tables.toml").read_text("utf-8")
    return tomllib.loads(text)


def paper_tables() -> dict:
    """The raw package data (paper units, as in the TOML file); a fresh copy each call."""
    return tomllib.loads(
        resources.files("multiscale").joinpath("data/paper_tables.toml").read_text("utf-8"))


@dataclass(frozen=True)
class Wall:
    """The platen/wall material (Table 6): ``youngs_modulus`` (Pa), ``poisson_ratio``."""

    youngs_modulus: float
    poisson_ratio: float


@dataclass(frozen=True)
class BulkTest:
    """The paper's bulk compression of peppercorns (SI units; friction is an assumption)."""

    n_particles: int
    size_range: tuple[float, float]
    cylinder_diameter: float
    domain_height: float
    compression: float
    compression_rate: float
    time_step: float
    restitution_particle_particle: float
    restitution_particle_wall: float
    smallest_fragment: float
    dem_broken_particles: int
    friction: float
    friction_source: str


@dataclass(frozen=True)
class Material:
    """One of the paper's materials (SI units).

    Attributes
    ----------
    name : str
        Key: ``mustard_seed``, ``peppercorn``, ``cane_sugar``, ``cake_decoration``.
    size_range : (float, float)
        Table 2 (m).
    crushing_force : dict
        Table 3: ``maximum``, ``minimum``, ``mean``, ``median``, ``std`` (N).
    logistic_a, logistic_b, logistic_r2 : float
        Table 4.
    fragments : bool
        False for mustard seeds (deform without fragmenting).
    c_range, c_mean : tuple / float or None
        Table 5 (None when the material does not fragment).
    youngs_modulus, poisson_ratio : float or None
        Table 6 (Pa); None for mustard seeds.
    density : float
        kg/m^3, *not* from the paper: see ``density_kind`` / ``density_source``.
    dmax_ratio : float or None
        Estimated sphere-equivalent ``d_max/d_p`` (see ``dmax_ratio_source``).
    fragment_count : (int, int) or None
        Range of fragment counts in the paper's text.
    """

    name: str
    label: str
    size_range: tuple[float, float]
    crushing_force: dict
    logistic_a: float
    logistic_b: float
    logistic_r2: float
    fragments: bool
    density: float
    density_kind: str
    density_source: str
    c_range: tuple[float, float] | None = None
    c_mean: float | None = None
    youngs_modulus: float | None = None
    poisson_ratio: float | None = None
    dmax_ratio: float | None = None
    dmax_ratio_source: str = ""
    fragment_count: tuple[int, int] | None = None
    notes: dict = field(default_factory=dict, repr=False)

    def strength(self) -> Logistic:
        """Table 4's logistic strength distribution (Eq 3), ``a`` in N."""
        return Logistic(self.logistic_a, self.logistic_b)

    def breakage(self, dmax_ratio: float | None = None) -> BreakageFunction:
        """Table 5's mean ``c`` with the estimated (or given) ``dmax_ratio``."""
        if not self.fragments:
            raise MultiscaleError(f"{self.label} do not fragment (they deform): no breakage "
                                  "function in the paper")
        return BreakageFunction(self.c_mean, self.dmax_ratio if dmax_ratio is None
                                else dmax_ratio)

    def elastic(self):
        """The particle as a :class:`dem.material.ElasticMaterial` (Table 6 + density)."""
        from dem.material import ElasticMaterial

        if self.youngs_modulus is None:
            raise MultiscaleError(f"{self.label}: the paper gives no Young's modulus")
        return ElasticMaterial(self.youngs_modulus, self.poisson_ratio, self.density,
                               name=self.name)


def _material(name: str, t: dict) -> Material:
    kw = {}
    if "breakage" in t:
        kw["c_range"] = (t["breakage"]["c_min"], t["breakage"]["c_max"])
        kw["c_mean"] = t["breakage"]["c_mean"]
    if "elastic" in t:
        kw["youngs_modulus"] = t["elastic"]["youngs_modulus_GPa"] * _GPA
        kw["poisson_ratio"] = t["elastic"]["poisson_ratio"]
    if "dmax_ratio" in t:
        kw["dmax_ratio"] = t["dmax_ratio"]
        kw["dmax_ratio_source"] = t["dmax_ratio_source"]
    if "fragment_count" in t:
        kw["fragment_count"] = tuple(t["fragment_count"])
    notes = {k: v for k, v in t.items() if k.endswith("note")}
    if "fig5_parent_diameter_mm" in t:
        notes["fig5_parent_diameter"] = t["fig5_parent_diameter_mm"] * _MM
    return Material(
        name=name, label=t["label"], size_range=tuple(v * _MM for v in t["size_mm"]),
        crushing_force=dict(t["crushing_force_N"]), logistic_a=t["logistic"]["a_N"],
        logistic_b=t["logistic"]["b"], logistic_r2=t["logistic"]["r2"],
        fragments=t["fragments"], density=t["density_kg_m3"], density_kind=t["density_kind"],
        density_source=t["density_source"], notes=notes, **kw,
    )


MATERIALS: dict[str, Material] = {
    name: _material(name, t) for name, t in _tables()["materials"].items()
}

WALL = Wall(_tables()["wall"]["youngs_modulus_GPa"] * _GPA, _tables()["wall"]["poisson_ratio"])

_b = _tables()["bulk_test"]
BULK_TEST = BulkTest(
    n_particles=_b["n_particles"], size_range=tuple(v * _MM for v in _b["size_range_mm"]),
    cylinder_diameter=_b["cylinder_diameter_mm"] * _MM, domain_height=_b["domain_height_mm"] * _MM,
    compression=_b["compression_mm"] * _MM,
    compression_rate=_b["compression_rate_mm_min"] * _MM / 60,
    time_step=_b["dem_time_step_us"] * 1e-6,
    restitution_particle_particle=_b["restitution_particle_particle"],
    restitution_particle_wall=_b["restitution_particle_wall"],
    smallest_fragment=_b["smallest_fragment_mm"] * _MM,
    dem_broken_particles=_b["dem_broken_particles"], friction=_b["friction"],
    friction_source=_b["friction_source"],
)
del _b

_ALIASES = {"mustard": "mustard_seed", "pepper": "peppercorn", "black_peppercorn": "peppercorn",
            "sugar": "cane_sugar", "unrefined_cane_sugar": "cane_sugar",
            "cake": "cake_decoration", "sprinkles": "cake_decoration"}


def get_material(name: str) -> Material:
    """The material called ``name`` (case, spaces, hyphens and a plural 's' are forgiven)."""
    key = str(name).strip().lower().replace("-", "_").replace(" ", "_")
    key = _ALIASES.get(key, key)
    if key not in MATERIALS and key.endswith("s"):
        key = _ALIASES.get(key[:-1], key[:-1])
    try:
        return MATERIALS[key]
    except KeyError:
        raise MultiscaleError(f"unknown material {name!r}; known: {sorted(MATERIALS)}") from None
