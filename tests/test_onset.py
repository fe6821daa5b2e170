"""Onset of instability of perfect lattices (kernel.onset, kernel.lattice_sums): checks derived
independently of their code.

- Lattice sums: the Lorentz value S = 4 pi / (3 v) on cubic lattices; the energy per particle
  against the production Ewald code (tin-foil and vacuum-box, distorted lattices); T(k) is
  traceless (Laplace); far-apart chains: the Bloch block at k_z = pi/c equals the closed form of
  one chain, -96 p (1 - 2^-5) zeta(5) / c^5 along z, half of it with the opposite sign across.
- Bloch blocks of the whole force field (springs with tension, a nonlinear law, dipoles, core)
  at a strained balance against central differences of the production forces of a periodic
  box, at every wavevector of the box.
- The branch: its strain at a field equals the quasi-static solver's (perfect lattices need no
  relaxation); its small-field slope equals kernel.linear's Sigma/E^2 within its error.
- The onset against the quasi-static solver by fields 0.5 % below and above it: a Bloch onset on
  SC (the solver's Bloch saddle check: stable below, a saddle above) and a fold on BCC
  (converged below, clamped above).
- Scale invariance: strain at onset independent of eta, Y, eps_p, eps_m; E_onset proportional
  to sqrt(Y~ eps_m) / (eta beta); independent of the reference field.
- The SC network's floppy chain-sliding modes at the M points; the floppy branch of
  softening_ratio.
- Status: SC at ell = 1 is unstable at any field (status "unstable", E_onset = 0), its soft mode's
  curvatures at the start equal those of the production force field's Hessian at that wavevector
  (central differences in a 4^3 box, springs zero: floppy); a distorted SC with E_onset > 0 is
  "converged".
- The lattice-sum Sigma/E^2 error bounds the difference to kernel.linear at accuracy 1e-11 (an
  independent Ewald code path), and is within 10x of it (a per-point estimate, not a floor).
"""
import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import brentq
from scipy.special import zeta

from kernel import dipolar, dipoles, forcefield as ff, lattice, linear, onset, theory
from kernel.lattice_network import stretch
from kernel.lattice_sums import (dipolar_blocks, dipole_sum_zz, dipole_tensor_sum,
                                 primitive_cell, reciprocal_cell)
from kernel.solvers import solve_quasistatic
from kernel.space import minimum_image, stretched_box, wrap

SIGMA = 200e-9
ETA = 0.0083


def _model(kind, *, n_cells=3, ell=1.0, eta=ETA, E=2.5e8, Y=300.0, eps_p=100.0, eps_m=2.0,
           boundary="tinfoil", accuracy=1e-6, **kw):
    s = lattice.make_structure(kind, eta=eta, sigma=SIGMA, n_cells=n_cells, ell=ell)
    return ff.build_model(s, E=E, Y=Y, eps_p=eps_p, eps_m=eps_m, boundary=boundary,
                          accuracy=accuracy, **kw)


def _balance(net, field2):
    """lam of the branch's balance at (E'/E)^2 = field2 (bracketed on a fine strain grid)."""
    br = onset._Branch(net)
    ts = np.geomspace(1e-7, 0.999 * br.t_max, 400)
    f2 = np.array([br.state(t)[0] for t in ts])
    j = int(np.argmax(f2 > field2))
    assert j > 0, "field beyond the branch"
    return br.lam(brentq(lambda t: br.state(t)[0] - field2, ts[j - 1], ts[j]))


# --- lattice sums -----------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["sc", "bcc", "fcc"])
def test_lorentz_sum_on_cubic_lattices(kind):
    cell = primitive_cell(kind, r_p=1.7e-6)
    v = abs(np.linalg.det(cell))
    assert_allclose(dipole_sum_zz(cell), 4.0 * math.pi / (3.0 * v), rtol=1e-12)


@pytest.mark.parametrize("kind,ell", [("sc", 0.7), ("bcc", 1.3), ("fcc", 1.6)])
@pytest.mark.parametrize("boundary", ["tinfoil", "vacuum-box"])
def test_energy_per_particle_matches_production_ewald(kind, ell, boundary):
    m = _model(kind, ell=ell, boundary=boundary)
    net = onset.lattice_network(m)
    params = dipolar.tune(m.box0, m.n, m.mu_rms, accuracy=1e-9, prefactor=m.prefactor,
                          method="ewald")
    u_ewald = dipolar.dipolar(m.positions0, m.mu, m.box0, params=params, boundary=boundary,
                              prefactor=m.prefactor).energy / m.n
    u_sum, _, _ = net.dipoles_path(1.0)
    assert_allclose(u_sum, u_ewald, rtol=1e-8)


