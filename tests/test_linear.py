"""Linear-response strain (kernel.linear): checks derived independently of its code.

- E = 0: exactly 0 and no dipolar call.
- Quasi-static solver (FIRE relaxation + Brent root of P_z - P_xy, the full nonlinear model) on
  a small random network: Sigma/E^2 agrees to 1e-3 as E -> 0, and the difference shrinks as E^2
  (next order of the expansion); the relaxed positions agree with the displacement field.
- Eqn 55 on perfect SC/BCC/FCC lattices: Sigma = -(3/2) ell rho dU_el/dell / Y with dU_el/dell
  from central differences of the energies of lattices built at ell +- h (energies only, no
  virial); the relaxation part is zero by symmetry (f = 0 on a Bravais lattice).
- Finite-difference relaxation: the full energy minimised over positions (scipy L-BFGS) at
  three fixed strains; the vertex of the parabola through the relaxed energies is the strain
  and the relaxed positions at eps = 0 are K^+ F.
- Signs: a perfect SC lattice at ell = 1 contracts under every boundary.
- All boundaries from one evaluation equal the per-boundary results (whose surface term comes
  from the force field's own boundary code).
- The error estimate covers the measured Ewald error (accuracy 1e-3, 1e-4 against 1e-7); on
  perfect lattices it covers the difference to the lattice sums of kernel.onset at every point
  and changes from point to point; the reciprocal mean-field bias of kernel.linear_error equals
  one dipole's error of the production SPME and plain-Ewald codes averaged over its place; on a
  random structure the signed mean-field biases are the actual error of W.
- One CG solve per call: the relaxation solve is the chi calibration's.
"""
import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import minimize

from kernel import forcefield as ff, harmonic, lattice, linear, linear_error, solvers, theory
from kernel.constants import BOUNDARIES
from kernel.space import minimum_image, stretched_box

SIGMA = 200e-9
ETA = 0.0083


def _structure(kind, *, n_cells=3, n_particles=None, ell=1.0, delta=0.0, seed=0):
    if kind == "random":
        return lattice.make_structure("random", eta=ETA, sigma=SIGMA, n_particles=n_particles,
                                      ell=ell, seed=seed)
    return lattice.make_structure(kind, eta=ETA, sigma=SIGMA, n_cells=n_cells, ell=ell,
                                  delta=delta, seed=seed)


def _model(s, *, E, boundary="tinfoil", accuracy=1e-6, Y=1e5):
    return ff.build_model(s, E=E, Y=Y, eps_p=100.0, eps_m=2.0, boundary=boundary,
                          accuracy=accuracy)


def _affine(m, strain):
    box = stretched_box(m.box0, 1.0 + strain)
    return m.positions0 * (box / m.box0), box


def test_zero_field_is_exactly_zero_without_dipolar_call(monkeypatch):
    def boom(*a, **k):
        raise AssertionError("dipolar call at E = 0")

    for mod in (ff, linear):
        monkeypatch.setattr(mod, "evaluate", boom)
        monkeypatch.setattr(mod, "EwaldTuner", boom)
    m = _model(_structure("random", n_particles=64, seed=1), E=0.0)
    r = linear.linear_strain(m)
    assert r.strain == 0.0 and r.strain_frozen == 0.0 and r.strain_relaxation == 0.0
    assert r.n_force_evals == 0 and r.status == "converged"
    assert math.isnan(r.strain_coefficient) and "needs a field" in r.message
    assert np.all(r.displacements == 0.0)
    allb = linear.linear_strain_boundaries(m)
    assert set(allb) == set(BOUNDARIES) and all(v.strain == 0.0 for v in allb.values())


def test_agrees_with_quasistatic_as_E_goes_to_zero():
    s = _structure("random", n_particles=128, seed=3)
    lin = linear.linear_strain(_model(s, E=10e6))
    assert lin.strain_err < 1e-5 * abs(lin.strain)
    dev = {}
    for E in (10e6, 20e6):
        m = _model(s, E=E)
        r = linear.linear_strain(m)
        # Sigma / E^2 does not depend on E (the dipoles are proportional to E)
        assert_allclose(r.strain_coefficient, lin.strain_coefficient, rtol=1e-12)
        q = solvers.solve_quasistatic(m, strain_tol=1e-6 * abs(r.strain))
        assert q.status == "converged", q.message
        dev[E] = q.strain / E ** 2 / r.strain_coefficient - 1.0
        assert abs(dev[E]) < 1e-3                        # measured 1.0e-4 and 4.0e-4
        # relaxed positions = affine image + u (up to a translation)
        xa, _ = _affine(m, q.strain)
        d = minimum_image(q.positions - xa, q.box)
        d -= d.mean(axis=0)
        rel = np.linalg.norm(d - r.displacements) / np.linalg.norm(r.displacements)
        assert rel < 3e-3                                # measured 3.3e-4 and 1.3e-3
    # the difference is the next order of the expansion: it grows as E^2 (ratio 4)
    assert 3.0 < dev[20e6] / dev[10e6] < 5.5


