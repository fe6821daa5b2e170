"""Orthorhombic relaxation (``relax="orthorhombic"``): physics checks derived independently.

- Generalised forces: with u = ln(L_z / L_z0), w = ln(L_x / L_y) at constant volume,
  -dE*/du / V = P_zz - (P_xx + P_yy)/2 and -dE*/dw / V = (P_xx - P_yy)/2 for the relaxed energy
  E* (central differences of relaxed energies at fixed Ewald parameters, disordered BCC).
- Cubic lattices at ell = 1 (SC, BCC, FCC): the tetragonal balance is recovered (L_x = L_y,
  strain equal to the tetragonal solver's within the errors), and the reduced lateral stiffness
  is Y_MD / 3: on a cubic lattice the tetragonal stretch and the in-plane distortion are
  governed by the same C' = (C11 - C12)/2, with Y_MD = 3 C' and d^2(E/V)/dw^2 = C' (at a field
  small enough that the dipolar correction is below 1 %).
- A start with L_x / L_y = 1.02 (positions mapped affinely) relaxes to the balanced box: r = 1
  on a lattice, the box found from the cubic start on a disordered structure.
- A spring network at rest in a box with L_x / L_y = 1.05 (E = 0) relaxes from the cubic box to
  exactly that box (the only zero of its non-negative energy).
- At the result P_xx = P_yy = P_zz by an independent evaluation (plain Ewald at accuracy 1e-7)
  within 2.5 S strain_tol laterally, where the tetragonal balance is 50 times off.
- FCC at ell = 2.5 and 1.25 E_c (eqn A5): the tetragonal balance is pushed away along w
  (P_xx > P_yy at L_x / L_y = 1.01, independent evaluation: a saddle of E*), the orthorhombic
  balance is restoring on both sides (P_xx - P_yy changes sign across it).
- relax="tetragonal" is the unchanged solvers (field by field, bits); md refuses
  relax="orthorhombic"; bad relax names, start boxes off the volume, and the budget.
"""
import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel import dipolar, forcefield as ff, lattice, solvers, theory
from kernel.solvers.lateral import generalised_forces, lateral_factors, orthorhombic_box
from kernel.solvers.newton import newton_minimize
from kernel.space import minimum_image, wrap

SIGMA = 200e-9
ETA = 0.0083
TOL = 1e-6          # the solvers' default strain_tol


def _model(kind="bcc", *, E=100e6, Y=1e5, ell=1.0, delta=0.0, boundary="vacuum-box",
           accuracy=1e-5, n_cells=3, seed=0, el_method="auto"):
    s = lattice.make_structure(kind, eta=ETA, sigma=SIGMA, n_cells=n_cells, ell=ell, delta=delta,
                               seed=seed)
    return ff.build_model(s, E=E, Y=Y, eps_p=100.0, eps_m=2.0, boundary=boundary,
                          accuracy=accuracy, el_method=el_method)


def _tight_pressure(m, positions, box):
    """Pressure tensor [Pa] with freshly tuned plain Ewald at accuracy 1e-7."""
    p = dipolar.tune(box, m.n, m.mu_rms, accuracy=1e-7, prefactor=m.prefactor, method="ewald")
    return ff.pressure_tensor(ff.evaluate(m, positions, box, p), box)


def _box(m, u, w):
    """Constant-volume box of log strains u (z) and w (x against y), written out directly."""
    return m.box0 * np.exp(np.array([(w - u) / 2, -(w + u) / 2, u]))


def test_box_parameterisation_keeps_volume_and_ratios():
    m = _model()
    lam, r = 1.013, 0.97
    box = orthorhombic_box(m.box0, lam, r)
    assert_allclose(box, _box(m, math.log(lam), math.log(r)), rtol=1e-14)
    assert_allclose(np.prod(box), np.prod(m.box0), rtol=1e-14)
    assert_allclose(box[2] / m.box0[2], lam, rtol=1e-14)
    assert_allclose((box[0] / box[1]) / (m.box0[0] / m.box0[1]), r, rtol=1e-14)


