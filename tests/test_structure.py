"""Contact structure (kernel.structure) of hand-built configurations whose answers follow by hand:
chains, rings, separate clusters, bonds at known angles, polydisperse contacts, chains that close
through the periodic boundary (span) or only cross a face (do not); the contact count agrees with
the core's own (kernel.core) and nothing changes under translation, wrapping or relabelling."""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from kernel import core
from kernel.structure import (STRUCTURE_SCALARS, contact_bonds, contact_structure,
                              core_structure)

SIGMA = 200e-9
SKIN = 0.02
GAP = 0.5 * SKIN * SIGMA          # a gap inside the skin: these pairs are in contact
A = SIGMA + GAP                   # centre distance of touching spheres


def _chain(k, direction, start, spacing=A):
    direction = np.asarray(direction, float) / np.linalg.norm(direction)
    return np.asarray(start, float) + spacing * np.arange(k)[:, None] * direction[None, :]


def _structure(pos, box, radii=None):
    return contact_structure(pos, np.asarray(box, float), sigma=SIGMA, skin=SKIN, radii=radii)


BOX = np.array([20.0, 20.0, 30.0]) * SIGMA
LONER = np.array([[15.0, 15.0, 5.0], [15.0, 5.0, 20.0]]) * SIGMA    # far from everything


def test_straight_chain_along_z():
    k = 7
    pos = np.vstack([_chain(k, [0, 0, 1], np.array([5, 5, 3]) * SIGMA), LONER])
    s = _structure(pos, BOX)
    assert (s.n_contacts, s.n_clusters, s.largest_cluster) == (k - 1, 1, k)
    assert_allclose(s.cluster_fraction, k / (k + 2), rtol=1e-15)
    assert s.mean_cluster_size == k
    # height of the spheres: (k - 1) centre distances plus one diameter
    assert_allclose(s.mean_extent_z, ((k - 1) * A + SIGMA) / SIGMA, rtol=1e-12)
    assert_allclose(s.contact_cos2, 1.0, rtol=1e-15)
    assert not s.spans_z and s.n_spanning_z == 0
    assert_array_equal(s.sizes, [k])


def test_chain_closing_through_the_boundary_along_z_spans():
    k = 10
    box = np.array([20.0 * SIGMA, 20.0 * SIGMA, k * A])     # the last sphere touches the first's image
    pos = _chain(k, [0, 0, 1], np.array([5 * SIGMA, 5 * SIGMA, 0.3 * A]))
    s = _structure(pos, box)
    assert s.n_contacts == k                               # k - 1 in the box plus the closing bond
    assert s.spans_z and s.n_spanning_z == 1
    assert_array_equal(s.wraps, [[False, False, True]])
    assert s.extents_z[0] == math.inf and math.isnan(s.mean_extent_z)
    assert_allclose(s.contact_cos2, 1.0, rtol=1e-15)


def test_the_same_chain_along_x_does_not_span_along_z():
    k = 10
    box = np.array([k * A, 20.0 * SIGMA, 20.0 * SIGMA])
    pos = _chain(k, [1, 0, 0], np.array([0.3 * A, 5 * SIGMA, 5 * SIGMA]))
    s = _structure(pos, box)
    assert s.n_contacts == k
    assert not s.spans_z and s.n_spanning_z == 0
    assert_array_equal(s.wraps, [[True, False, False]])
    assert_allclose(s.mean_extent_z, 1.0, rtol=1e-12)        # one layer: one diameter high
    assert s.contact_cos2 == 0.0


def test_diagonal_chain_wrapping_along_x_and_z_spans():
    k = 14
    side = 10.0 * SIGMA
    box = np.full(3, side)
    spacing = math.sqrt(2.0) * side / k                       # closes through the (1, 0, 1) image
    assert SIGMA < spacing < SIGMA * (1 + SKIN)
    pos = _chain(k, [1, 0, 1], np.array([0.1, 0.5, 0.2]) * side, spacing=spacing)
    s = _structure(pos, box)
    assert s.n_contacts == k and s.spans_z
    assert_array_equal(s.wraps, [[True, False, True]])
    assert_allclose(s.contact_cos2, 0.5, rtol=1e-12)          # every bond at 45 degrees


def test_chain_across_the_box_faces_that_does_not_close_does_not_span():
    # a chain straddling z = 0 (its spheres on both faces), and a chain filling the height of the
    # box whose ends are farther apart through the boundary than contact: neither closes a cycle
    k = 6
    box = np.array([20.0 * SIGMA, 20.0 * SIGMA, k * A + 3.0 * GAP])     # closing gap 4 GAP > skin
    straddle = _chain(k, [0, 0, 1], np.array([5 * SIGMA, 5 * SIGMA, -2.5 * A]))
    filling = _chain(k, [0, 0, 1], np.array([12 * SIGMA, 12 * SIGMA, 0.1 * GAP]))
    s = _structure(np.vstack([straddle, filling]), box)
    assert s.n_contacts == 2 * (k - 1) and s.n_clusters == 2
    assert not s.spans_z and not s.wraps.any()
    assert_allclose(s.extents_z, ((k - 1) * A + SIGMA) / SIGMA, rtol=1e-9)


