"""Equilibria with contacts, the warm start and the cheap stability check (quasistatic solver).

Physics checked independently of the solver's own bookkeeping:
- the approximate Hessian (springs + core + near dipoles) against central differences of the
  full forces, and the dipole pair blocks against differences of the pair energy;
- a pair held by the core: the core force balances the dipolar + spring force on each particle
  (total force below f_tol while the core force is many times larger);
- a contact equilibrium's strain is a root of P_z - P_xy: relaxed states on either side of it
  have opposite signs;
- below the first-contact field the solve converges without contacts, above it ends in contact;
- the Bloch-block lowest curvature of a lattice equals the Lanczos value on the same Hessian, and
  detects the saddle of stability.yaml's SC case (1 GV/m, ell 2.5) in 3 force calls;
- a warm start with the exact relaxed displacement needs fewer force calls for the same strain.
"""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel import core, forcefield as ff, lattice, solvers
from kernel.solvers import hessian, stability
from kernel.solvers.newton import newton_minimize
from kernel.solvers.quasistatic import SADDLE_CURVATURE as SADDLE
from kernel.solvers.path import stretch
from kernel.space import minimum_image, stretched_box, wrap

SIGMA = 200e-9
ETA = 0.0083


def _model(kind="random", *, E=250e6, Y=1e5, n=128, ell=1.0, delta=0.0, boundary="tinfoil",
           accuracy=1e-4, seed=0):
    size = {"n_particles": n} if kind == "random" else {"n_cells": n}
    s = lattice.make_structure(kind, eta=ETA, sigma=SIGMA, ell=ell, delta=delta, seed=seed, **size)
    return ff.build_model(s, E=E, Y=Y, eps_p=100.0, eps_m=2.0, boundary=boundary,
                          accuracy=accuracy)


@pytest.fixture(scope="module")
def contact_case():
    """Random N = 128 at 250 MV/m: an equilibrium with pairs held by the core."""
    m = _model()
    r = solvers.solve_quasistatic(m, strain_tol=1e-6)
    assert r.status == "contact", r.message
    return m, r


