"""Package data of the paper's Tables 2-6 and the Material objects."""

from __future__ import annotations

import math

import numpy as np
import pytest

from multiscale.comminution.breakage import BreakageFunction
from multiscale.comminution.strength import Logistic
from multiscale.errors import MultiscaleError
from multiscale.materials import BULK_TEST, MATERIALS, WALL, get_material, paper_tables

NAMES = ["mustard_seed", "peppercorn", "cane_sugar", "cake_decoration"]


def test_all_four_materials_present_with_si_units():
    assert sorted(MATERIALS) == sorted(NAMES)
    pep = MATERIALS["peppercorn"]
    assert pep.size_range == pytest.approx((3.4e-3, 5.4e-3))
    assert pep.youngs_modulus == pytest.approx(0.54e9)
    assert pep.poisson_ratio == 0.252
    assert pep.c_range == (4.05, 13.99) and pep.c_mean == 6.38
    assert pep.crushing_force["median"] == 56.45
    assert pep.density == 1200.0
    assert WALL.youngs_modulus == pytest.approx(200e9) and WALL.poisson_ratio == 0.3


def test_every_non_paper_value_is_labelled():
    raw = paper_tables()["materials"]
    for name, t in raw.items():
        assert t["density_kind"] in ("literature", "assumption", "literature/assumption")
        assert "not in the paper" in t["density_source"], name
        if t["fragments"]:
            assert t["dmax_ratio_kind"] == "estimate"
            assert "not in the paper" in t["dmax_ratio_source"]
    assert paper_tables()["bulk_test"]["friction_kind"] == "assumption"


def test_mustard_deforms_without_fragmenting():
    m = get_material("Mustard seeds")
    assert m.fragments is False
    assert m.c_mean is None and m.youngs_modulus is None
    assert "deformed" in m.notes["fragments_note"]
    assert isinstance(m.strength(), Logistic)
    with pytest.raises(MultiscaleError):
        m.breakage()
    with pytest.raises(MultiscaleError):
        m.elastic()


@pytest.mark.parametrize("name", NAMES)
def test_strength_is_table4_logistic(name):
    m = MATERIALS[name]
    s = m.strength()
    assert (s.a, s.b) == (m.logistic_a, m.logistic_b)
    assert s.median() == pytest.approx(m.logistic_a)
    # Table 4's a is "quite close to the median crushing force" of Table 3 (paper text)
    assert abs(s.a - m.crushing_force["median"]) / m.crushing_force["median"] < 0.05
    cf = m.crushing_force
    assert cf["minimum"] <= cf["median"] <= cf["maximum"]
    assert cf["minimum"] <= cf["mean"] <= cf["maximum"]
    assert 0.99 < m.logistic_r2 < 1


@pytest.mark.parametrize("name", NAMES[1:])
def test_breakage_is_table5_mean_c_and_sampler_counts(name):
    m = MATERIALS[name]
    bf = m.breakage()
    assert isinstance(bf, BreakageFunction)
    assert bf.c == m.c_mean and m.c_range[0] <= m.c_mean <= m.c_range[1]
    # the dmax_ratio estimate gives fragment counts inside the text's range (median
    # over 200 parents of the Fig 5 parent size, microscope-scale d_min = 30 um)
    rng = np.random.default_rng(1)
    d_p = m.notes["fig5_parent_diameter"]
    counts = [bf.fragments(rng, d_p, 30e-6)[0].size for _ in range(200)]
    lo, hi = m.fragment_count
    assert lo <= np.median(counts) <= hi
    e = m.elastic()
    assert e.youngs_modulus == m.youngs_modulus and e.density == m.density


def test_bulk_test_facts():
    b = BULK_TEST
    assert b.n_particles == 300
    assert b.size_range == pytest.approx((3.34e-3, 5.15e-3))
    assert b.cylinder_diameter == pytest.approx(0.04)
    assert b.compression == pytest.approx(5e-3)
    assert b.time_step == pytest.approx(2e-6)
    assert (b.restitution_particle_particle, b.restitution_particle_wall) == (0.3, 0.5)
    assert b.smallest_fragment == pytest.approx(1e-3)
    assert b.dem_broken_particles == 43
    assert b.friction == 0.5
    assert b.compression_rate == pytest.approx(1e-3 / 60)
    assert math.isfinite(b.domain_height)


def test_get_material_aliases():
    assert get_material("peppercorns") is MATERIALS["peppercorn"]
    assert get_material("Cake-Decorations") is MATERIALS["cake_decoration"]
    assert get_material("unrefined cane sugar") is MATERIALS["cane_sugar"]
    with pytest.raises(MultiscaleError):
        get_material("granite")