def test_dipole_tensor_is_traceless():
    cell = primitive_cell("bcc", r_p=1.0, ell=1.4)
    k = np.random.default_rng(3).normal(size=(7, 3)) * 4.0
    t = dipole_tensor_sum(k, cell)
    assert np.max(np.abs(np.trace(t, axis1=1, axis2=2))) < 1e-12 * np.max(np.abs(t))


def test_far_apart_chains_give_the_single_chain_closed_form():
    # SC with c/a = 0.1: chains ten spacings apart; interchain terms at k_z = pi/c ~ exp(-10 pi)
    cell = primitive_cell("sc", r_p=1.0, ell=0.1)
    c = cell[2, 2]
    pair = 2.5
    d = dipolar_blocks(np.array([[0.0, 0.0, math.pi / c]]), cell, pair=pair)[0]
    odd = (1.0 - 2.0 ** -5) * zeta(5)
    assert_allclose(np.diag(d), pair * odd / c ** 5 * np.array([48.0, 48.0, -96.0]), rtol=1e-10)
    assert np.max(np.abs(d - np.diag(np.diag(d)))) < 1e-12 * abs(d[2, 2])


# --- Bloch blocks of the whole force field -----------------------------------------------------

def _production_blocks(m, x, box, kvecs, h=1e-4):
    """Bloch blocks from central differences of the production forces (particle 0 displaced)."""
    tuner = ff.EwaldTuner(m)
    ffn = ff.force_function(m, box, tuner.params(box))
    phi = np.empty((m.n, 3, 3))
    for a in range(3):
        xp, xm = x.copy(), x.copy()
        xp[0, a] += h * m.sigma
        xm[0, a] -= h * m.sigma
        phi[:, :, a] = -(ffn(xp)[1] - ffn(xm)[1]) / (2.0 * h * m.sigma)   # H[j b, 0 a]
    d = minimum_image(x - x[0], box)
    blocks = np.einsum("kj,jba->kab", np.exp(1j * kvecs @ d.T), phi)
    return np.real(0.5 * (blocks + np.conj(np.swapaxes(blocks, -1, -2))))


@pytest.mark.parametrize("kind,ell,boundary,law", [
    ("bcc", 1.0, "tinfoil", "hookean"), ("fcc", 1.3, "vacuum-box", "fene"),
    ("sc", 0.8, "tinfoil", "langevin")])
def test_bloch_blocks_at_a_strained_balance_match_finite_differences(kind, ell, boundary, law):
    kw = {} if law == "hookean" else {"spring_law": law, "max_extension": 1.6}
    m = _model(kind, ell=ell, boundary=boundary, E=1.5e8, **kw)
    net = onset.lattice_network(m)
    lam = _balance(net, 1.0)
    assert abs(lam - 1.0) > 1e-3                      # a strained state: the tension matters
    box = stretched_box(m.box0, lam)
    x = wrap(m.positions0 * (box / m.box0), box)
    kvecs = onset.box_k_points(kind, 3, box)
    frac = kvecs @ (net.cell * stretch(lam)[None, :]).T / (2.0 * math.pi)
    kvecs = kvecs[np.max(np.abs(frac - np.round(frac)), axis=1) > 1e-9]
    mine = net.hessian_blocks(kvecs, lam, 1.0)
    theirs = _production_blocks(m, x, box, kvecs)
    assert_allclose(mine, theirs, atol=2e-5 * m.chi)


# --- the branch -------------------------------------------------------------------------------

@pytest.mark.parametrize("kind,boundary", [("bcc", "tinfoil"), ("fcc", "vacuum-box")])
def test_branch_strain_is_the_quasistatic_strain(kind, boundary):
    m = _model(kind, boundary=boundary, E=2.0e8)
    net = onset.lattice_network(m)
    res = solve_quasistatic(m, strain_tol=1e-9, stability_check=False)
    assert res.status == "converged"
    # the solver's dipolar stress carries the Ewald cut-off bias of the virial, a few times the
    # accuracy relative (kernel.linear_error); 15 x accuracy covers it
    assert_allclose(_balance(net, 1.0) - 1.0, res.strain, rtol=15 * m.accuracy, atol=1e-9)


@pytest.mark.parametrize("kind,ell,boundary", [("sc", 1.0, "tinfoil"), ("bcc", 0.7, "vacuum-box"),
                                               ("fcc", 1.5, "vacuum-box-center")])