def test_dipole_pair_hessian_is_the_second_derivative():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(5, 3)) * SIGMA * 2
    a = np.full(5, 1.3e-36)

    def u(dd):
        r = np.linalg.norm(dd)
        return a[0] * (1 / r ** 3 - 3 * dd[2] ** 2 / r ** 5)

    blocks = hessian.dipole_pair_blocks(d, a)
    h = 1e-3 * SIGMA      # truncation (h/r)^2 ~ 1e-7, rounding eps u / h^2 ~ 1e-13 relative
    for m in range(5):
        fd = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                e_i, e_j = np.eye(3)[i] * h, np.eye(3)[j] * h
                fd[i, j] = (u(d[m] + e_i + e_j) - u(d[m] + e_i - e_j) - u(d[m] - e_i + e_j)
                            + u(d[m] - e_i - e_j)) / (4 * h * h)
        assert_allclose(blocks[m], fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_approximate_hessian_against_finite_differences(contact_case):
    m, r = contact_case
    x, box = r.positions, r.box
    p = ff.EwaldTuner(m).params(box)
    ffn = ff.force_function(m, box, p)
    H = hessian.approximate_hessian(m, x, box)
    rng = np.random.default_rng(0)
    h = 1e-6 * SIGMA
    for _ in range(2):
        v = rng.normal(size=x.shape)
        fd = -(ffn(x + h * v)[1] - ffn(x - h * v)[1]) / (2 * h)
        # exact but for the far dipolar field: well below 1 % at these fields
        assert np.linalg.norm(H @ v.ravel() - fd.ravel()) < 1e-2 * np.linalg.norm(fd)
    # without a field the approximation is the exact Hessian (springs + core)
    m0 = ff.build_model(lattice.make_structure("random", eta=ETA, sigma=SIGMA, n_particles=128,
                                               seed=0), E=0.0, Y=1e5, eps_p=100.0, eps_m=2.0,
                        boundary="tinfoil")
    ffn0 = ff.force_function(m0, box, None)
    H0 = hessian.approximate_hessian(m0, x, box)
    v = rng.normal(size=x.shape)
    fd = -(ffn0(x + h * v)[1] - ffn0(x - h * v)[1]) / (2 * h)
    assert r.n_contacts > 0
    assert np.linalg.norm(H0 @ v.ravel() - fd.ravel()) < 1e-5 * np.linalg.norm(fd)


def test_core_holds_pairs_in_force_balance(contact_case):
    m, r = contact_case
    f_tol = r.details["f_tol"]
    p = ff.EwaldTuner(m).params(r.box)
    ev = ff.evaluate(m, r.positions, r.box, p)
    co, info = core.repulsion_with_info(r.positions, r.box, params=m.core)
    assert info.n_contacts == r.n_contacts and info.n_overlaps == 0
    f_core = np.sqrt(np.sum(co.forces ** 2, axis=1))
    held = f_core > 0
    # core force balances dipolar + spring force on each particle it acts on
    assert f_core[held].min() > 1e3 * f_tol
    total = np.sqrt(np.sum(ev.forces ** 2, axis=1))
    assert total[held].max() < f_tol
    assert_allclose(-co.forces[held], (ev.forces - co.forces)[held], atol=f_tol)
    # held inside the skin, never at contact
    assert m.sigma < info.min_distance < m.core.r_cut


def test_contact_strain_is_a_root_of_the_pressure_difference(contact_case):
    m, r = contact_case
    assert abs(r.P_z - r.P_xy) <= r.strain_err * m.Y_MD
    lam = r.strain + 1.0
    p_sign = []
    for dl in (-10 * r.strain_err, 10 * r.strain_err):
        box = stretched_box(m.box0, lam + dl)
        x0 = wrap(r.positions * stretch((lam + dl) / lam), box)
        p = ff.EwaldTuner(m).params(box)
        res = newton_minimize(ff.force_function(m, box, p), x0, model=m, box=box,
                              f_tol=r.details["f_tol"], shift_fn=lambda q: wrap(q, box))
        assert res.converged
        P = ff.pressure_tensor(res.aux, box)
        p_sign.append(np.sign(P[2, 2] - 0.5 * (P[0, 0] + P[1, 1])))
    assert p_sign == [1.0, -1.0]       # g > 0 below, < 0 above: a minimum of the relaxed energy


def test_first_contact_field_separates_converged_from_contact(contact_case):
    m, r = contact_case
    e_fc = r.E_first_contact
    assert 0 < e_fc < m.E and math.isfinite(e_fc)
    below = solvers.solve_quasistatic(_model(E=0.9 * e_fc))
    above = solvers.solve_quasistatic(_model(E=1.1 * e_fc), first_contact=False)
    assert below.status == "converged" and below.n_contacts == 0, below.message
    assert above.status == "contact" and above.n_contacts > 0, above.message
    assert math.isnan(below.E_first_contact) and math.isnan(above.E_first_contact)


def test_collapsed_lattice_is_held_by_its_cores_unless_they_give_way():
    # SC at Y = 10 Pa, 250 MV/m: the columns collapse along z until they touch. Each pair of a
    # column then carries about the head-to-tail contact force f_dip (its nearest neighbour; the
    # farther ones add ~20 %), far below the 10 F_c = 20 f_dip the core holds: a contact
    # equilibrium with every particle touching the next one of its column, at a column spacing
    # lam a between sigma + (gap at 10 F_c) and sigma + skin (the core's range)
    import dataclasses
    from kernel.solvers.active import hold_gap
    m = _model("sc", E=250e6, Y=10.0, n=3, accuracy=1e-3)
    r = solvers.solve_quasistatic(m)
    a = lattice.lattice_constant("sc", eta=ETA, sigma=SIGMA)
    lo, hi = (SIGMA + hold_gap(m)) / a - 1.0, (SIGMA + m.core.width) / a - 1.0
    assert r.status == "contact" and r.n_contacts == m.n, r.message
    assert lo < r.strain < hi
    # a core that holds a tenth of f_dip (F_c = f_dip / 100) cannot carry a column: runaway
    weak = dataclasses.replace(m, core=dataclasses.replace(m.core,
                                                           force_scale=m.core.force_scale / 200))
    r = solvers.solve_quasistatic(weak)
    assert r.status == "clamped" and math.isnan(r.strain) and "touches" in r.message


def test_warm_start_with_the_relaxed_displacement_saves_force_calls(contact_case):
    # the contact equilibrium needs 15 Newton steps from the start (4 boxes); started from its
    # own relaxed displacement (relative to the affine map of the start) it needs fewer, and
    # fewer force calls
    m, r = contact_case
    cold = solvers.solve_quasistatic(m, strain_tol=1e-6, first_contact=False)
    lam = r.strain + 1.0
    u_rel = minimum_image(r.positions - m.positions0 * stretch(lam), r.box)

    def u(box):          # the relaxed displacement, the same for every box near the root
        return u_rel

    for warm_start in (u, u_rel):
        warm = solvers.solve_quasistatic(m, strain_tol=1e-6, initial_displacement=warm_start,
                                         first_contact=False)
        assert warm.status == "contact", warm.message
        assert abs(warm.strain - cold.strain) <= cold.strain_err + warm.strain_err
        assert warm.details["n_relax_steps"] < cold.details["n_relax_steps"]
        assert warm.n_force_evals < cold.n_force_evals
    with pytest.raises(ValueError, match="initial_displacement must have shape"):
        solvers.solve_quasistatic(m, initial_displacement=np.zeros((3, 3)))


def test_bloch_lowest_curvature_equals_lanczos_and_finds_the_saddle():
    # stability.yaml: SC at 1 GV/m, ell 2.5, vacuum-box
    m = _model("sc", E=1e9, n=3, ell=2.5, boundary="vacuum-box")
    lam = 0.97
    box = stretched_box(m.box0, lam)
    x = wrap(m.positions0 * stretch(lam), box)
    ffn = ff.force_function(m, box, ff.EwaldTuner(m).params(box))
    f0 = ffn(x)[1]
    kb, vb = stability.lattice_lowest_curvature(ffn, x, f0, box, sigma=m.sigma)
    kl, _ = stability.lowest_curvature(ffn, x, f0, m, tol=1e-8)
    assert kb < SADDLE * m.chi
    assert_allclose(kb, kl, rtol=1e-4)
    h = 1e-4 * m.sigma
    assert_allclose(-(ffn(x + h * vb.reshape(-1, 3))[1] - f0).ravel() @ vb / h, kb, rtol=1e-4)
    # a displaced lattice is not a Bravais lattice: no Bloch answer
    xd = x.copy()
    xd[5, 0] += 1e-3 * SIGMA
    assert stability.lattice_lowest_curvature(ffn, xd, f0, box, sigma=m.sigma) is None
    r = solvers.solve_quasistatic(m)
    assert r.details["saddle"] and "saddle" in r.message, r.message
    assert r.details["n_stability_evals"] == 3
    assert r.status in ("converged", "contact") and math.isfinite(r.strain)


@pytest.mark.parametrize("law", ["fene", "langevin"])
def test_approximate_hessian_of_nonlinear_springs_is_exact(law):
    # without a field the approximate Hessian is the exact one (springs + core) for every law,
    # also where the bonds are stretched far from rest
    s = lattice.make_structure("random", eta=ETA, sigma=SIGMA, n_particles=64, seed=2)
    m = ff.build_model(s, E=0.0, Y=1e5, eps_p=100.0, eps_m=2.0, boundary="tinfoil",
                       spring_law=law, max_extension=1.5)
    rng = np.random.default_rng(1)
    box = m.box0 * np.array([0.9, 0.9, 1.0 / 0.81])           # bonds along z near 1.2 rest
    x = m.positions0 * box / m.box0 + 0.02 * SIGMA * rng.normal(size=m.positions0.shape)
    ffn = ff.force_function(m, box, None)
    H = hessian.approximate_hessian(m, x, box)
    h = 1e-6 * SIGMA
    v = rng.normal(size=x.shape)
    fd = -(ffn(x + h * v)[1] - ffn(x - h * v)[1]) / (2 * h)
    assert np.linalg.norm(H @ v.ravel() - fd.ravel()) < 1e-5 * np.linalg.norm(fd)


# --- history of the contact states: cold and warm relaxations reach the same equilibrium -----

def _independent_check(m, r):
    """A contact equilibrium checked from scratch: a fresh evaluation at the stored positions
    and box has every force below f_tol, P_z - P_xy within the strain error times Y_MD, and
    on every particle the core holds, the core force balances dipoles and springs."""
    f_tol = r.details["f_tol"]
    p = ff.EwaldTuner(m).params(r.box)
    ev = ff.evaluate(m, r.positions, r.box, p)
    assert np.sqrt(np.max(np.sum(ev.forces ** 2, axis=1))) < f_tol
    P = ff.pressure_tensor(ev, r.box)
    assert abs(P[2, 2] - 0.5 * (P[0, 0] + P[1, 1])) <= r.strain_err * m.Y_MD
    co, info = core.repulsion_with_info(r.positions, r.box, params=m.core)
    assert info.n_contacts == r.n_contacts > 0 and info.n_overlaps == 0
    held = np.sqrt(np.sum(co.forces ** 2, axis=1)) > 0
    assert_allclose(-co.forces[held], (ev.forces - co.forces)[held], atol=f_tol)
    pairs, _ = hessian.close_pairs(r.positions, r.box, m.core.r_cut)
    return frozenset(map(tuple, pairs.tolist()))


@pytest.mark.parametrize("n,seed,E", [(1024, 1, 250e6), (512, 2, 150e6)])
def test_cold_and_warm_relaxations_reach_the_same_contact_equilibrium(n, seed, E):
    # random N = 1024, seed 1, 250 MV/m at accuracy 1e-5 ended not-converged without the warm
    # start (a Newton step with no descent direction at an affine start left that start as the
    # 'relaxed' state: g jumped by 30 Pa between neighbouring boxes) and contact with it
    from kernel import linear
    m = _model(n=n, seed=seed, E=E, accuracy=1e-5)
    cold = solvers.solve_quasistatic(m, first_contact=False)
    warm = solvers.solve_quasistatic(m, first_contact=False,
                                     initial_displacement=linear.warm_start(m))
    assert cold.status == warm.status == "contact", (cold.message, warm.message)
    assert abs(cold.strain - warm.strain) <= cold.strain_err + warm.strain_err
    assert _independent_check(m, cold) == _independent_check(m, warm)


def test_a_relaxation_that_does_not_settle_is_no_state():
    # two Newton steps per box cannot relax the contact case: no box of the path may take an
    # unrelaxed structure's P_z - P_xy; the solve says so and stores no strain
    m = _model()
    r = solvers.solve_quasistatic(m, max_relax_steps=2, first_contact=False)
    assert r.status == "not-converged" and math.isnan(r.strain)
    assert "did not reach f_tol" in r.message or "failed" in r.message, r.message


def test_saddle_free_pair_blocks_are_the_absolute_value():
    # two dipoles head to tail at 1.1 sigma (outside the core): the pair block has a negative
    # curvature along z; the correction turns the block into |B| (same eigenvectors)
    from kernel.solvers import newton
    s = lattice.make_structure("random", eta=ETA, sigma=SIGMA, n_particles=64, seed=4)
    m = ff.build_model(s, E=250e6, Y=1e5, eps_p=100.0, eps_m=2.0, boundary="tinfoil")
    x = m.positions0.copy()
    x[1] = x[0] + np.array([0.0, 0.0, 1.1 * SIGMA])
    x = wrap(x, m.box0)
    pairs, d = hessian.close_pairs(x, m.box0, hessian.R_NEAR * SIGMA)
    k = next(i for i, (a, b) in enumerate(pairs) if {a, b} == {0, 1})
    B = hessian.dipole_pair_blocks(d[k:k + 1], m.prefactor * m.mu[:1] * m.mu[1:2])[0]
    lam, vec = np.linalg.eigh(B)
    assert lam.min() < 0
    fix = newton.saddle_free_correction(m, x, m.box0).toarray()
    i3, j3 = slice(3 * pairs[k, 0], 3 * pairs[k, 0] + 3), slice(3 * pairs[k, 1], 3 * pairs[k, 1] + 3)
    # the (i, j) block of a pair term is -B_fix; only this pair touches both particles
    abs_b = (vec * np.abs(lam)) @ vec.T
    assert_allclose(-fix[i3, j3], abs_b - B, atol=1e-12 * np.abs(B).max())


def test_g_jump_is_told_from_a_steep_continuous_branch():
    # the classification at Brent's root: a sign change of g between neighbouring states with
    # different contacts and a secant far steeper than just outside is a jump (restart past
    # it); the same sign change on a uniformly steep branch with the same contacts is a root
    from types import SimpleNamespace as NS
    from kernel.solvers.quasistatic import _straddle

    def path(gs, contacts):
        lams = [1.0, 1.001, 1.002, 1.002001, 1.003]
        return NS(lam_start=1.0, states={q: NS(dP=g, contacts=c)
                                         for q, g, c in zip(lams, gs, contacts)})

    a, b = frozenset(), frozenset({(1, 2)})
    jump = path([30.0, 20.0, 10.0, -20.0, -30.0], [a, a, a, b, b])
    near, far, slope, continuous = _straddle(jump, 1.002001)
    assert (near, far, continuous) == (1.002, 1.002001, False) and slope < -1e6
    steep = path([2e7, 1e7, 5e3, -5e3, -1e7], [b, b, b, b, b])
    assert _straddle(steep, 1.002001)[3] is True
