"""Contact-law validation: restitution (calibrated and LIGGGHTS damping), Hertz curve, and the
LIGGGHTS single-sphere reference."""

from pathlib import Path

import numpy as np
import pytest

from dem.contact import ContactModel, calibrated_alpha, damping_alpha, restitution_of_alpha
from dem.material import PEPPERCORN
from dem.particles import Particles
from dem.scenarios import single_particle
from dem.simulation import Simulation
from dem.walls import floor

DATA = Path(__file__).parent / "data" / "liggghts"
E_VALUES = [0.1, 0.3, 0.5, 0.7, 0.9]


@pytest.mark.parametrize("e", E_VALUES)
def test_calibration_inverts_the_oscillator(e):
    assert restitution_of_alpha(calibrated_alpha(e)) == pytest.approx(e, rel=1e-8)


def _wall_impact(e, v0, damping="restitution", d=4.3e-3):
    contact = ContactModel(restitution_pw=e, friction_pw=0.0, damping=damping)
    p = Particles(2)
    r = d / 2
    p.add([[0.0, 0.0, r]], r, density=PEPPERCORN.density, v=[[0.0, 0.0, -v0]])
    sim = Simulation(p, [floor(0.0)], contact, dt=2e-8, gravity=(0, 0, 0),
                     box=[[-0.01, -0.01, -0.01], [0.01, 0.01, 0.02]])
    sim.run(4e-4)
    assert p.x[0, 2] > r, "sphere still in contact"
    return p.v[0, 2] / v0


def _pair_impact(e, v0, damping="restitution"):
    contact = ContactModel(restitution_pp=e, friction_pp=0.0, damping=damping)
    p = Particles(2)
    r1, r2 = 2.0e-3, 2.4e-3
    p.add([[-r1, 0.0, 0.0], [r2, 0.0, 0.0]], [r1, r2], density=PEPPERCORN.density,
          v=[[v0 / 2, 0.0, 0.0], [-v0 / 2, 0.0, 0.0]])
    sim = Simulation(p, [], contact, dt=2e-8, gravity=(0, 0, 0),
                     box=[[-0.02, -0.02, -0.02], [0.02, 0.02, 0.02]])
    sim.run(4e-4)
    assert p.x[1, 0] - p.x[0, 0] > r1 + r2, "spheres still in contact"
    return (p.v[1, 0] - p.v[0, 0]) / v0


@pytest.mark.parametrize("e", E_VALUES)
def test_restitution_sphere_wall(e):
    for v0 in (0.2, 2.0):  # velocity-independent
        assert _wall_impact(e, v0) == pytest.approx(e, rel=0.02)


@pytest.mark.parametrize("e", E_VALUES)
def test_restitution_sphere_sphere(e):
    assert _pair_impact(e, 1.0) == pytest.approx(e, rel=0.02)


def test_liggghts_damping_coincides_with_the_calibration():
    # Numerical finding (contrary to the usual caveat): LIGGGHTS's 2 sqrt(5/6) beta damping makes
    # the delta^(1/4)-damped Hertz oscillator rebound with exactly the target e.
    for e in (0.1, 0.3, 0.5, 0.9):
        assert damping_alpha("liggghts", e) == pytest.approx(calibrated_alpha(e), rel=1e-7)
    assert _wall_impact(0.3, 1.0, damping="liggghts") == pytest.approx(0.3, rel=0.02)


def test_hertz_two_contacts_within_2_percent():
    ds = single_particle(speed=0.01, travel=0.6e-3, gravity=0.0)
    d = ds.displacement.values
    sel = d >= 0.05e-3
    rel = ds.platen_force.values[sel] / ds.hertz_force.values[sel] - 1
    assert np.max(np.abs(rel)) < 0.02


def test_single_sphere_matches_liggghts_reference():
    ref = np.genfromtxt(DATA / "single_force_displacement.csv", delimiter=",", names=True)
    ds = single_particle(contact=ContactModel(damping="liggghts"))
    d = ds.displacement.values
    f = np.interp(ref["displacement_mm"] * 1e-3, d, ds.platen_force.values)
    sel = ref["displacement_mm"] >= 0.2
    rel = f[sel] / ref["force_N"][sel] - 1
    assert np.max(np.abs(rel)) < 0.005