def test_small_field_slope_is_the_linear_strain_coefficient(kind, ell, boundary):
    m = _model(kind, ell=ell, boundary=boundary)
    lin = linear.linear_strain(m)
    coef = onset._strain_coefficient(onset.lattice_network(m))
    assert abs(coef - lin.strain_coefficient) <= lin.strain_coefficient_err + 1e-5 * abs(coef)


# --- the onset against the quasi-static solver -------------------------------------------------

@pytest.mark.slow
def test_sc_bloch_onset_brackets_the_solvers_first_saddle():
    m = _model("sc", E=1.5e8)
    net = onset.lattice_network(m)
    res = onset.onset_field(net, k_points=onset.box_k_points("sc", 3, m.box0))
    assert res.mode == "bloch"
    for factor, stable in ((0.995, True), (1.005, False)):
        e = factor * res.E_onset
        qs = solve_quasistatic(dataclasses.replace(m, E=e, mu=m.mu * (e / m.E)),
                               stability_check=True)
        saddle = "saddle" in qs.message
        assert saddle != stable, (factor, qs.status, qs.message[-200:])
        if stable:
            assert qs.status == "converged"
            assert_allclose(qs.strain, res.strain_onset, rtol=0.02)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="since the bracket's hard limit moved from where a pair "
                   "enters the core's skin to where the core cannot hold it (issue 17), the "
                   "search at 1.005 E_onset goes on into the core's range. The line-search stall "
                   "there (9.4e-15 N) is gone (kernel/solvers/escape.py, newton's second pass), "
                   "but the collapse reaches lam ~ 0.225 (z-neighbours at 1.13 sigma), where "
                   "the flattened box's force call costs ~0.4 s CPU (SPME mesh 576x576x60) and "
                   "the relaxation creeps at max force ~3e-16 N (f_tol 8.9e-17 N, est 2.6e-17 N) "
                   "with 20-30 force calls per Newton step: bounded here by max_force_evals = "
                   "150 (measured: not-converged, budget exhausted, 68 s CPU; with 300: the "
                   "same, 36 pairs in contact, 151 s CPU) where a physical status (clamped, or "
                   "contact after the collapse) is due (open: docs/strong-regime.md, section 3)")
def test_bcc_fold_brackets_the_solvers_clamping_field():
    m = _model("bcc", E=2.5e8)
    res = onset.onset_field(onset.lattice_network(m))
    assert res.mode == "fold"
    assert_allclose(res.E_fold, res.E_onset)
    for factor, status in ((0.995, "converged"), (1.005, "clamped")):
        e = factor * res.E_onset
        # the budget bounds the run (see the xfail), not the answer
        qs = solve_quasistatic(dataclasses.replace(m, E=e, mu=m.mu * (e / m.E)),
                               stability_check=False, max_force_evals=150)
        assert qs.status == status, (factor, qs.message[-200:])


# --- scale invariance -------------------------------------------------------------------------

def _onset(kind="fcc", ell=1.0, **kw):
    m = _model(kind, ell=ell, **kw)
    return onset.onset_field(onset.lattice_network(m)), m


@pytest.mark.parametrize("kind,ell", [("fcc", 1.0), ("bcc", 0.6)])
def test_onset_scales_with_the_material_and_its_strain_does_not(kind, ell):
    ref, _ = _onset(kind, ell)
    for change in ({"eta": 0.02}, {"Y": 5e4}, {"eps_p": 7.0}, {"eps_m": 4.7}, {"E": 1e7}):
        other, _ = _onset(kind, ell, **change)
        assert other.mode == ref.mode
        assert_allclose(other.strain_onset, ref.strain_onset, rtol=2e-4)
        p = {"eta": ETA, "Y": 300.0, "eps_p": 100.0, "eps_m": 2.0} | change

        def scale(q):
            beta = (q["eps_p"] - q["eps_m"]) / (q["eps_p"] + 2.0 * q["eps_m"])
            y_t = theory.composite_modulus(Y=q["Y"], eta=q["eta"])
            return math.sqrt(y_t * q["eps_m"]) / (q["eta"] * abs(beta))
        expected = ref.E_onset * scale(p) / scale({"eta": ETA, "Y": 300.0, "eps_p": 100.0,
                                                   "eps_m": 2.0})
        assert_allclose(other.E_onset, expected, rtol=2e-4)


def test_fcc_soft_mode_is_a_basal_shear():
    res, _ = _onset("fcc", 1.0)
    assert res.mode == "shear"
    pol = np.abs(res.polarisation)
    k = np.abs(res.k_soft) / np.linalg.norm(res.k_soft)
    # k along [110], displacement along [1-10]: the L_x != L_y distortion (FCC -> FCO)
    assert_allclose(k, [2 ** -0.5, 2 ** -0.5, 0.0], atol=1e-2)
    assert_allclose(pol, [2 ** -0.5, 2 ** -0.5, 0.0], atol=1e-2)
    assert abs(np.dot(res.polarisation, res.k_soft)) < 1e-2 * np.linalg.norm(res.k_soft)


