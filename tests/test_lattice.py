"""Tests of kernel.lattice: lattice constants, volume fraction, distortion, disorder, validation."""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel import lattice

SIGMA = 200e-9
ETA = 0.0083


def test_paper_lattice_constants():
    # Paper Section 5 prints SC 4 sigma, BCC 5 sigma, FCC 6.3 sigma at eta = 0.0083. Our
    # r_p = (gamma V_p / eta)^(1/3) gives 3.981, 5.016, 6.319: the printed values to their
    # printed precision (one significant digit for 4 and 5, two for 6.3).
    r = {k: lattice.lattice_constant(k, eta=ETA, sigma=SIGMA) / SIGMA for k in ("sc", "bcc", "fcc")}
    assert round(r["sc"]) == 4
    assert round(r["bcc"]) == 5
    assert round(r["fcc"], 1) == 6.3
    # Independent: r_p^3 eta = gamma pi sigma^3 / 6.
    for k, g in (("sc", 1), ("bcc", 2), ("fcc", 4)):
        assert_allclose((r[k] * SIGMA) ** 3 * ETA, g * math.pi * SIGMA ** 3 / 6, rtol=1e-13)


@pytest.mark.parametrize("kind,gamma", [("sc", 1), ("bcc", 2), ("fcc", 4)])
@pytest.mark.parametrize("n_cells", [2, 3])
@pytest.mark.parametrize("ell", [1.0, 0.6, 2.1])
def test_lattice_counts_volume_fraction_and_distortion(kind, gamma, n_cells, ell):
    s = lattice.make_structure(kind, eta=ETA, sigma=SIGMA, n_cells=n_cells, ell=ell)
    assert s.n == gamma * n_cells ** 3
    v_p = math.pi * SIGMA ** 3 / 6
    assert_allclose(s.n * v_p / np.prod(s.box), ETA, rtol=1e-12)
    # c/a = ell at constant volume a^2 c = r_p^3.
    r_p = lattice.lattice_constant(kind, eta=ETA, sigma=SIGMA)
    a, c = s.box[0] / n_cells, s.box[2] / n_cells
    assert_allclose(s.box[0], s.box[1], rtol=0)
    assert_allclose(c / a, ell, rtol=1e-12)
    assert_allclose(a * a * c, r_p ** 3, rtol=1e-12)
    # Positions wrapped into [0, L); undisplaced structure: positions are the sites.
    assert np.all(s.positions >= 0) and np.all(s.positions < s.box)
    assert_allclose(s.positions, s.sites, rtol=0, atol=0)
    # No two particles coincide (every site distinct).
    assert len(np.unique(np.round(s.positions / SIGMA, 6), axis=0)) == s.n


@pytest.mark.parametrize("kind,factor", [("sc", 1.0), ("bcc", math.sqrt(3) / 2),
                                         ("fcc", 1 / math.sqrt(2))])
def test_min_distance_is_nearest_neighbour_distance(kind, factor):
    s = lattice.make_structure(kind, eta=ETA, sigma=SIGMA, n_cells=3)
    r_p = lattice.lattice_constant(kind, eta=ETA, sigma=SIGMA)
    assert_allclose(lattice.min_distance(s.positions, s.box), factor * r_p, rtol=1e-12)
    assert_allclose(lattice.nearest_neighbour_distance(kind, eta=ETA, sigma=SIGMA), factor * r_p,
                    rtol=1e-14)


def test_min_distance_minimum_image():
    # Two particles 0.1 apart across the periodic boundary of a unit box.
    pos = np.array([[0.05, 0.5, 0.5], [0.95, 0.5, 0.5], [0.5, 0.1, 0.7]])
    assert_allclose(lattice.min_distance(pos, np.ones(3)), 0.1, rtol=1e-12)


def test_random_nearest_neighbour_distance_formula():
    # Paper Section 4 (ref. 81): r_p = 0.554 (V_p / eta)^(1/3); 0.554 = Gamma(4/3) (3/4pi)^(1/3)
    # is the mean nearest-neighbour distance of a Poisson distribution.
    assert_allclose(math.gamma(4 / 3) * (3 / (4 * math.pi)) ** (1 / 3), 0.554, atol=5e-4)
    v_p = math.pi * SIGMA ** 3 / 6
    assert_allclose(lattice.nearest_neighbour_distance("random", eta=ETA, sigma=SIGMA),
                    0.554 * (v_p / ETA) ** (1 / 3), rtol=1e-14)