def test_generalised_forces_are_derivatives_of_the_relaxed_energy():
    m = _model("bcc", E=250e6, Y=1e5, delta=0.5, accuracy=1e-7, el_method="ewald")
    u0, w0, h = 0.004, 0.006, 1e-4
    params = dipolar.tune(_box(m, u0, w0), m.n, m.mu_rms, accuracy=1e-7, prefactor=m.prefactor,
                          method="ewald")
    f_tol = 1e-9 * m.chi * float(np.median(m.rest))

    def relaxed(u, w, x):
        box = _box(m, u, w)
        x0 = wrap(x * box / _box(m, u0, w0), box)
        ffn = ff.force_function(m, box, params)
        res = newton_minimize(ffn, x0, model=m, box=box, f_tol=f_tol,
                              shift_fn=lambda p: wrap(p, box))
        assert res.converged, res.message
        return res

    c = relaxed(u0, w0, m.positions0 * _box(m, u0, w0) / m.box0)
    g, q = generalised_forces(ff.pressure_tensor(c.aux, _box(m, u0, w0)))
    V = m.volume
    dE_du = (relaxed(u0 + h, w0, c.positions).energy
             - relaxed(u0 - h, w0, c.positions).energy) / (2 * h)
    dE_dw = (relaxed(u0, w0 + h, c.positions).energy
             - relaxed(u0, w0 - h, c.positions).energy) / (2 * h)
    assert abs(g) > 0.1 and abs(q) > 0.1          # away from the balance: a real test
    assert_allclose(-dE_du / V, g, rtol=1e-5)
    assert_allclose(-dE_dw / V, q, rtol=1e-5)


@pytest.mark.parametrize("kind", ["sc", "bcc", "fcc"])
def test_cubic_lattices_keep_the_tetragonal_balance(kind):
    m = _model(kind, E=100e6)
    tet = solvers.solve_strain(m)
    ort = solvers.solve_strain(m, relax="orthorhombic")
    assert tet.status == ort.status == "converged", ort.message
    assert abs(ort.lateral_ratio) <= ort.lateral_ratio_err <= 2 * TOL
    assert_allclose(ort.box[0], ort.box[1], rtol=2 * TOL)
    assert abs(ort.strain - tet.strain) <= ort.strain_err + tet.strain_err
    assert abs(tet.strain) > 100 * tet.strain_err
    # the lateral stiffness of a cubic network is C' = Y_MD / 3 (module docstring)
    assert_allclose(ort.details["lateral_stiffness"], m.Y_MD / 3, rtol=1e-2)
    assert ort.lateral_ratio_err > 0 and tet.lateral_ratio == 0.0


def _off_start(m, r=1.02):
    f = lateral_factors(r)
    return m.positions0 * f, m.box0 * f


def test_lattice_started_with_unequal_lateral_sides_returns_to_them_equal():
    m = _model("bcc", E=250e6)
    tet = solvers.solve_strain(m)
    ort = solvers.solve_strain(m, relax="orthorhombic", start=_off_start(m), record=True)
    assert ort.status == "converged", ort.message
    assert_allclose(ort.series["lateral_ratio"][0], 0.02, rtol=1e-12)     # it started there
    assert abs(ort.lateral_ratio) <= ort.lateral_ratio_err <= 2 * TOL
    assert abs(ort.strain - tet.strain) <= ort.strain_err + tet.strain_err
    assert_allclose(np.prod(ort.box), m.volume, rtol=1e-12)


def test_disordered_structure_reaches_the_same_box_from_both_starts():
    m = _model("bcc", E=250e6, delta=0.5)
    a = solvers.solve_strain(m, relax="orthorhombic")
    b = solvers.solve_strain(m, relax="orthorhombic", start=_off_start(m))
    assert a.status == b.status == "converged", (a.message, b.message)
    assert abs(a.lateral_ratio) > 10 * a.lateral_ratio_err      # disorder: L_x != L_y
    assert abs(a.lateral_ratio - b.lateral_ratio) <= a.lateral_ratio_err + b.lateral_ratio_err
    assert abs(a.strain - b.strain) <= a.strain_err + b.strain_err