# --- the SC network's floppy modes --------------------------------------------------------------

def test_sc_network_is_floppy_at_the_m_points():
    m = _model("sc")
    net = onset.lattice_network(m)
    recip = reciprocal_cell(net.cell)
    k = 0.5 * (recip[0] + recip[1])[None, :]
    vals, vecs = np.linalg.eigh(onset.spring_blocks(k, net.bonds, net.rest, chi=net.chi))
    assert vals[0, 0] < 1e-12 * net.chi
    assert_allclose(np.abs(vecs[0, :, 0]), [0.0, 0.0, 1.0], atol=1e-12)


def test_softening_ratio_on_a_floppy_block():
    k = np.diag([0.0, 1.0, 2.0])[None]
    mu, e = onset.softening_ratio(k, np.diag([-1.0, -0.5, 0.4])[None])
    assert mu[0] == math.inf and abs(e[0, 0]) == 1.0
    mu, _ = onset.softening_ratio(k, np.diag([+1.0, -0.5, 0.4])[None])
    assert_allclose(mu[0], 0.5)


def test_refuses_what_it_cannot_compute():
    s = lattice.make_structure("random", eta=ETA, sigma=SIGMA, n_particles=64, seed=1)
    m = ff.build_model(s, E=1e8, Y=300.0, eps_p=100.0, eps_m=2.0, boundary="tinfoil")
    with pytest.raises(ValueError, match="perfect lattices"):
        onset.lattice_network(m)
    with pytest.raises(ValueError, match="E > 0"):
        onset.lattice_network(_model("bcc", E=0.0))


# --- status and the error of the lattice-sum coefficient ---------------------------------------

def test_sc_at_ell_1_is_unstable_at_any_field_and_says_why():
    m = _model("sc", n_cells=4, accuracy=1e-9)
    net = onset.lattice_network(m)
    res = onset.onset_field(net)
    assert res.status == "unstable" and res.E_onset == 0.0 and res.strain_onset == 0.0
    assert res.mode == "bloch" and "unstable at any field" in res.message
    assert "floppy" in res.message
    # the M point (pi/a, pi/a, 0) with chains sliding along z (test above)
    a = m.box0[0] / 4
    assert_allclose(np.abs(res.k_soft), [math.pi / a, math.pi / a, 0.0], atol=1e-6 / a)
    assert_allclose(np.abs(res.polarisation), [0.0, 0.0, 1.0], atol=1e-9)
    # the production force field's Hessian at that mode, by central differences of the forces
    # in a periodic box that holds it (4 cells per side): springs give nothing (floppy), the
    # dipoles a negative curvature; the FD's own error is ~1e-5 chi (the Bloch-block test)
    theirs = _production_blocks(m, m.positions0, m.box0, res.k_soft[None, :])[0]
    e = res.polarisation
    assert abs(res.spring_curvature) < 1e-12 * m.chi
    assert res.dipolar_curvature < -1e-3 * m.chi
    assert_allclose(e @ theirs @ e, res.spring_curvature + res.dipolar_curvature,
                    rtol=1e-4, atol=2e-5 * m.chi)


def test_a_stable_start_is_converged():
    res = onset.onset_field(onset.lattice_network(_model("sc", ell=0.7)))
    assert res.status == "converged" and res.E_onset > 0.0 and "stable for small fields" in \
        res.message
    assert res.spring_curvature > 0.0 > res.dipolar_curvature


@pytest.mark.parametrize("kind,ell", [("sc", 1.0), ("bcc", 0.6), ("fcc", 1.0), ("fcc", 2.0)])
def test_lattice_sum_coefficient_error_bounds_an_independent_evaluation(kind, ell):
    m = _model(kind, ell=ell, accuracy=1e-11)
    coef, err = onset.strain_coefficient(onset.lattice_network(m))
    tight = linear.linear_strain(m, displacements=False)
    # kernel.linear at accuracy 1e-11 is good to its own error estimate (~1e-11 relative), at
    # or below the five-point stencil's 1e-10 .. 4e-9 truncation
    actual = abs(coef - tight.strain_coefficient)
    assert actual <= err + tight.strain_coefficient_err
    assert err <= 10.0 * actual + tight.strain_coefficient_err
    assert err < 1e-8 * abs(coef)