def test_random_structure():
    s = lattice.make_structure("random", eta=0.05, sigma=SIGMA, n_particles=300, seed=4)
    assert s.n == 300 and s.n_cells is None
    v_p = math.pi * SIGMA ** 3 / 6
    assert_allclose(s.n * v_p / np.prod(s.box), 0.05, rtol=1e-12)
    assert_allclose(s.box, s.box[0], rtol=1e-15)
    assert lattice.min_distance(s.positions, s.box) >= SIGMA
    again = lattice.make_structure("random", eta=0.05, sigma=SIGMA, n_particles=300, seed=4)
    assert np.array_equal(s.positions, again.positions)
    other = lattice.make_structure("random", eta=0.05, sigma=SIGMA, n_particles=300, seed=5)
    assert not np.allclose(s.positions, other.positions)
    # Uniform: mean coordinate near L/2 (standard error L / sqrt(12 N) ~ 0.017 L).
    assert_allclose(s.positions.mean(axis=0) / s.box, 0.5, atol=0.07)


def test_random_dense_but_allowed():
    s = lattice.make_structure("random", eta=0.25, sigma=SIGMA, n_particles=200, seed=1)
    assert lattice.min_distance(s.positions, s.box) >= SIGMA * (1 - 1e-12)


def test_random_distorted():
    s = lattice.make_structure("random", eta=0.01, sigma=SIGMA, n_particles=100, seed=2, ell=1.5)
    assert_allclose(s.box[2] / s.box[0], 1.5, rtol=1e-12)
    assert_allclose(s.undistorted_box, s.undistorted_box[0], rtol=1e-12)


@pytest.mark.parametrize("kind", ["sc", "bcc", "fcc", "random"])
def test_delta_displacements(kind):
    delta = 0.7
    kw = {"n_particles": 64} if kind == "random" else {"n_cells": 3}
    s = lattice.make_structure(kind, eta=0.02, sigma=SIGMA, delta=delta, seed=11, **kw)
    d = s.positions - s.sites
    d -= s.box * np.round(d / s.box)
    # Every displacement is exactly delta * sigma (eqn 54 then gives delta exactly).
    assert_allclose(np.linalg.norm(d, axis=1), delta * SIGMA, rtol=1e-9)
    assert_allclose(np.mean(np.linalg.norm(d, axis=1)) / SIGMA, delta, rtol=1e-9)
    assert lattice.min_distance(s.positions, s.box) >= SIGMA
    # Directions are not all alike (a random direction per site).
    u = d / np.linalg.norm(d, axis=1)[:, None]
    assert np.linalg.norm(u.mean(axis=0)) < 0.5
    same = lattice.make_structure(kind, eta=0.02, sigma=SIGMA, delta=delta, seed=11, **kw)
    assert np.array_equal(s.positions, same.positions)
    other = lattice.make_structure(kind, eta=0.02, sigma=SIGMA, delta=delta, seed=12, **kw)
    assert not np.allclose(s.positions, other.positions)


def test_delta_large_at_dense_lattice_redraws_without_overlap():
    # FCC near contact (nearest neighbours 1.2 sigma): two neighbours moving 0.15 sigma towards
    # each other would overlap, so some draws must be rejected; the result must not overlap.
    eta = lattice.CLOSE_PACKING["fcc"] / 1.2 ** 3
    s = lattice.make_structure("fcc", eta=eta, sigma=SIGMA, n_cells=2, delta=0.15, seed=3)
    assert lattice.min_distance(s.positions, s.box) >= SIGMA
    d = s.positions - s.sites
    d -= s.box * np.round(d / s.box)
    assert_allclose(np.linalg.norm(d, axis=1), 0.15 * SIGMA, rtol=1e-9)
    # Without redraws the same kind of displacement overlaps for most seeds.
    rng = np.random.default_rng(0)
    overlaps = 0
    for _ in range(20):
        u = rng.normal(size=s.sites.shape)
        u /= np.linalg.norm(u, axis=1)[:, None]
        overlaps += lattice.min_distance(s.sites + 0.15 * SIGMA * u, s.box) < SIGMA
    assert overlaps >= 10


def test_delta_impossible_raises():
    # SC at close packing: every neighbour touches, no displacement avoids overlap.
    with pytest.raises(ValueError, match="delta = 0.5 cannot avoid overlaps"):
        lattice.make_structure("sc", eta=math.pi / 6, sigma=SIGMA, n_cells=3, delta=0.5)


@pytest.mark.parametrize("kind", ["sc", "bcc", "fcc"])
def test_close_packing_limits(kind):
    cp = lattice.CLOSE_PACKING[kind]
    s = lattice.make_structure(kind, eta=cp, sigma=SIGMA, n_cells=2)
    assert_allclose(lattice.min_distance(s.positions, s.box), SIGMA, rtol=1e-12)
    with pytest.raises(ValueError, match=f"exceeds the close packing of {kind}"):
        lattice.make_structure(kind, eta=cp * 1.01, sigma=SIGMA, n_cells=2)