def test_a_ring_across_the_boundary_has_no_net_shift():
    # four spheres on a square in the x-z plane centred on the corner z = 0, x = 0 of the box:
    # a closed cycle of bonds whose image shifts cancel
    half = 0.5 * A
    pos = np.array([[-half, 5 * SIGMA, -half], [half, 5 * SIGMA, -half],
                    [half, 5 * SIGMA, half], [-half, 5 * SIGMA, half]])
    s = _structure(pos, BOX)
    assert (s.n_contacts, s.n_clusters, s.largest_cluster) == (4, 1, 4)
    assert not s.wraps.any()
    assert_allclose(s.mean_extent_z, (A + SIGMA) / SIGMA, rtol=1e-12)
    assert_allclose(s.contact_cos2, 0.5, rtol=1e-12)          # two bonds along z, two along x


def test_two_separate_clusters():
    pair = _chain(2, [0, 0, 1], np.array([3, 3, 3]) * SIGMA)
    # a triangle in the x-y plane: three bonds normal to z, one diameter high
    c = np.array([12, 12, 12]) * SIGMA
    tri = c + A / math.sqrt(3.0) * np.array([[1.0, 0, 0], [-0.5, math.sqrt(3) / 2, 0],
                                             [-0.5, -math.sqrt(3) / 2, 0]])
    pos = np.vstack([pair, LONER, tri])
    s = _structure(pos, BOX)
    assert (s.n_contacts, s.n_clusters, s.largest_cluster) == (4, 2, 3)
    assert_array_equal(s.sizes, [3, 2])
    assert_allclose(s.extents_z, [1.0, (A + SIGMA) / SIGMA], rtol=1e-12)
    assert_allclose(s.mean_extent_z, 0.5 * (1.0 + (A + SIGMA) / SIGMA), rtol=1e-12)
    assert_allclose(s.cluster_fraction, 5 / 7, rtol=1e-15)
    assert s.mean_cluster_size == 2.5
    assert_allclose(s.contact_cos2, 1.0 / 4.0, rtol=1e-12)   # one bond along z of four


@pytest.mark.parametrize("theta_deg", [0.0, 30.0, 54.7356103172, 71.0, 90.0])
def test_tilted_bond_at_a_known_angle(theta_deg):
    theta = math.radians(theta_deg)
    d = A * np.array([math.sin(theta) * math.cos(0.3), math.sin(theta) * math.sin(0.3),
                      math.cos(theta)])
    x0 = np.array([4, 4, 4]) * SIGMA
    s = _structure(np.vstack([x0, x0 + d]), BOX)
    assert s.n_contacts == 1
    assert_allclose(s.contact_cos2, math.cos(theta) ** 2, rtol=1e-12, atol=1e-15)
    assert_allclose(s.mean_extent_z, (A * math.cos(theta) + SIGMA) / SIGMA, rtol=1e-12)


def test_three_orthogonal_bonds_are_isotropic():
    x0 = np.array([8, 8, 8]) * SIGMA
    pos = np.vstack([x0, x0 + [A, 0, 0], x0 + [0, A, 0], x0 + [0, 0, A]])
    assert_allclose(_structure(pos, BOX).contact_cos2, 1.0 / 3.0, rtol=1e-12)


def test_no_contact():
    pos = np.vstack([_chain(5, [0, 0, 1], np.array([5, 5, 3]) * SIGMA,
                            spacing=SIGMA * (1 + SKIN) * (1 + 1e-9)), LONER])
    s = _structure(pos, BOX)
    assert (s.n_contacts, s.n_clusters, s.largest_cluster, s.n_spanning_z) == (0, 0, 0, 0)
    assert s.cluster_fraction == 0.0 and not s.spans_z
    assert math.isnan(s.contact_cos2) and math.isnan(s.mean_extent_z)
    assert math.isnan(s.mean_cluster_size) and s.sizes.size == 0
    assert set(s.scalars()) == set(STRUCTURE_SCALARS)


