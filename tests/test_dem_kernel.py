"""The compiled kernels against a slow NumPy reference of the same contact law, on random
configurations; the neighbour list against brute force."""

import platform

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dem import contact_block as CB
from dem import kernel as K
from dem._jit import JIT_OPTIONS, max_threads, njit, set_threads
from dem.contact import ContactModel, _contact_force, _pair_constants, _too_deep
from dem.forces import _incidence, _near_walls, _range_bounds, _scratch
from dem.grid import _build_pairs
from dem.parallel import _build_pairs_threads, _compute_forces_threads
from dem.particles import Particles
from dem.simulation import Simulation
from dem.walls import Cylinder, floor

DT = 1e-6


def _random_config(seed):
    rng = np.random.default_rng(seed)
    n_side = 4
    r0 = 1e-3
    grid = np.stack(np.meshgrid(*[np.arange(n_side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (grid - (n_side - 1) / 2) * 1.96 * r0
    x[:, 2] += n_side * r0 - 0.1 * r0
    x += rng.normal(0, 0.02 * r0, x.shape)
    r = rng.uniform(0.97, 1.03, len(x)) * r0
    p = Particles(len(x))
    p.add(x, r, density=1200.0, v=rng.normal(0, 0.05, x.shape), omega=rng.normal(0, 30, x.shape))
    walls = [floor(0.0, "base"), Cylinder(5.13 * r0, name="cyl")]
    contact = ContactModel(restitution_pp=rng.uniform(0.2, 0.9),
                           restitution_pw=rng.uniform(0.2, 0.9))
    sim = Simulation(p, walls, contact, dt=DT, gravity=(0, 0, -9.81), overlap_fraction=1.0)
    sim._call_kernel(0)  # build pairs, forces
    npairs = int(sim.iparams[K.I_NPAIRS])
    sim.pair_h[:npairs] = rng.normal(0, 2e-7, (npairs, 3)) * (rng.random((npairs, 1)) < 0.7)
    sim.wall_history()[:, : p.n] = rng.normal(0, 2e-7, (2, p.n, 3))
    return sim


def _tangential(h, vt, en, sd, q, kt_c, ct_c, limit):
    s = h + vt * DT
    s -= np.sum(s * en, axis=1, keepdims=True) * en
    kt = (kt_c * sd)[:, None]
    ft = -kt * s
    mag = np.linalg.norm(ft, axis=1)
    slide = mag > limit
    ratio = np.where(slide, limit / np.where(mag > 0, mag, 1.0), 1.0)[:, None]
    ft_slide = ft * ratio
    ft_stick = ft - (ct_c * q)[:, None] * vt
    ft_out = np.where(slide[:, None], ft_slide, ft_stick)
    s_out = np.where(slide[:, None], -ft_slide / kt, s)
    return ft_out, s_out


def _reference(sim):
    """Forces, torques, wall forces and new histories by the contact law, in NumPy."""
    p = sim.particles
    n = p.n
    x, v, w, r, m = p.x[:n], p.v[:n], p.omega[:n], p.radius[:n], p.mass[:n]
    c = sim.consts
    f = m[:, None] * sim.fparams[K.F_GX:K.F_GZ + 1][None, :]
    tq = np.zeros((n, 3))
    npairs = int(sim.iparams[K.I_NPAIRS])
    pi, pj = sim.pair_i[:npairs], sim.pair_j[:npairs]
    h_new = sim.pair_h[:npairs].copy()
    dx = x[pi] - x[pj]
    d = np.linalg.norm(dx, axis=1)
    delta = r[pi] + r[pj] - d
    on = delta > 0
    h_new[~on] = 0.0
    i, j, dx, d, delta = pi[on], pj[on], dx[on], d[on], delta[on]
    en = dx / d[:, None]
    rs = r[i] * r[j] / (r[i] + r[j])
    ms = m[i] * m[j] / (m[i] + m[j])
    kn_c = 4 / 3 * c[0, 0] * np.sqrt(rs)
    kt_c = 8 * c[0, 1] * np.sqrt(rs)
    sd, q = np.sqrt(delta), delta**0.25
    vr = v[i] - v[j]
    vn = np.sum(vr * en, axis=1)
    fn = kn_c * delta**1.5 - c[0, 2] * np.sqrt(kn_c * ms) * q * vn
    vt = vr - vn[:, None] * en - np.cross(r[i][:, None] * w[i] + r[j][:, None] * w[j], en)
    ft, s = _tangential(sim.pair_h[:npairs][on], vt, en, sd, q, kt_c,
                        c[0, 3] * np.sqrt(kt_c * ms), c[0, 4] * np.abs(fn))
    h_new[on] = s
    fij = fn[:, None] * en + ft
    np.add.at(f, i, fij)
    np.add.at(f, j, -fij)
    tor = np.cross(en, ft)
    np.add.at(tq, i, -r[i][:, None] * tor)
    np.add.at(tq, j, -r[j][:, None] * tor)
    # walls: base plane z = 0 (normal +z) and cylinder
    wall_force = np.zeros((2, 3))
    wh = sim.wall_history()[:, :n].copy()  # (wall, particle, 3)
    rc = sim.walls[1].radius
    rho = np.hypot(x[:, 0], x[:, 1])
    geo = [(r - x[:, 2], np.tile([0.0, 0.0, 1.0], (n, 1))),
           (rho + r - rc, -np.column_stack([x[:, 0] / rho, x[:, 1] / rho, np.zeros(n)]))]
    for k, (dl, e) in enumerate(geo):
        onw = dl > 0
        wh[k, ~onw] = 0.0
        ii = np.nonzero(onw)[0]
        e, dl = e[ii], dl[ii]
        kn = 4 / 3 * c[1, 0] * np.sqrt(r[ii])
        kt = 8 * c[1, 1] * np.sqrt(r[ii])
        vn = np.sum(v[ii] * e, axis=1)
        fn = kn * dl**1.5 - c[1, 2] * np.sqrt(kn * m[ii]) * dl**0.25 * vn
        vt = v[ii] - vn[:, None] * e - np.cross(r[ii][:, None] * w[ii], e)
        ft, s = _tangential(wh[k, ii], vt, e, np.sqrt(dl), dl**0.25, kt,
                            c[1, 3] * np.sqrt(kt * m[ii]), c[1, 4] * np.abs(fn))
        wh[k, ii] = s
        fw = fn[:, None] * e + ft
        f[ii] += fw
        tq[ii] -= r[ii][:, None] * np.cross(e, ft)
        wall_force[k] = -fw.sum(axis=0)
    return f, tq, wall_force, h_new, wh


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), threads=st.sampled_from([1, 2]))
def test_forces_match_numpy_reference(seed, threads):
    """One thread (scatter over the pair list) and threads (pair buffer, then per-particle
    sums, :mod:`dem.parallel`) against the NumPy reference."""
    sim = _random_config(seed)
    f_ref, tq_ref, wf_ref, h_ref, wh_ref = _reference(sim)
    p = sim.particles
    n = p.n
    npairs = int(sim.iparams[K.I_NPAIRS])
    pi, pj = sim.pair_i[:npairs], sim.pair_j[:npairs]
    assert np.sum(np.linalg.norm(p.x[pi] - p.x[pj], axis=1)
                  < p.radius[pi] + p.radius[pj]) > n  # a well-connected configuration
    scratch = _scratch(n, sim.pair_i.shape[0], len(sim.walls), False, threads)
    _near_walls(n, p.x, p.radius, sim.wall_kind, sim.wall_geom, K.WALL_MARGIN * sim.skin,
                sim.wall_h, scratch[7], scratch[8])
    args = (n, p.x, p.v, p.omega, p.f, p.torque, p.radius, p.mass, p.family, p.sibling_flag,
            p.max_normal_force, p.sum_normal_force, p.n_normal, sim.pw_c, sim.pair_i,
            sim.pair_j, sim.pair_h, sim.pair_start, npairs, sim.wall_kind,
            sim.wall_geom, sim.wall_vel, sim.wall_h, sim.wall_force, sim.consts, sim.fparams,
            sim.iparams, DT, sim.err, scratch)
    if threads == 1:
        st_ = K._compute_forces(*args)
    else:
        _incidence(n, scratch[12], sim.pair_j, sim.pair_start, scratch[3], scratch[4],
                   scratch[9])
        set_threads(min(threads, max_threads()))
        st_ = _compute_forces_threads(*args, np.zeros((threads, 5), dtype=np.int64), False,
                                      p.inv_mass, p.inv_inertia, 0.0, p.strength, p.damage,
                                      np.zeros((threads, 2)),
                                      np.zeros((threads, 3), dtype=np.int64), p.x_ref,
                                      False, threads)
    assert st_ == 0
    scale = np.abs(f_ref).max()
    np.testing.assert_allclose(p.f[:n], f_ref, rtol=1e-9, atol=1e-12 * scale)
    np.testing.assert_allclose(p.torque[:n], tq_ref, rtol=1e-9,
                               atol=1e-12 * np.abs(tq_ref).max())
    np.testing.assert_allclose(sim.wall_force, wf_ref, rtol=1e-9, atol=1e-12 * scale)
    np.testing.assert_allclose(sim.pair_h[:npairs], h_ref, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(sim.wall_history()[:, :n], wh_ref, rtol=1e-9, atol=1e-18)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), skin=st.floats(1e-5, 2e-3))
def test_pair_list_equals_brute_force(seed, skin):
    rng = np.random.default_rng(seed)
    n = 150
    r = rng.uniform(0.5e-3, 2.5e-3, n)  # 1 mm fragments beside 5 mm parents
    x = rng.uniform(-0.01, 0.01, (n, 3))
    p = Particles(n)
    p.add(x, r, density=1200.0)
    sim = Simulation(p, [], ContactModel(), dt=1e-7, skin=skin, overlap_fraction=1.0)
    sim.iparams[K.I_BREAK_MODE] = 0
    sim._call_kernel(0)
    npairs = int(sim.iparams[K.I_NPAIRS])
    got = set(zip(sim.pair_i[:npairs].tolist(), sim.pair_j[:npairs].tolist(), strict=True))
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    cut = r[:, None] + r[None] + skin
    want = {(i, j) for i in range(n) for j in range(i + 1, n) if d[i, j] < cut[i, j]}
    assert got == want
    # CSR grouping by the first particle
    starts = sim.pair_start[: n + 1]
    for i in range(n):
        assert np.all(sim.pair_i[starts[i]:starts[i + 1]] == i)



@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_chunks=st.integers(1, 5))
def test_threaded_build_gives_the_one_thread_list(seed, n_chunks):
    """The pair list built in ranges (counts, then each range writes from its first pair)
    equals the one-thread build: pairs, offsets and the histories carried over from a
    previous list, which the particles have since moved away from."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 120))
    r = rng.uniform(0.5e-3, 2.5e-3, n)
    x = rng.uniform(-0.01, 0.01, (n, 3))
    p = Particles(n)
    p.add(x, r, density=1200.0)
    sim = Simulation(p, [], ContactModel(), dt=1e-7, skin=1e-3, overlap_fraction=1.0)
    sim.iparams[K.I_BREAK_MODE] = 0
    sim._call_kernel(0)
    n_old = int(sim.iparams[K.I_NPAIRS])
    sim.pair_h[:n_old] = rng.normal(size=(n_old, 3))  # histories to carry over
    x_new = p.x[:n] + rng.normal(scale=1e-3, size=(n, 3))
    built = []
    for chunks in (None, n_chunks):
        arrays = [a.copy() for a in (sim.pair_i, sim.pair_j, sim.pair_h, sim.pair_start)]
        x_ref = np.zeros((n, 3))
        args = (n, x_new, p.radius, x_ref, sim.box, float(sim.fparams[K.F_CELL]),
                float(sim.fparams[K.F_SKIN]), *arrays, n_old, n, sim.err.copy())
        if chunks is None:
            count = _build_pairs(*args)
        else:
            set_threads(min(2, max_threads()))
            count = _build_pairs_threads(*args, chunks)
        assert count >= 0
        np.testing.assert_array_equal(x_ref, x_new)
        built.append((count, arrays[0][:count], arrays[1][:count], arrays[2][:count],
                      arrays[3][: n + 1]))
    assert built[0][0] == built[1][0]
    for a, b in zip(built[0][1:], built[1][1:], strict=True):
        np.testing.assert_array_equal(a, b)
    old = {(int(i), int(j)): h for i, j, h in
           zip(sim.pair_i[:n_old], sim.pair_j[:n_old], sim.pair_h[:n_old], strict=True)}
    want = [old.get((int(i), int(j)), np.zeros(3)) for i, j in zip(*built[0][1:3], strict=True)]
    np.testing.assert_array_equal(built[0][3], np.array(want).reshape(-1, 3))

@njit
def _one_at_a_time(c, blk, hist_dt, pp_consts, dt, overlap_frac, out):
    """The contact law on the block's columns, one scalar call per contact."""
    for a in range(c):
        au = np.uint64(a)
        d0, d1, d2 = blk[CB._D0 + au], blk[CB._D1 + au], blk[CB._D2 + au]
        d = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        inv = 1.0 / d
        e0, e1, e2 = d0 * inv, d1 * inv, d2 * inv
        delta = blk[CB._RSUM + au] - d
        ri, rj = blk[CB._RI + au], blk[CB._RJ + au]
        kn_c, cn_c, kt_c, ct_c, r_star, m_star = _pair_constants(
            ri, rj, blk[CB._MI + au], blk[CB._MJ + au], pp_consts[0], pp_consts[1],
            pp_consts[2], pp_consts[3])
        res = _contact_force(delta, e0, e1, e2, blk[CB._V0 + au], blk[CB._V1 + au],
                             blk[CB._V2 + au], blk[CB._W0 + au], blk[CB._W1 + au],
                             blk[CB._W2 + au], kn_c, cn_c, kt_c, ct_c, pp_consts[4],
                             blk[CB._H0 + au], blk[CB._H1 + au], blk[CB._H2 + au], hist_dt)
        out[CB._FN + au], out[CB._F0 + au], out[CB._F1 + au], out[CB._F2 + au] = res[:4]
        out[CB._S0 + au], out[CB._S1 + au], out[CB._S2 + au] = res[4:]
        out[CB._E0 + au], out[CB._E1 + au], out[CB._E2 + au] = e0, e1, e2
        out[CB._DEEP + au] = 1.0 if _too_deep(delta, ri, rj, kn_c, m_star, dt,
                                              overlap_frac) else 0.0
        out[CB._RSTAR + au] = r_star


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), c=st.integers(1, CB.BLOCK),
       mu=st.sampled_from([0.0, 0.3, 0.5]))