def test_distortion_overlap_raises():
    # SC at eta = 0.4 (r_p = 1.095 sigma): ell = 0.5 shrinks c to 0.69 r_p < sigma.
    with pytest.raises(ValueError, match="closer than sigma"):
        lattice.make_structure("sc", eta=0.4, sigma=SIGMA, n_cells=2, ell=0.5)


def test_random_eta_too_high_raises():
    with pytest.raises(ValueError, match="too high for random insertion.*jams near 0.38"):
        lattice.make_structure("random", eta=0.35, sigma=SIGMA, n_particles=100)


@pytest.mark.parametrize("kwargs,match", [
    ({"kind": "hcp", "eta": 0.01, "n_cells": 2}, "unknown lattice 'hcp': allowed are sc, bcc"),
    ({"kind": "sc", "eta": 0.0, "n_cells": 2}, "eta must be a finite number greater than zero"),
    ({"kind": "sc", "eta": -0.1, "n_cells": 2}, "eta must be"),
    ({"kind": "sc", "eta": 0.01, "n_cells": 2, "sigma": -1e-9}, "sigma must be"),
    ({"kind": "sc", "eta": 0.01, "n_cells": 0}, "n_cells must be an integer >= 1"),
    ({"kind": "sc", "eta": 0.01, "n_cells": 2, "ell": 0.0}, "ell must be"),
    ({"kind": "sc", "eta": 0.01, "n_cells": 2, "delta": -0.1}, "delta must be"),
    ({"kind": "bcc", "eta": 0.01, "n_particles": 20}, "not 2 n\\^3 for bcc"),
    ({"kind": "bcc", "eta": 0.01, "n_cells": 2, "n_particles": 20}, "disagrees with n_cells"),
    ({"kind": "sc", "eta": 0.01}, "needs n_cells"),
    ({"kind": "random", "eta": 0.01}, "need an integer n_particles"),
    ({"kind": "random", "eta": 0.01, "n_particles": 10, "n_cells": 2}, "take n_particles"),
])
def test_bad_input_raises(kwargs, match):
    kw = dict(kwargs)
    kind = kw.pop("kind")
    with pytest.raises(ValueError, match=match):
        lattice.make_structure(kind, **kw)


def test_lattice_constant_bad_input():
    with pytest.raises(ValueError, match="unknown lattice"):
        lattice.lattice_constant("hex", eta=0.01, sigma=SIGMA)
    with pytest.raises(ValueError, match="eta must be below 1"):
        lattice.lattice_constant("sc", eta=1.5, sigma=SIGMA)


def test_n_particles_alternative_for_lattices():
    s = lattice.make_structure("fcc", eta=ETA, sigma=SIGMA, n_particles=32)
    assert s.n_cells == 2 and s.n == 32


def test_structure_is_frozen():
    s = lattice.make_structure("sc", eta=ETA, sigma=SIGMA, n_cells=2)
    with pytest.raises(Exception):
        s.eta = 0.1
    with pytest.raises(ValueError):
        s.positions[0, 0] = 1.0


from kernel.lattice import make_structure, min_distance  # noqa: E402


@pytest.mark.parametrize("kind, kw", [("random", dict(n_particles=128, eta=0.0083)),
                                      ("random", dict(n_particles=200, eta=0.1)),
                                      ("sc", dict(n_cells=3, eta=0.2, delta=0.4))])
def test_starting_structures_keep_the_contact_gap(kind, kw):
    """No starting pair inside the repulsive core's range (1.02 sigma): the start is stress-free."""
    from kernel.lattice import CONTACT_GAP
    for seed in range(3):
        st = make_structure(kind, sigma=200e-9, seed=seed, **kw)
        assert min_distance(st.positions, st.box) >= CONTACT_GAP * 200e-9 * (1 - 1e-12)


@pytest.mark.parametrize("n, eta, seed", [(300, 0.0083, 4), (300, 0.25, 1), (50, 0.2, 0)])
def test_random_insertion_equals_the_all_pairs_check(n, eta, seed):
    """The cell-grid overlap check accepts exactly the candidates a check against every placed
    particle accepts: replaying the same random draws with an all-pairs check gives the same bits."""
    from kernel.lattice import CONTACT_GAP, particle_volume
    rng = np.random.default_rng(seed)
    box = np.full(3, (n * particle_volume(SIGMA) / eta) ** (1.0 / 3.0))
    placed = []
    while len(placed) < n:
        for p in rng.random((max(64, 2 * (n - len(placed))), 3)) * box:
            if len(placed) == n:
                break
            if placed:
                d = p - np.array(placed)
                d -= box * np.round(d / box)
                if np.min((d ** 2).sum(axis=1)) < (CONTACT_GAP * SIGMA) ** 2:
                    continue
            placed.append(p)
    st = make_structure("random", eta=eta, sigma=SIGMA, n_particles=n, seed=seed)
    assert np.array_equal(st.positions, lattice.wrap(np.array(placed), box))
