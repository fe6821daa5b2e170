"""Repulsive core: closed-form pair law, forces = -grad E, virial = -dE/d(strain), cell list =
brute force, and the gap under load from the closed form h(f)."""
import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel import core

SIGMA = 200e-9
P = core.CoreParams(sigma=SIGMA, force_scale=1e-8, skin=0.05, exponent=12)


def _cluster(seed=1, n=40, box=None):
    """Particles on a loose lattice with a few pairs pushed inside the skin."""
    rng = np.random.default_rng(seed)
    box = np.array([16, 14, 18]) * SIGMA if box is None else box
    g = np.stack(np.meshgrid(np.arange(4), np.arange(3), np.arange(4), indexing="ij"), -1)
    pos = (g.reshape(-1, 3)[:n] + 0.5) * (box / np.array([4, 3, 4]))
    # place partners at r in (sigma, sigma (1 + skin)) next to every 4th particle
    extra = []
    for i in range(0, len(pos), 4):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        extra.append(pos[i] + d * SIGMA * (1 + P.skin * rng.uniform(0.3, 0.9)))
    return np.mod(np.vstack([pos, extra]), box), box


def _brute(pos, box):
    e, f, w = 0.0, np.zeros_like(pos), np.zeros((3, 3))
    for i in range(len(pos)):
        for j in range(i + 1, len(pos)):
            d = pos[i] - pos[j]
            d -= box * np.round(d / box)
            r = np.linalg.norm(d)
            if r < P.r_cut:
                e += float(core.pair_energy(r, params=P))
                fij = float(core.pair_force(r, params=P)) * d / r
                f[i] += fij
                f[j] -= fij
                w += np.outer(d, fij)
    return e, f, w


def test_pair_law_continuous_at_skin_and_diverges_at_contact():
    r_skin = SIGMA * (1 + P.skin)
    assert core.pair_energy(r_skin * (1 + 1e-12), params=P) == 0.0
    assert_allclose(core.pair_energy(r_skin * (1 - 1e-9), params=P), 0.0, atol=1e-30)
    assert_allclose(core.pair_force(r_skin * (1 - 1e-9), params=P), 0.0, atol=1e-6 * P.force_scale)
    assert np.isinf(core.pair_energy(SIGMA, params=P))
    # f = -dU/dr by central differences
    r = SIGMA * (1 + 0.6 * P.skin)
    h = 1e-6 * SIGMA * P.skin
    fd = -(core.pair_energy(r + h, params=P) - core.pair_energy(r - h, params=P)) / (2 * h)
    assert_allclose(core.pair_force(r, params=P), fd, rtol=1e-6)
    kd = -(core.pair_force(r + h, params=P) - core.pair_force(r - h, params=P)) / (2 * h)
    assert_allclose(core.contact_stiffness(r, params=P), kd, rtol=1e-6)


def test_gap_at_force_inverts_the_force_law():
    for f in (0.1, 1.0, 10.0, 1e4):
        hgap = core.gap_at_force(f * P.force_scale, params=P)
        assert_allclose(core.pair_force(SIGMA + hgap, params=P), f * P.force_scale, rtol=1e-10)


def test_cell_list_equals_brute_force():
    pos, box = _cluster()
    efv, info = core.repulsion_with_info(pos, box, params=P)
    e, f, w = _brute(pos, box)
    assert info.n_contacts > 5 and info.n_overlaps == 0
    assert_allclose(efv.energy, e, rtol=1e-12)
    assert_allclose(efv.forces, f, rtol=1e-10, atol=1e-12 * np.abs(f).max())
    assert_allclose(efv.virial, w, rtol=1e-10, atol=1e-12 * np.abs(w).max())


def test_forces_are_minus_gradient():
    pos, box = _cluster(seed=2)
    efv = core.repulsion(pos, box, params=P)
    h = 1e-5 * SIGMA * P.skin
    for i, a in [(0, 0), (0, 2), (4, 1), (len(pos) - 1, 2)]:
        p1, p2 = pos.copy(), pos.copy()
        p1[i, a] += h
        p2[i, a] -= h
        fd = -(core.repulsion(p1, box, params=P).energy
               - core.repulsion(p2, box, params=P).energy) / (2 * h)
        assert_allclose(efv.forces[i, a], fd, rtol=1e-5, atol=1e-9 * P.force_scale)


def test_virial_is_minus_strain_derivative():
    pos, box = _cluster(seed=3)
    efv = core.repulsion(pos, box, params=P)
    h = 1e-7
    for a in range(3):
        s = np.ones(3)
        s[a] += h
        ep = core.repulsion(pos * s, box * s, params=P).energy
        s[a] -= 2 * h
        em = core.repulsion(pos * s, box * s, params=P).energy
        assert_allclose(efv.virial[a, a], -(ep - em) / (2 * h), rtol=1e-5)


def test_no_pair_in_range_gives_zero_and_overlap_is_flagged():
    box = np.full(3, 10 * SIGMA)
    pos = np.array([[1, 1, 1], [5, 5, 5], [1, 5, 8]]) * SIGMA
    efv, info = core.repulsion_with_info(pos, box, params=P)
    assert efv.energy == 0.0 and info.n_contacts == 0 and np.isinf(info.min_distance)
    assert not efv.forces.any()
    pos2 = np.vstack([pos, pos[0] + [0.9 * SIGMA, 0, 0]])
    efv, info = core.repulsion_with_info(pos2, box, params=P)
    assert info.n_overlaps == 1 and np.isinf(efv.energy)


def test_small_box_with_two_cells_per_axis():
    # fewer than 3 cells along an axis: each neighbour cell must be visited once
    box = np.array([2.2, 2.3, 2.5]) * SIGMA * (1 + P.skin)
    rng = np.random.default_rng(5)
    pos = np.array([[0.1, 0.1, 0.1], [0.1, 0.1, 0.1]]) * SIGMA
    d = rng.normal(size=3)
    pos[1] = pos[0] + d / np.linalg.norm(d) * SIGMA * (1 + 0.5 * P.skin)
    pos = np.mod(pos, box)
    efv, info = core.repulsion_with_info(pos, box, params=P)
    e, f, w = _brute(pos, box)
    assert info.n_contacts == 1
    assert_allclose(efv.energy, e, rtol=1e-12)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="positions must have shape"):
        core.repulsion(np.zeros((3, 2)), np.ones(3), params=P)
    with pytest.raises(ValueError, match="below half the shortest box side"):
        core.repulsion(np.zeros((2, 3)), np.full(3, SIGMA), params=P)
