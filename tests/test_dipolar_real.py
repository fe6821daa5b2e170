"""The real-space engine (kernel.dipolar.real) and its pair function (kernel.dipolar.pair) against
the all-pairs NumPy reference (kernel.direct.ewald_real_pairs) and scipy's erfc, in every cell
layout the engine takes; thread and chunk-order independence; refusals."""
import math

import numba
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.special import erfc

from kernel import direct
from kernel.dipolar import cells, pair, real


def _system(n, box, seed):
    rng = np.random.default_rng(seed)
    box = np.asarray(box, dtype=float)
    return rng.random((n, 3)) * box, rng.normal(1.0, 0.3, n), box


# boxes and cutoffs for each layout: r_cut/4 z-rows, r_cut/2 z-rows, coarsened (sparse) cells
LAYOUTS = [((6.0, 6.0, 6.0), None, "fine z"), ((4.0, 4.0, 9.0), None, "fine z"),
           ((7.0, 7.0, 8.5), 2.2, "coarse z"), ((5.0, 5.0, 12.0), 2.4, "coarse z"),
           ((6.0, 7.5, 6.0), 1.1, "sparse"), ((13.0, 13.0, 2.2), None, "sparse"),
           ((20.0, 20.0, 20.0), 1.5, "sparse")]


def _layout_kind(n, box, rc):
    nc, _, _ = cells.layout(n, box, rc)
    full = np.floor(np.array([2, 2, 4]) * box / rc)
    if np.array_equal(nc, full):
        return "fine z"
    return "coarse z" if np.array_equal(nc, np.floor(2 * box / rc)) else "sparse"


@pytest.mark.parametrize("exact", [False, True])
@pytest.mark.parametrize("box, rc, kind", LAYOUTS)
def test_real_space_matches_all_pairs_reference(box, rc, kind, exact):
    """Engine = NumPy minimum-image pair sum: energy, forces, virial and field, every layout.
    Tolerances: 1e-9 with the b, c, d table (its error is below 1e-11 of their values at 0),
    1e-12 with exact erfc."""
    pos, mu, box = _system(150, box, seed=8)
    alpha, rc = 1.3, (0.5 * min(box) * 0.98 if rc is None else rc)
    assert _layout_kind(150, box, rc) == kind
    ref, g_ref = direct.ewald_real_pairs(pos, mu, box, alpha=alpha, r_cut=rc, prefactor=2.0)
    res = real.real_space(pos, mu, box, alpha=alpha, r_cut=rc, prefactor=2.0, exact=exact)
    g = real.real_space_field(pos, mu, box, alpha=alpha, r_cut=rc, exact=exact)
    tol = 1e-12 if exact else 1e-9
    assert_allclose(res.energy, ref.energy, rtol=tol)
    assert_allclose(res.forces, ref.forces, atol=tol * np.abs(ref.forces).max())
    assert_allclose(res.virial, ref.virial, atol=tol * np.abs(ref.virial).max())
    assert_allclose(g, g_ref, atol=tol * np.abs(g_ref).max())
    # U_real is quadratic in mu: U = -1/2 sum mu_i E_i
    assert_allclose(res.energy, -0.5 * 2.0 * np.dot(mu, g), rtol=1e-13)


def test_exact_mode_beyond_the_table():
    """alpha r_cut above the table's range takes exact erfc by itself (no out-of-table reads)."""
    pos, mu, box = _system(60, (5.0, 5.0, 5.0), seed=3)
    alpha, rc = 9.0 / 2.4, 2.4
    plan = real.RowsPlan(pos, mu, box, alpha=alpha, r_cut=rc)
    assert plan.exact and alpha * rc >= pair.TABLE_X_MAX
    ref, _ = direct.ewald_real_pairs(pos, mu, box, alpha=alpha, r_cut=rc)
    res = real.real_space(pos, mu, box, alpha=alpha, r_cut=rc, prefactor=1.0)
    assert_allclose(res.forces, ref.forces, atol=1e-12 * np.abs(ref.forces).max())


def test_bcd_matches_scipy_in_both_modes():
    """pair.bcd: tabulated B, C, D against the closed forms with scipy's erfc; the exact mode to
    rounding."""
    alpha = 1.7
    x = np.linspace(1e-3, pair.TABLE_X_MAX - 1e-9, 3001)
    r = x / alpha
    g = 2 / np.sqrt(np.pi) * x * np.exp(-x * x)
    ref = [(erfc(x) + g) / r**3, (3 * erfc(x) + g * (3 + 2 * x * x)) / r**5,
           (15 * erfc(x) + g * (15 + 10 * x * x + 4 * x**4)) / r**7]
    f0 = np.array([1.0, 3.0, 15.0])  # b, c, d at x = 0
    for exact, tol in ((False, 1e-11), (True, 1e-13)):
        got = np.array([pair.bcd(ri * ri, 1.0 / ri, alpha, pair.BCD_TABLE, exact) for ri in r])
        for a in range(3):
            scale = f0[a] / r ** (3 + 2 * a)          # the function's value at x = 0
            assert np.max(np.abs(got[:, a] - ref[a]) / scale) < tol, (exact, a)