def test_block_contacts_give_the_bits_of_one_contact_at_a_time(seed, c, mu):
    """The SIMD block (dem.contact_block) against the scalar law per contact: every output bit
    equal, over sizes, overlaps, velocities and histories that slide, stick and separate."""
    rng = np.random.default_rng(seed)
    blk = np.zeros(CB.N_BLOCK_ROWS * CB.ROW)

    def put(row, values):
        blk[int(row): int(row) + c] = values

    radii = rng.uniform(0.5e-3, 3e-3, (2, c))
    put(CB._RI, radii[0])
    put(CB._RJ, radii[1])
    put(CB._MI, 2e3 * 4.0 / 3.0 * np.pi * radii[0] ** 3)
    put(CB._MJ, 2e3 * 4.0 / 3.0 * np.pi * radii[1] ** 3)
    normal = rng.normal(size=(3, c))
    normal /= np.linalg.norm(normal, axis=0)
    rsum = radii.sum(axis=0)
    for row, comp in zip((CB._D0, CB._D1, CB._D2), normal * rsum * (1.0 - rng.uniform(
            -0.01, 0.05, c)), strict=True):
        put(row, comp)
    put(CB._RSUM, rsum)
    for row in (CB._V0, CB._V1, CB._V2, CB._W0, CB._W1, CB._W2):
        put(row, rng.normal(0.0, 10.0 ** rng.uniform(-4, 0), c))
    for row in (CB._H0, CB._H1, CB._H2):
        put(row, rng.normal(0.0, 10.0 ** rng.uniform(-9, -5), c) * (rng.random(c) < 0.8))
    pp_consts = np.array([5e9, 2e9, 0.5, 0.4, mu, 0.0, 0.0, 0.0])
    expected = blk.copy()
    _one_at_a_time(c, blk, 2e-6, pp_consts, 2e-6, 0.05, expected)
    CB._block_contacts(c, blk, 2e-6, pp_consts, 2e-6, 0.05)
    # apart pairs (delta < 0, never in a kernel's block) give NaN: where its sign bit is set
    # depends on which operand LLVM puts first, so NaNs compare as NaN, all else bit for bit
    nan = np.isnan(expected)
    assert np.array_equal(np.isnan(blk), nan)
    assert np.array_equal(blk[~nan].view(np.uint64), expected[~nan].view(np.uint64))


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"),
                    reason="packed square roots are named so on x86-64 only")