def _dU_dell(kind, ell, boundary, E, h=1e-3):
    """U_el per particle [J] differentiated in ell by central differences of the energies of
    lattices built at ell +- h (same dipoles, Ewald accuracy 1e-8)."""
    u = []
    for e in (ell + h, ell - h):
        m = _model(_structure(kind, ell=e), E=E, boundary=boundary, accuracy=1e-8)
        params = ff.EwaldTuner(m).params(m.box0)
        u.append(ff.evaluate(m, m.positions0, m.box0, params).U_el / m.n)
    return (u[0] - u[1]) / (2 * h)


@pytest.mark.parametrize("kind,ell,boundary", [
    ("sc", 1.0, "tinfoil"), ("sc", 0.8, "tinfoil"), ("sc", 1.4, "vacuum-box"),
    ("bcc", 1.0, "vacuum-box"), ("bcc", 1.5, "tinfoil"), ("bcc", 0.7, "tinfoil"),
    ("fcc", 1.0, "vacuum-box-center"), ("fcc", 1.3, "tinfoil"), ("fcc", 0.85, "slab")])
def test_eqn55_on_perfect_lattices(kind, ell, boundary):
    E = 100e6
    m = _model(_structure(kind, ell=ell), E=E, boundary=boundary, accuracy=1e-7)
    r = linear.linear_strain(m)
    predicted = theory.polarization_driven_strain(ell=ell, dU_dell=_dU_dell(kind, ell, boundary, E),
                                                  rho=m.n / m.volume, Y=r.Y_relaxed)
    assert_allclose(r.strain, predicted, rtol=2e-4, atol=r.strain_err)
    # Bravais lattice: no coupling of displacements to the strain, nothing to relax
    assert abs(r.strain_relaxation) <= 1e-12 * abs(r.strain_frozen)
    assert_allclose(r.Y_relaxed, r.Y_affine, rtol=1e-12)
    assert_allclose(r.Y_relaxed, m.Y_MD, rtol=1e-12)


def test_finite_difference_relaxation_on_random_network():
    E = 5e6
    m = _model(_structure("random", n_particles=128, seed=5), E=E, boundary="vacuum-box",
               accuracy=1e-7)
    r = linear.linear_strain(m)
    params = ff.EwaldTuner(m).params(m.box0)
    f0 = ff.evaluate(m, m.positions0, m.box0, params).forces
    fs = float(np.sqrt(np.mean(np.sum(f0 ** 2, axis=1))))
    ls, es = fs / m.chi, fs * fs / m.chi      # displacement and energy scales of the relaxation

    def relaxed(strain):
        xa, box = _affine(m, strain)
        e0 = ff.evaluate(m, xa, box, params).energy

        def fun(z):
            ev = ff.evaluate(m, xa + z.reshape(-1, 3) * ls, box, params)
            return (ev.energy - e0) / es, -ev.forces.reshape(-1) * ls / es

        res = minimize(fun, np.zeros(xa.size), jac=True, method="L-BFGS-B",
                       options={"maxiter": 5000, "maxcor": 30, "ftol": 1e-300, "gtol": 1e-10})
        assert np.max(np.abs(res.jac)) < 1e-4, res.message
        return e0 + res.fun * es, res.x.reshape(-1, 3) * ls

    h = 3e-6
    (em, _), (e0, u0), (ep, _) = (relaxed(x) for x in (-h, 0.0, h))
    strain_fd = -h * (ep - em) / (2.0 * (ep + em - 2.0 * e0))
    assert_allclose(strain_fd, r.strain, rtol=1e-3)                 # measured 1.8e-4
    assert_allclose((ep + em - 2 * e0) / (m.volume * h * h), r.Y_relaxed, rtol=1e-5)
    # the relaxed positions at eps = 0 are K^+ F = u + strain x_f
    xf = harmonic.network_response(m.positions0, m.box0, m.bonds, m.rest).relaxation
    u_lin0 = r.displacements + r.strain * xf
    u0 = u0 - u0.mean(axis=0)
    assert np.linalg.norm(u0 - u_lin0) < 1e-3 * np.linalg.norm(u_lin0)   # measured 1.6e-4
    # the two parts have opposite signs here and both matter
    assert r.strain_frozen < 0 < r.strain_relaxation