def test_chunks_in_any_order_give_the_same_bits():
    """The concurrent 2-thread path hands real-space chunks to whichever thread is free: chunks
    computed one by one in reverse order give the bits of the one-call evaluation."""
    pos, mu, box = _system(500, (8.0, 8.0, 9.5), seed=21)
    alpha, rc = 1.3, 2.3
    whole = real.real_space(pos, mu, box, alpha=alpha, r_cut=rc, prefactor=1.0)
    g_whole = real.real_space_field(pos, mu, box, alpha=alpha, r_cut=rc)
    plan = real.RowsPlan(pos, mu, box, alpha=alpha, r_cut=rc, field=True)
    for c in reversed(range(real.CHUNKS)):
        plan.run(c, c + 1)
    part, g = plan.finish(1.0)
    assert part.energy == whole.energy
    assert_array_equal(part.forces, whole.forces)
    assert_array_equal(part.virial, whole.virial)
    assert_array_equal(g, g_whole)


def test_results_identical_for_one_and_two_threads():
    pos, mu, box = _system(500, (8.0, 8.0, 8.0), seed=7)
    old = numba.get_num_threads()
    out = []
    try:
        for t in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(t)
            out.append((real.real_space(pos, mu, box, alpha=1.3, r_cut=2.5, prefactor=1.0),
                        real.real_space_field(pos, mu, box, alpha=1.3, r_cut=2.5)))
    finally:
        numba.set_num_threads(old)
    assert out[0][0].energy == out[1][0].energy
    assert_array_equal(out[0][0].forces, out[1][0].forces)
    assert_array_equal(out[0][0].virial, out[1][0].virial)
    assert_array_equal(out[0][1], out[1][1])


def test_positions_anywhere_give_the_wrapped_result():
    """Positions shifted by whole box lengths (the engine wraps them) give the same sums."""
    pos, mu, box = _system(120, (6.0, 6.5, 7.0), seed=4)
    shifted = pos + box * np.random.default_rng(1).integers(-3, 4, size=pos.shape)
    a = real.real_space(pos, mu, box, alpha=1.2, r_cut=2.5, prefactor=1.0)
    b = real.real_space(shifted, mu, box, alpha=1.2, r_cut=2.5, prefactor=1.0)
    assert_allclose(b.energy, a.energy, rtol=1e-12)
    assert_allclose(b.forces, a.forces, atol=1e-11 * np.abs(a.forces).max())


def test_rejects_coincident_dipoles_and_images():
    pos, mu, box = _system(40, (4.0, 4.0, 4.0), seed=14)
    bad = pos.copy()
    bad[3] = bad[1]
    with pytest.raises(ValueError, match="positions overlap exactly: particle [13] coincides"):
        real.real_space(bad, mu, box, alpha=1.0, r_cut=1.9, prefactor=1.0)
    bad = pos.copy()
    bad[3] = bad[8] + box * np.array([1, 0, -1])          # coincides with an image
    with pytest.raises(ValueError, match="positions overlap exactly"):
        real.real_space_field(bad, mu, box, alpha=1.0, r_cut=1.9)


def test_rejects_long_cutoff():
    pos, mu, box = _system(5, (4.0, 4.0, 4.0), seed=13)
    with pytest.raises(ValueError, match="r_cut must be at most half the shortest box side"):
        real.real_space(pos, mu, box, alpha=1.0, r_cut=2.5, prefactor=1.0)
    # exactly half the side is allowed: one image per pair strictly inside
    res = real.real_space(pos, mu, box, alpha=1.0, r_cut=2.0, prefactor=1.0, exact=True)
    ref, _ = direct.ewald_real_pairs(pos, mu, box, alpha=1.0, r_cut=2.0)
    assert_allclose(res.forces, ref.forces, atol=1e-12 * np.abs(ref.forces).max())
    assert math.isfinite(res.energy)


def test_reaction_windows_cover_every_reachable_particle_in_a_long_box():
    """A box long in x (many cell columns): each chunk's reaction window is a part of the
    particles (the memory saving) and the engine still equals the all-pairs reference
    (tolerance as in test_real_space_matches_all_pairs_reference)."""
    pos, mu, box = _system(600, (30.0, 5.0, 5.0), seed=31)
    alpha, rc = 1.3, 2.4
    plan = real.RowsPlan(pos, mu, box, alpha=alpha, r_cut=rc)
    assert plan.nc[0] >= 20 and np.all(plan.win[:, 2] < len(mu) / 2)
    assert plan.win[:, 2].sum() < 3 * len(mu)                       # instead of CHUNKS x N
    ref, g_ref = direct.ewald_real_pairs(pos, mu, box, alpha=alpha, r_cut=rc, prefactor=1.0)
    res = real.real_space(pos, mu, box, alpha=alpha, r_cut=rc, prefactor=1.0)
    g = real.real_space_field(pos, mu, box, alpha=alpha, r_cut=rc)
    assert_allclose(res.energy, ref.energy, rtol=1e-9)
    assert_allclose(res.forces, ref.forces, atol=1e-9 * np.abs(ref.forces).max())
    assert_allclose(res.virial, ref.virial, atol=1e-9 * np.abs(ref.virial).max())
    assert_allclose(g, g_ref, atol=1e-9 * np.abs(g_ref).max())