def test_network_at_rest_in_an_orthorhombic_box_relaxes_to_it():
    m = _model("bcc", E=0.0)
    b = m.bonds
    d = minimum_image(m.positions0[b[:, 0]] - m.positions0[b[:, 1]], m.box0)
    r_rest = 1.05
    m = dataclasses.replace(m, rest=np.sqrt(np.sum((d * lateral_factors(r_rest)) ** 2, axis=1)))
    res = solvers.solve_strain(m, relax="orthorhombic", start=(m.positions0, m.box0))
    assert res.status == "converged", res.message
    assert abs(res.lateral_ratio - (r_rest - 1)) <= res.lateral_ratio_err <= 2 * TOL * r_rest
    assert abs(res.strain) <= res.strain_err
    assert_allclose(res.box, orthorhombic_box(m.box0, 1.0, r_rest), rtol=2 * TOL)


def test_balanced_box_has_hydrostatic_pressure_by_an_independent_evaluation():
    m = _model("bcc", E=25e6, Y=300.0, delta=0.5)
    tet = solvers.solve_strain(m)
    ort = solvers.solve_strain(m, relax="orthorhombic")
    assert ort.status == "converged", ort.message
    lateral_tol = 2.5 * (m.Y_MD / 3) * TOL      # |q / S| < strain_tol, S = Y_MD / 3 (cubic)
    P = _tight_pressure(m, ort.positions, ort.box)
    assert abs(P[0, 0] - P[1, 1]) <= lateral_tol
    assert abs(P[2, 2] - 0.5 * (P[0, 0] + P[1, 1])) <= 10 * m.Y_MD * TOL
    Pt = _tight_pressure(m, tet.positions, tet.box)
    assert abs(Pt[0, 0] - Pt[1, 1]) > 50 * lateral_tol


def test_strongly_distorted_fcc_near_clamping_becomes_orthorhombic():
    Y = 300.0
    r_p = lattice.lattice_constant("fcc", eta=ETA, sigma=SIGMA)
    E = 1.25 * theory.critical_field(eps_p=100.0, eps_m=2.0, Y=Y, rp_reduced=r_p / SIGMA)
    m = _model("fcc", E=E, Y=Y, ell=2.5)
    tet = solvers.solve_strain(m)
    ort = solvers.solve_strain(m, relax="orthorhombic")
    assert tet.status == ort.status == "converged", ort.message
    assert ort.details["lateral_stiffness"] < 0            # the tetragonal balance: a saddle
    assert ort.lateral_ratio > 0.05 and ort.lateral_ratio > 100 * ort.lateral_ratio_err
    assert ort.details["lateral_stiffness_final"] > 0
    # the positions there: the Bloch-block check of the tetragonal solver at that box
    assert "lowest curvature" in ort.message and "is a saddle" not in ort.message
    # independent evaluations on the (Bravais, so unrelaxed) lattice boxes
    u_t, u_o = math.log1p(tet.strain), math.log1p(ort.strain)
    w_o = math.log1p(ort.lateral_ratio)

    def q(u, w):
        box = _box(m, u, w)
        return 0.5 * float(np.subtract(*np.diag(_tight_pressure(m, m.positions0 * box / m.box0,
                                                                box))[:2]))
    assert q(u_t, 0.01) > 0                    # pushed away from L_x = L_y
    assert q(u_o, w_o - 0.01) > 0 > q(u_o, w_o + 0.01)        # restoring at the new box
    assert abs(q(u_o, w_o)) <= 2.5 * abs(ort.details["lateral_stiffness_final"]) * TOL


def _same(a, b):
    for f in dataclasses.fields(a):
        if f.name in ("wall_time", "series"):
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "details":
            assert x.keys() == y.keys()
            for k in x:
                np.testing.assert_array_equal(x[k], y[k])
        else:
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("kind,delta,ell", [("bcc", 0.3, 1.0), ("sc", 0.0, 1.5),
                                            ("fcc", 0.5, 0.8)])