def test_block_contacts_are_vectorised():
    """The block law compiles to packed square roots (SSE2 at least): if a change stops LLVM
    from vectorising it, the pair loop loses a third of its speed without failing a test."""
    fresh = numba.njit(**{**JIT_OPTIONS, "cache": False})(CB._block_contacts.py_func)
    # cached code cannot be inspected: compile the source again
    fresh(1, np.zeros(CB.N_BLOCK_ROWS * CB.ROW), 1e-6, np.zeros(8), 1e-6, 0.05)
    assert "sqrtpd" in fresh.inspect_asm(fresh.signatures[0])


def _random_pairs(rng, n, density):
    """Random pairs (i, j > i) of n particles, grouped by i in increasing order."""
    return [(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < density]


def _pair_arrays(pairs, n):
    """The kernel's half pair list of ``pairs`` (grouped by i): pair_j, pair_start."""
    pi = np.array([a for a, _ in pairs], dtype=np.int64)
    pj = np.array([b for _, b in pairs], dtype=np.int64)
    start = np.zeros(n + 1, dtype=np.int64)
    start[1:] = np.cumsum(np.bincount(pi, minlength=n)) if pairs else 0
    return pj, start


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 60), n_ranges=st.integers(1, 4),
       density=st.floats(0.0, 0.5))