@pytest.mark.parametrize("boundary", BOUNDARIES)
def test_sc_at_ell_1_contracts(boundary):
    m = _model(_structure("sc"), E=250e6, boundary=boundary)
    r = linear.linear_strain(m)
    assert r.strain < -10 * r.strain_err and r.strain_frozen == r.strain
    assert r.dP_dip < 0       # head-to-tail attraction: P_z below P_xy


@pytest.mark.parametrize("kind,kw", [("random", {"n_particles": 128, "seed": 2, "ell": 1.3}),
                                     ("bcc", {"ell": 1.4, "delta": 0.4, "seed": 1})])
def test_all_boundaries_at_once_equal_per_boundary(kind, kw):
    m = _model(_structure(kind, **kw), E=100e6, boundary="tinfoil")
    allb = linear.linear_strain_boundaries(m)
    assert list(allb) == list(BOUNDARIES)
    strains = []
    for b in BOUNDARIES:
        one = linear.linear_strain(dataclasses.replace(m, boundary=b))
        for name in ("strain", "strain_frozen", "strain_relaxation", "strain_err", "dP_dip"):
            assert_allclose(getattr(allb[b], name), getattr(one, name), rtol=1e-9,
                            atol=1e-12 * abs(one.strain), err_msg=f"{b}: {name}")
        assert_allclose(allb[b].displacements, one.displacements, rtol=0,
                        atol=1e-9 * np.max(np.abs(one.displacements)))
        strains.append(one.strain)
    # the box-shaped conventions really differ from tin-foil in this non-cubic box
    assert abs(strains[1] - strains[0]) > 10 * allb["tinfoil"].strain_err
    # fixed shapes add no anisotropy: same strain as tin-foil
    assert_allclose(allb["vacuum-sphere"].strain, allb["tinfoil"].strain, rtol=1e-12)
    assert_allclose(allb["slab"].strain, allb["tinfoil"].strain, rtol=1e-12)


@pytest.mark.parametrize("kind,kw", [("random", {"n_particles": 256, "seed": 4}),
                                     ("bcc", {"ell": 1.3, "delta": 0.5, "seed": 2}),
                                     ("fcc", {"ell": 0.8})])
def test_error_estimate_covers_ewald_error(kind, kw):
    s = _structure(kind, **kw)
    ref = linear.linear_strain(_model(s, E=100e6, accuracy=1e-7), displacements=False)
    for acc in (1e-3, 1e-4):
        r = linear.linear_strain(_model(s, E=100e6, accuracy=acc), displacements=False)
        assert abs(r.strain_frozen - ref.strain_frozen) <= r.strain_frozen_err
        assert abs(r.strain_relaxation - ref.strain_relaxation) <= r.strain_relaxation_err
        assert abs(r.strain - ref.strain) <= r.strain_err
        if kind == "random":
            # not vacuous: the random structure's bias is systematic (measured 0.1-0.3 of the
            # estimate at N = 128 .. 32768); lattices can be much better than the estimate
            assert r.strain_frozen_err < 30 * abs(r.strain_frozen - ref.strain_frozen)


def test_one_cg_solve_shared_with_the_calibration(monkeypatch):
    calls = []
    real = harmonic._pcg

    def counting(*args):
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(harmonic, "_pcg", counting)
    m = _model(_structure("random", n_particles=200, seed=8), E=50e6)
    assert len(calls) == 1                        # the chi calibration
    r = linear.linear_strain(m, displacements=False)
    assert len(calls) == 1 and r.displacements is None and r.n_force_evals == 1
    r2 = linear.linear_strain(m)
    assert len(calls) == 2                        # the displacement solve
    assert r2.strain == r.strain
    assert r2.cg_iterations > r.cg_iterations > 0


def test_bad_input():
    m = _model(_structure("random", n_particles=64, seed=1), E=10e6)
    with pytest.raises(ValueError, match="unknown boundary"):
        linear.linear_strain_boundaries(m, boundaries=("tinfoil", "conducting"))
    with pytest.raises(ValueError, match="mutual induction"):
        linear.linear_strain_boundaries(dataclasses.replace(m, induction=True))


# ------------------------------------------------------------------------ the error budget