def test_polydisperse_contact_distance_is_the_sum_of_radii():
    w = SKIN * SIGMA
    big, small = 0.75 * SIGMA, 0.3 * SIGMA
    # two big spheres at 2 R + w/2 (in contact, beyond sigma (1 + skin)), two small at
    # 2 r + 1.5 w (not in contact, though closer than sigma), one big-small pair at R + r + w/4
    pos = np.array([[2, 2, 2], [2, 2, 2], [10, 10, 10], [10, 10, 10], [2, 12, 2], [2, 12, 2]],
                   float) * SIGMA
    pos[1, 2] += 2 * big + 0.5 * w
    pos[3, 0] += 2 * small + 1.5 * w
    pos[5, 2] += big + small + 0.25 * w
    radii = np.array([big, big, small, small, big, small])
    s = _structure(pos, BOX, radii=radii)
    assert (s.n_contacts, s.n_clusters) == (2, 2)
    assert_array_equal(s.sizes, [2, 2])
    # heights of the spheres: centre distance plus the two radii
    assert_allclose(sorted(s.extents_z), sorted([(4 * big + 0.5 * w) / SIGMA,
                                                 (2 * big + 2 * small + 0.25 * w) / SIGMA]),
                    rtol=1e-12)
    # with every contact at sigma instead: the big pairs are apart, the small pair overlaps
    pairs, _, _, _ = contact_bonds(pos, BOX, sigma=SIGMA, skin=SKIN)
    assert_array_equal(pairs, [[2, 3]])


def _clustered(seed, n_chains=30, poly=False):
    """Random short chains, bonds tilted at random, gaps inside the skin (some pairs may also
    meet by chance: the counts are compared between code paths, not to a number)."""
    rng = np.random.default_rng(seed)
    box = np.array([14.0, 12.0, 16.0]) * SIGMA
    pos, radii = [], []
    for _ in range(n_chains):
        k = int(rng.integers(1, 6))
        r = rng.uniform(0.35, 0.65, k) * SIGMA if poly else np.full(k, 0.5 * SIGMA)
        x = rng.random(3) * box
        for i in range(k):
            if i:
                d = rng.normal(size=3)
                d[2] += 2.0
                d /= np.linalg.norm(d)
                x = x + d * (r[i - 1] + r[i] + rng.uniform(0.1, 0.9) * SKIN * SIGMA)
            pos.append(x)
        radii.extend(r)
    return np.mod(np.array(pos), box), box, np.array(radii)


@pytest.mark.parametrize("poly", [False, True])
def test_contact_count_agrees_with_the_core(poly):
    for seed in range(4):
        pos, box, radii = _clustered(seed, poly=poly)
        params = core.CoreParams(sigma=SIGMA, force_scale=1e-9, skin=SKIN,
                                 radii=radii if poly else None)
        _, info = core.repulsion_with_info(pos, box, params=params)
        s = core_structure(pos, box, params)
        assert s.n_contacts == info.n_contacts and s.n_contacts > 10


def test_invariant_under_translation_wrapping_and_relabelling():
    pos, box, radii = _clustered(7, n_chains=40, poly=True)
    ref = _structure(pos, box, radii=radii)
    rng = np.random.default_rng(3)
    for _ in range(5):
        shift = rng.uniform(-3, 3, 3) * box
        perm = rng.permutation(len(pos))
        moved = (pos + shift)[perm] + box * rng.integers(-2, 3, (len(pos), 3))
        s = _structure(moved, box, radii=radii[perm])
        assert (s.n_contacts, s.n_clusters, s.n_spanning_z) == (ref.n_contacts, ref.n_clusters,
                                                                ref.n_spanning_z)
        assert_array_equal(s.sizes, ref.sizes)
        # extents of clusters of equal size may come in either order
        assert_allclose(np.sort(s.extents_z), np.sort(ref.extents_z), rtol=1e-9)
        assert_allclose(s.contact_cos2, ref.contact_cos2, rtol=1e-12)


def test_columns_of_spanning_chains_are_counted():
    k, cols = 8, 3
    box = np.array([12.0 * SIGMA, 12.0 * SIGMA, k * A])
    pos = np.vstack([_chain(k, [0, 0, 1], np.array([2 + 4 * c, 3.0, 0.0]) * SIGMA)
                     for c in range(cols)])
    s = _structure(pos, box)
    assert s.n_spanning_z == cols and s.spans_z and s.n_clusters == cols
    assert_allclose(s.cluster_fraction, 1.0)


def test_contact_bonds_vectors_are_minimum_images():
    k = 4
    box = np.array([20.0 * SIGMA, 20.0 * SIGMA, k * A])
    pos = _chain(k, [0, 0, 1], np.array([5 * SIGMA, 5 * SIGMA, 0.0]))
    pairs, d, _, _ = contact_bonds(pos, box, sigma=SIGMA, skin=SKIN)
    assert len(pairs) == k
    assert_allclose(np.abs(d[:, 2]), A, rtol=1e-9)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="shape"):
        _structure(np.zeros((4, 2)), BOX)
    with pytest.raises(ValueError, match="three positive lengths"):
        _structure(np.zeros((4, 3)), [1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="half the shortest box side"):
        _structure(np.zeros((4, 3)), [1.5 * SIGMA, 10 * SIGMA, 10 * SIGMA])
    with pytest.raises(ValueError, match="radii must be 4"):
        _structure(np.zeros((4, 3)), BOX, radii=np.ones(3) * SIGMA)