def test_relax_tetragonal_is_the_unchanged_quasistatic_solver(kind, delta, ell):
    m = _model(kind, E=250e6, delta=delta, ell=ell)
    ref = solvers.solve_quasistatic(m)
    for res in (solvers.solve_strain(m), solvers.solve_strain(m, relax="tetragonal")):
        _same(res, ref)
        assert res.lateral_ratio == 0.0 and res.lateral_ratio_err == 0.0


def test_relax_tetragonal_is_the_unchanged_md_solver():
    md = dict(dt="auto", temperature=5.0, t_equil=4 * 380e-12, t_gather=2 * 380e-12,
              max_cycles=1, seed=3)
    m = _model("sc", E=100e6, delta=0.2)
    _same(solvers.solve_strain(m, method="md", relax="tetragonal", **md),
          solvers.solve_md(m, **md))


def test_md_refuses_the_orthorhombic_relaxation():
    with pytest.raises(ValueError, match="tetragonal path only.*method 'quasistatic'"):
        solvers.solve_strain(_model(), method="md", relax="orthorhombic")


def test_unknown_relax_is_refused():
    with pytest.raises(ValueError, match="unknown relax 'monoclinic'.*'tetragonal', "
                                         "'orthorhombic'"):
        solvers.solve_strain(_model(), relax="monoclinic")


def test_start_box_off_the_volume_is_refused():
    m = _model()
    with pytest.raises(ValueError, match="volume"):
        solvers.solve_strain(m, relax="orthorhombic",
                             start=(m.positions0, m.box0 * np.array([1.02, 1.0, 1.0])))


def test_zero_field_without_start_is_the_start():
    r = solvers.solve_strain(_model(E=0.0, delta=0.3), relax="orthorhombic")
    assert r.status == "converged" and r.strain == 0.0 and r.lateral_ratio == 0.0
    assert r.n_force_evals == 1


def test_out_of_budget_stores_nan_and_says_why():
    m = _model("bcc", E=250e6, delta=0.5)
    full = solvers.solve_strain(m, relax="orthorhombic")
    tet = solvers.solve_strain(m)
    assert full.n_force_evals > tet.n_force_evals + 1     # the lateral search costs calls
    r = solvers.solve_strain(m, relax="orthorhombic", max_force_evals=tet.n_force_evals + 1)
    assert r.status == "not-converged" and "max_force_evals" in r.message
    assert math.isnan(r.strain) and math.isnan(r.lateral_ratio)
    assert r.n_force_evals <= tet.n_force_evals + 1


def test_soft_tetragonal_balance_is_kept_where_a_finite_distortion_restores(monkeypatch):
    from kernel.solvers import orthorhombic
    Y = 300.0
    r_p = lattice.lattice_constant("fcc", eta=ETA, sigma=SIGMA)
    E = theory.critical_field(eps_p=100.0, eps_m=2.0, Y=Y, rp_reduced=r_p / SIGMA)
    m = _model("fcc", E=E, Y=Y, ell=2.5)       # S ~ 0.002 Y_MD > 0: stable, but soft
    stiff = solvers.solve_strain(m, relax="orthorhombic")
    monkeypatch.setattr(orthorhombic, "SOFT", 1e-2)
    soft = solvers.solve_strain(m, relax="orthorhombic")
    assert 0 < stiff.details["lateral_stiffness"] < 1e-2 * m.Y_MD
    assert "soft" in soft.message and soft.details["n_balances"] == 2
    assert soft.lateral_ratio == stiff.lateral_ratio == 0.0 and soft.strain == stiff.strain


@pytest.mark.parametrize("kind,delta", [("sc", 0.0), ("bcc", 0.0), ("fcc", 0.0), ("bcc", 0.5)])
def test_cost_of_the_lateral_check(kind, delta):
    m = _model(kind, E=250e6, delta=delta)
    tet = solvers.solve_strain(m)
    ort = solvers.solve_strain(m, relax="orthorhombic")
    if delta == 0:      # a Bravais lattice in every box: the probe is one force call
        assert ort.n_force_evals == tet.n_force_evals + 1
    else:
        assert ort.n_force_evals <= 2 * tet.n_force_evals