def test_incidence_lists_exactly_the_crossing_pairs(seed, n, n_ranges, density):
    """_incidence against a brute-force reading of a random pair list (grouped by i, j > i):
    each particle's list holds its pairs (i, p) with i in an earlier range, in pair order,
    and each range lists, in order, its particles with a pair into a later range."""
    rng = np.random.default_rng(seed)
    pairs = _random_pairs(rng, n, density)
    pj, start = _pair_arrays(pairs, n)
    rev_start = np.full(n + 1, -7, dtype=np.int64)
    rev_k = np.full(max(len(pairs), 1), -7, dtype=np.int64)
    cross = np.full(n, -7, dtype=np.int64)
    bounds = np.full(n_ranges + 1, -7, dtype=np.int64)
    _incidence(n, bounds, pj, start, rev_start, rev_k, cross)
    assert bounds[0] == 0 and bounds[-1] == n and np.all(np.diff(bounds) >= 0)

    def range_of(p):
        return next(c for c in range(n_ranges) if bounds[c] <= p < bounds[c + 1])

    for p in range(n):
        expect = [k for k, (a, b) in enumerate(pairs) if b == p and range_of(a) < range_of(p)]
        assert list(rev_k[rev_start[p]:rev_start[p + 1]]) == expect
    for c in range(n_ranges):
        p0, p1 = bounds[c], bounds[c + 1]
        expect = [i for i in range(p0, p1) if any(a == i and b >= p1 for a, b in pairs)]
        listed = []
        for q in range(p0, p1):
            if cross[q] < 0:
                break
            listed.append(int(cross[q]))
        assert listed == expect


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 120), n_ranges=st.integers(1, 6),
       density=st.floats(0.0, 0.3), gaps=st.integers(0, 4))