def _aniso(w):
    return float(w[2, 2] - 0.5 * (w[0, 0] + w[1, 1]))


@pytest.mark.parametrize("method", ["ewald", "pme"])
def test_reciprocal_bias_is_one_dipoles_error_averaged_over_its_place(method):
    # the k-sum of linear_error against the production reciprocal codes: one dipole's energy and
    # dE/d eps (= -aniso of the virial) minus those of a converged plain-Ewald sum, averaged
    # over a 4^3 grid of places in one mesh cell (SPME: the error is periodic in the cell, and
    # the trapezoid rule on a periodic function converges fast) or any places (plain Ewald: no
    # dependence on the place). Measured agreement: 5 digits.
    from kernel import dipolar
    from kernel.dipolar import kspace, spme
    box = np.array([8.0, 9.0, 11.0])
    p = dipolar.tune(box, 200, 1.0, accuracy=1e-4, prefactor=1.0, method=method)
    e_bias, w_bias = linear_error.reciprocal_bias(box, p, mu2_sum=1.0, prefactor=1.0)
    k_big = tuple(int(math.ceil(12.0 * p.alpha * L / (2 * math.pi))) for L in box)  # e^-36
    one, mu = 0.37 * box[None, :], np.ones(1)
    # the converged sum of one dipole does not depend on its place (|S(k)|^2 = mu^2)
    exact = kspace.reciprocal(one, mu, box, alpha=p.alpha, k_max=k_big, prefactor=1.0)
    cell = box / np.array(p.mesh) if method == "pme" else box / 3
    g = (np.arange(4) + 0.5) / 4
    places = one + np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) * cell
    de, dw = [], []
    for x in places:
        if method == "pme":
            got = spme.reciprocal(x[None, :], mu, box, alpha=p.alpha, mesh=p.mesh,
                                  order=p.order, prefactor=1.0)
        else:
            got = kspace.reciprocal(x[None, :], mu, box, alpha=p.alpha, k_max=p.k_max,
                                    prefactor=1.0)
        de.append(got.energy - exact.energy)
        dw.append(-(_aniso(got.virial) - _aniso(exact.virial)))
    assert_allclose(e_bias, np.mean(de), rtol=1e-3)
    assert_allclose(w_bias, np.mean(dw), rtol=1e-3)
    assert abs(w_bias) > 1e-8         # not vacuous: a real bias at this accuracy


def test_virial_bias_predicts_the_error_of_a_random_structure():
    # uncorrelated positions are what the mean-field biases assume: the actual error of W
    # against accuracy 1e-10 is their signed sum (measured within 3 % at N = 1024)
    s = _structure("random", n_particles=1024, seed=5)
    ref = linear.linear_strain(_model(s, E=1e8, accuracy=1e-10), displacements=False)
    r = linear.linear_strain(_model(s, E=1e8, accuracy=1e-4), displacements=False)
    vy = r.details["V_Y_relaxed"]
    actual = (r.details["W_dip"] - ref.details["W_dip"]) / vy
    predicted = r.details["virial_bias_real"] + r.details["virial_bias_recip"]
    assert_allclose(actual, predicted, rtol=0.1)


def test_error_estimate_of_perfect_lattices_per_point():
    # the lattice sums (kernel.onset, converged to ~1e-9 relative) are an independent value of
    # Sigma/E^2; the estimate covers the difference at every point and follows the point: at one
    # accuracy and eta the constant estimate was one number for every lattice and ell (Y_relaxed
    # is calibrated to the same Y~, the unit prefactor mu^2 / d^6 depends on eta alone); no
    # relaxation error on a Bravais lattice (x_f = 0 by symmetry)
    from kernel import onset
    for acc in (1e-4, 1e-5):
        est, actual = [], []
        for kind in ("sc", "bcc", "fcc"):
            for ell in (0.6, 1.0, 1.5):
                m = _model(_structure(kind, ell=ell), E=1e8, accuracy=acc)
                r = linear.linear_strain(m, displacements=False)
                exact, exact_err = onset.strain_coefficient(onset.lattice_network(m))
                actual.append(abs(r.strain_coefficient - exact))
                est.append(r.strain_coefficient_err)
                assert actual[-1] <= est[-1] + exact_err, (kind, ell, acc)
                assert r.details["err_relax_ewald"] < 1e-6 * r.details["err_virial_ewald"]
        est, actual = np.array(est), np.array(actual)
        assert est.max() > 2.0 * est.min()
        assert np.median(est / actual) < 50.0     # an upper-ish bound, not a floor far above
