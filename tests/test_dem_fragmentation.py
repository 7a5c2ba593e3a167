"""Tests of dem.fragmentation: containment, mass, momentum, energy bookkeeping, sibling overlap."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dem.fragmentation import FragmentationError, FragmentPlacement, place_fragments

PEPPERCORN_DIAMETER = 4.3e-3  # m, the paper's Fig 5/6 particle
DENSITY = 1100.0  # kg/m^3


def _sphere_volume(d):
    return np.pi / 6.0 * np.asarray(d, dtype=float) ** 3


def _set_from_fractions(parent_diameter: float, fractions, fines_fraction: float):
    """Fragment diameters carrying ``fractions`` (normalised) of the non-fines volume."""
    fractions = np.asarray(fractions, dtype=float)
    parent_volume = float(_sphere_volume(parent_diameter))
    if fractions.size == 0:
        return np.zeros(0), parent_volume
    volumes = (1.0 - fines_fraction) * parent_volume * fractions / fractions.sum()
    diameters = np.cbrt(6.0 / np.pi * volumes)
    fines = max(parent_volume - float(_sphere_volume(diameters).sum()), 0.0)
    return diameters, fines


def _power_law_set(k: int, c: float, parent_diameter: float, x_lo: float = 0.1):
    """k diameters at the number quantiles of B(x) = x^c (number pdf ~ x^(c-4) on [x_lo, 1]),
    scaled to carry the whole parent volume (no fines: the hardest case for overlap)."""
    u = (np.arange(k) + 0.5) / k
    e = c - 3.0
    x = (x_lo**e + u * (1.0 - x_lo**e)) ** (1.0 / e)
    return _set_from_fractions(parent_diameter, x**3, 0.0)


def _place(
    seed,
    diameters,
    fines,
    radius=PEPPERCORN_DIAMETER / 2,
    position=(0.0, 0.0, 0.0),
    velocity=(0.0, 0.0, 0.0),
    omega=(0.0, 0.0, 0.0),
    density=DENSITY,
    **kw,
):
    return place_fragments(
        np.random.default_rng(seed),
        np.array(position),
        radius,
        np.array(velocity),
        np.array(omega),
        density,
        diameters,
        fines,
        **kw,
    )


def _pair_overlap_ratio(p: FragmentPlacement) -> float:
    """Reference (NumPy) largest sibling overlap / smaller radius."""
    if p.n_fragments < 2:
        return 0.0
    i, j = np.triu_indices(p.n_fragments, 1)
    dist = np.linalg.norm(p.positions[i] - p.positions[j], axis=1)
    ratio = (p.radii[i] + p.radii[j] - dist) / np.minimum(p.radii[i], p.radii[j])
    return max(float(ratio.max()), 0.0)


vectors = st.tuples(*[st.floats(-5.0, 5.0)] * 3)


@st.composite
def events(draw):
    radius = draw(st.floats(0.3e-3, 5e-3))
    k = draw(st.integers(0, 40))
    fractions = draw(st.lists(st.floats(1e-3, 1.0), min_size=k, max_size=k))
    fines_fraction = draw(st.floats(0.0, 0.5)) if k else 1.0
    diameters, fines = _set_from_fractions(2 * radius, fractions, fines_fraction)
    position = np.array(draw(vectors)) * 4e-3
    velocity = np.array(draw(vectors))
    omega = np.array(draw(vectors)) * 100.0
    density = draw(st.floats(100.0, 5000.0))
    seed = draw(st.integers(0, 2**32 - 1))
    return seed, position, radius, velocity, omega, density, diameters, fines


@given(events())
def test_conservation_and_containment(event):
    seed, position, radius, velocity, omega, density, diameters, fines = event
    p = place_fragments(
        np.random.default_rng(seed), position, radius, velocity, omega, density, diameters, fines
    )
    parent_mass = density * 4.0 / 3.0 * np.pi * radius**3
    # every fragment inside the parent sphere
    reach = np.linalg.norm(p.positions - position, axis=1) + p.radii
    assert np.all(reach <= radius * (1.0 + 1e-12))
    # mass balance, fines included
    assert abs(p.masses.sum() + p.fines_mass - parent_mass) <= 1e-12 * parent_mass
    assert p.fines_mass >= 0.0
    # linear momentum: fragments + fines reservoir equal the parent's
    momentum = p.masses @ p.velocities + p.fines_momentum if p.n_fragments else p.fines_momentum
    scale = parent_mass * (np.linalg.norm(velocity) + np.linalg.norm(omega) * radius)
    # + 1e-300: a scale below the subnormal range rounds the tolerance to 0 while the
    # momentum keeps a subnormal rounding (spin 1.6e-302 rad/s gave 1e-323 kg m/s)
    np.testing.assert_allclose(momentum, parent_mass * velocity, rtol=0,
                               atol=1e-12 * scale + 1e-300)
    np.testing.assert_allclose(p.fines_momentum, p.fines_mass * velocity, rtol=1e-15)
    # mass-weighted centroid at the parent centre
    if p.n_fragments:
        centroid = p.masses @ p.positions / p.masses.sum()
        assert np.linalg.norm(centroid - position) <= 1e-12 * radius
        assert p.centroid_offset <= 1e-12 * radius
        np.testing.assert_array_equal(p.angular_velocities, np.tile(omega, (p.n_fragments, 1)))
    # rigid-body motion with the centroid at c: Delta KE = 1/2 omega . Delta L
    ke_scale = p.kinetic_energy_before + 0.5 * parent_mass * (np.linalg.norm(omega) * radius) ** 2
    assert abs(p.kinetic_energy_change - 0.5 * omega @ p.angular_momentum_change) <= (
        1e-10 * ke_scale + 1e-300
    )
    # the reported overlap is the true one
    assert p.max_sibling_overlap == pytest.approx(_pair_overlap_ratio(p), rel=1e-9, abs=1e-12)


@given(
    events(), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.5, 1.5)
)
def test_no_fragment_penetrates_a_wall_deeper_than_the_parent(event, nx, ny, nz, depth):
    seed, position, radius, velocity, omega, density, diameters, fines = event
    normal = np.array([nx, ny, nz])
    if np.linalg.norm(normal) < 1e-3:
        normal = np.array([0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    wall = normal @ position - depth * radius  # plane n.x = wall; solids live at n.x > wall
    p = place_fragments(
        np.random.default_rng(seed), position, radius, velocity, omega, density, diameters, fines
    )
    parent_penetration = max(radius - (normal @ position - wall), 0.0)
    penetration = np.maximum(p.radii - (p.positions @ normal - wall), 0.0)
    assert np.all(penetration <= parent_penetration + 1e-12 * radius)


def test_resting_parent_and_non_spinning_parent_inject_no_kinetic_energy():
    diameters, fines = _power_law_set(12, 2.71, PEPPERCORN_DIAMETER)
    resting = _place(0, diameters, fines)
    assert resting.kinetic_energy_before == 0.0
    assert resting.kinetic_energy_after == 0.0
    np.testing.assert_array_equal(resting.angular_momentum_change, np.zeros(3))
    moving = _place(0, diameters, fines, velocity=(0.3, -0.1, 0.02))
    assert moving.kinetic_energy_change == pytest.approx(
        0.0, abs=1e-13 * moving.kinetic_energy_before
    )
    np.testing.assert_allclose(moving.velocities, np.tile([0.3, -0.1, 0.02], (12, 1)), rtol=1e-14)


def test_spinning_parent_kinetic_energy_change_matches_inertia_of_the_fragments():
    diameters, fines = _power_law_set(5, 6.38, PEPPERCORN_DIAMETER)
    omega = np.array([0.0, 0.0, 200.0])
    p = _place(3, diameters, fines, omega=omega, position=(0.01, 0.0, 0.0))
    rel = p.positions - np.array([0.01, 0.0, 0.0])
    inertia = 0.4 * np.sum(p.masses * p.radii**2) * np.eye(3) + (
        np.sum(p.masses * np.einsum("ij,ij->i", rel, rel)) * np.eye(3)
        - np.einsum("i,ij,ik->jk", p.masses, rel, rel)
    )
    parent_inertia = (
        0.4 * DENSITY * np.pi / 6 * PEPPERCORN_DIAMETER**3 * (PEPPERCORN_DIAMETER / 2) ** 2
    )
    np.testing.assert_allclose(
        p.angular_momentum_change,
        (inertia - parent_inertia * np.eye(3)) @ omega,
        rtol=1e-10,
        atol=1e-10 * parent_inertia * 200.0,
    )
    assert p.kinetic_energy_change == pytest.approx(
        0.5 * omega @ (inertia - parent_inertia * np.eye(3)) @ omega, rel=1e-10
    )
    assert p.kinetic_energy_change != 0.0


def test_same_seed_same_placement_other_seed_other_placement():
    diameters, fines = _power_law_set(20, 4.54, PEPPERCORN_DIAMETER)
    a, b = _place(7, diameters, fines), _place(7, diameters, fines)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    assert a.max_sibling_overlap == b.max_sibling_overlap
    c = _place(8, diameters, fines)
    assert not np.array_equal(a.positions, c.positions)


@pytest.mark.parametrize(
    ("k", "separation"),
    [(2, 2.0), (3, np.sqrt(3.0)), (4, np.sqrt(8.0 / 3.0))],  # diameter, triangle, tetrahedron
)
@pytest.mark.parametrize("fines_fraction", [0.0, 0.1])
def test_equal_fragments_reach_the_optimal_packing(k, separation, fines_fraction):
    """k equal spheres of radius r in a sphere R: centres on the sphere of radius R - r at the
    vertices of the optimal spherical code, overlap ratio (2r - separation (R - r)) / r."""
    diameters, fines = _set_from_fractions(PEPPERCORN_DIAMETER, np.ones(k), fines_fraction)
    r, big_r = diameters[0] / 2, PEPPERCORN_DIAMETER / 2
    optimum = (2 * r - separation * (big_r - r)) / r
    for seed in range(3):
        p = _place(seed, diameters, fines)
        assert p.max_sibling_overlap >= optimum - 1e-9
        assert p.max_sibling_overlap == pytest.approx(optimum, rel=1e-3)


@pytest.mark.parametrize("k", [3, 4, 5])
def test_peppercorn_near_equal_fragments_overlap_is_reported_and_near_optimal(k):
    """The paper's peppercorns break into 3-5 nearly equal fragments: the remaining overlap is
    within 10 % of the optimum for equal spheres of the same mean volume and below 2 (no
    fragment engulfed by a sibling)."""
    rng = np.random.default_rng(k)
    separation = {3: np.sqrt(3.0), 4: np.sqrt(8.0 / 3.0), 5: np.sqrt(2.0)}[k]
    for _ in range(5):
        diameters, fines = _set_from_fractions(PEPPERCORN_DIAMETER, rng.uniform(0.9, 1.1, k), 0.02)
        p = _place(int(rng.integers(1 << 30)), diameters, fines)
        r, big_r = np.cbrt(np.mean(diameters**3)) / 2, PEPPERCORN_DIAMETER / 2
        equal_optimum = (2 * r - separation * (big_r - r)) / r
        assert p.max_sibling_overlap == pytest.approx(_pair_overlap_ratio(p), rel=1e-9)
        assert p.max_sibling_overlap < 1.1 * equal_optimum
        assert p.max_sibling_overlap < 2.0


def test_relaxation_reduces_overlap_of_the_random_start():
    diameters, fines = _power_law_set(50, 2.71, PEPPERCORN_DIAMETER)
    start = _place(5, diameters, fines, iterations=0)
    relaxed = _place(5, diameters, fines)
    assert relaxed.max_sibling_overlap < start.max_sibling_overlap
    assert start.iterations == 0 and relaxed.iterations > 0


def test_all_fines():
    velocity, omega = np.array([1.0, 0.0, -2.0]), np.array([0.0, 50.0, 0.0])
    radius = 0.4e-3
    volume = 4.0 / 3.0 * np.pi * radius**3
    p = _place(0, np.zeros(0), volume, radius=radius, velocity=velocity, omega=omega)
    mass = DENSITY * volume
    assert p.n_fragments == 0 and p.positions.shape == (0, 3) and p.velocities.shape == (0, 3)
    assert p.fines_mass == pytest.approx(mass, rel=1e-15)
    np.testing.assert_allclose(p.fines_momentum, mass * velocity, rtol=1e-15)
    np.testing.assert_allclose(
        p.angular_momentum_change, -0.4 * mass * radius**2 * omega, rtol=1e-14
    )
    assert p.fines_kinetic_energy == pytest.approx(0.5 * mass * velocity @ velocity, rel=1e-14)


@pytest.mark.parametrize("fines_fraction", [0.0, 0.3])
def test_one_fragment_sits_at_the_centre(fines_fraction):
    diameters, fines = _set_from_fractions(PEPPERCORN_DIAMETER, [1.0], fines_fraction)
    centre, velocity = np.array([0.01, 0.02, 0.03]), np.array([0.1, 0.2, 0.3])
    p = _place(0, diameters, fines, position=centre, velocity=velocity, omega=(1.0, 2.0, 3.0))
    np.testing.assert_array_equal(p.positions, centre[None, :])
    np.testing.assert_allclose(p.velocities, velocity[None, :], rtol=1e-15)
    assert p.max_sibling_overlap == 0.0 and p.centroid_offset == 0.0


def test_results_are_read_only():
    diameters, fines = _power_law_set(4, 6.38, PEPPERCORN_DIAMETER)
    p = _place(0, diameters, fines)
    with pytest.raises(ValueError):
        p.positions[0, 0] = 1.0
    with pytest.raises(AttributeError):
        p.fines_mass = 0.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"diameters": [4.4e-3]}, "larger than its parent"),
        ({"diameters": [2e-3, -1e-3]}, "positive"),
        ({"diameters": [[1e-3]]}, "1-D"),
        ({"fines": -1e-12}, "fines_volume"),
        ({"fines": 0.0, "diameters": [2e-3, 2e-3]}, "volume"),
        ({"radius": 0.0}, "parent_radius"),
        ({"density": np.nan}, "density"),
        ({"position": (0.0, 0.0)}, "parent_position"),
        ({"omega": (0.0, np.inf, 0.0)}, "parent_angular_velocity"),
        ({"iterations": -1}, "iterations"),
    ],
)
def test_invalid_input_is_rejected(change, match):
    args = {
        "diameters": [3e-3],
        "radius": 2.15e-3,
        "density": DENSITY,
        "position": (0, 0, 0),
        "omega": (0, 0, 0),
        "iterations": 10,
    }
    args.update(change)
    d = np.asarray(args["diameters"], dtype=float)
    fines = change.get("fines", 4 / 3 * np.pi * 2.15e-3**3 - float(_sphere_volume(d).sum()))
    with pytest.raises(FragmentationError, match=match) as info:
        place_fragments(
            np.random.default_rng(0),
            np.asarray(args["position"], dtype=float),
            args["radius"],
            np.zeros(3),
            np.asarray(args["omega"], dtype=float),
            args["density"],
            d,
            fines,
            iterations=args["iterations"],
        )
    assert isinstance(info.value, ValueError)