def test_range_cuts_fall_where_fewest_pairs_cross(seed, n, n_ranges, density, gaps):
    """_range_bounds against a brute-force count of the pairs that cross each cut (i < p <= j):
    every cut is within a quarter range of the even one, no position in that window is crossed
    by fewer pairs, and of the least crossed it is the nearest (the earlier on a tie). The
    random list gets ``gaps`` positions no pair crosses, as tiles or separate heaps have."""
    rng = np.random.default_rng(seed)
    walls = np.sort(rng.integers(1, max(n, 2), gaps))
    pairs = [(a, b) for a, b in _random_pairs(rng, n, density)
             if not np.any((a < walls) & (walls <= b))]
    pj, start = _pair_arrays(pairs, n)
    bounds = np.full(n_ranges + 1, -7, dtype=np.int64)
    _range_bounds(n, pj, start, bounds, np.full(n + 1, -7, dtype=np.int64))
    crossing = [sum(a < p <= b for a, b in pairs) for p in range(n + 1)]
    reach = n // (4 * n_ranges)
    assert bounds[0] == 0 and bounds[-1] == n
    for c in range(1, n_ranges):
        q = n * c // n_ranges
        window = range(q - reach, q + reach + 1)
        least = min(crossing[p] for p in window)
        nearest = min((abs(p - q), p) for p in window if crossing[p] == least)[1]
        assert bounds[c] == nearest
    if reach:
        assert np.all(np.diff(bounds) > 0)
