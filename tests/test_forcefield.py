"""Force field = springs + dipolar Ewald + core: forces = -grad E, virials = -dE/d(strain) and
the constant-volume stretch force by finite differences of the total energy, E = 0 makes no
dipolar call (and E != 0 does: the guard can fire), calibration and masses, Ewald retuning when
the box moves, mutual induction with both methods."""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel import dipolar, forcefield as ff, lattice, theory
from kernel.space import stretched_box, wrap

SIGMA = 200e-9


def _model(kind="bcc", *, E=250e6, Y=1e5, boundary="vacuum-box", delta=0.0, ell=1.0, n_cells=3,
           **kw):
    s = lattice.make_structure(kind, eta=0.0083, sigma=SIGMA, n_cells=n_cells, delta=delta,
                               ell=ell, seed=3)
    return ff.build_model(s, E=E, Y=Y, eps_p=100.0, eps_m=2.0, boundary=boundary, **kw)


def _displaced(m, amp, seed=0):
    rng = np.random.default_rng(seed)
    return wrap(m.positions0 + amp * SIGMA * rng.normal(size=m.positions0.shape), m.box0)


def _push_pair_into_skin(m, x):
    """Move particle 1 to sit inside the core skin of particle 0 (the core term then acts)."""
    x = x.copy()
    d = np.array([0.3, 0.2, 0.93])
    x[1] = x[0] + d / np.linalg.norm(d) * SIGMA * (1 + 0.5 * m.core.skin)
    return wrap(x, m.box0)


def test_build_model_calibration_mass_and_dipoles():
    m = _model()
    assert_allclose(m.Y_MD, theory.composite_modulus(Y=1e5, eta=0.0083), rtol=1e-10)
    assert_allclose(m.mass, 6020.0 * math.pi * SIGMA ** 3 / 6, rtol=1e-12)
    mu = 4 * math.pi * 8.8541878128e-12 * (SIGMA / 2) ** 3 * (98 / 104) * 250e6   # eqn 15
    assert_allclose(m.mu, mu, rtol=1e-10)
    assert_allclose(m.prefactor, 1 / (4 * math.pi * 8.8541878128e-12 * 2.0), rtol=1e-12)
    # chi given explicitly: Y_MD follows it linearly
    s = lattice.make_structure("bcc", eta=0.0083, sigma=SIGMA, n_cells=3)
    m2 = ff.build_model(s, E=0.0, Y=1e5, eps_p=100, eps_m=2, boundary="tinfoil", chi=2 * m.chi)
    assert_allclose(m2.Y_MD, 2 * m.Y_MD, rtol=1e-10)
    with pytest.raises(ValueError, match="unknown boundary"):
        ff.build_model(s, E=1.0, Y=1e5, eps_p=100, eps_m=2, boundary="metal")


@pytest.mark.parametrize("boundary", ["tinfoil", "vacuum-box"])
def test_forces_are_minus_gradient_of_total_energy(boundary):
    m = _model(boundary=boundary, Y=1e3)
    x = _push_pair_into_skin(m, _displaced(m, 0.05))
    p = ff.EwaldTuner(m).params(m.box0)
    ev = ff.evaluate(m, x, m.box0, p)
    assert ev.core_info.n_contacts == 1 and ev.U_core > 0 and ev.U_el != 0 and ev.U_spring > 0
    h = 1e-4 * SIGMA * m.core.skin
    for i, a in [(0, 2), (1, 0), (1, 2), (7, 1)]:
        xp, xm = x.copy(), x.copy()
        xp[i, a] += h
        xm[i, a] -= h
        fd = -(ff.evaluate(m, xp, m.box0, p).energy - ff.evaluate(m, xm, m.box0, p).energy) / (2 * h)
        assert_allclose(ev.forces[i, a], fd, rtol=1e-5, atol=1e-6 * np.abs(ev.forces).max())


def test_virials_are_minus_strain_derivatives():
    m = _model(boundary="vacuum-box", Y=1e3)
    x = _push_pair_into_skin(m, _displaced(m, 0.05, seed=1))
    p = ff.EwaldTuner(m).params(m.box0)
    ev = ff.evaluate(m, x, m.box0, p)
    h = 1e-6
    for a in range(3):
        s = np.ones(3)
        s[a] = 1 + h
        ep = ff.evaluate(m, x * s, m.box0 * s, p)
        s[a] = 1 - h
        em = ff.evaluate(m, x * s, m.box0 * s, p)
        for name in ("U_spring", "U_el", "U_core"):
            w = getattr(ev, "W" + name[1:])[a, a]
            fd = -(getattr(ep, name) - getattr(em, name)) / (2 * h)
            assert_allclose(w, fd, rtol=2e-5, atol=1e-9 * abs(ev.energy) + 1e-30, err_msg=name)


def test_stretch_force_is_volume_times_pressure_anisotropy():
    # -dE/dlam = V (P_zz - P_xy) / lam at constant volume (kernel.efv, REFERENCES.md)
    m = _model(boundary="vacuum-box", Y=1e3)
    x = _displaced(m, 0.05, seed=2)
    p = ff.EwaldTuner(m).params(m.box0)
    lam = 1.02
    box = stretched_box(m.box0, lam)
    xl = x * box / m.box0
    ev = ff.evaluate(m, xl, box, p)
    P = ff.pressure_tensor(ev, box)
    h = 1e-6

    def energy(l):
        b = stretched_box(m.box0, l)
        return ff.evaluate(m, x * b / m.box0, b, p).energy

    fd = -(energy(lam + h) - energy(lam - h)) / (2 * h)
    assert_allclose(m.volume * (P[2, 2] - 0.5 * (P[0, 0] + P[1, 1])) / lam, fd, rtol=1e-5)


class _DipolarCalled(AssertionError):
    pass


def _forbid_dipolar(monkeypatch):
    """Make every entry point of kernel.dipolar (the dispatch all electrostatics goes through)
    raise."""
    def boom(*a, **k):
        raise _DipolarCalled("dipolar electrostatics called")

    for name in ("dipolar", "field_z", "tune"):
        monkeypatch.setattr(dipolar, name, boom)


def test_zero_field_makes_no_dipolar_call_and_starts_stress_free(monkeypatch):
    _forbid_dipolar(monkeypatch)
    m = _model(E=0.0, delta=0.5)
    assert not m.electrostatics and m.el_method == "pme"   # N = 54: would take SPME
    tuner = ff.EwaldTuner(m)
    ev = ff.evaluate(m, m.positions0, m.box0, tuner.params(m.box0))
    assert ev.U_el == 0.0 and not ev.W_el.any()
    # rest lengths from the start: no force, no stress
    assert_allclose(ev.forces, 0.0, atol=1e-12 * m.chi * SIGMA)
    assert_allclose(ff.pressure_tensor(ev, m.box0), 0.0, atol=1e-12 * m.Y_MD)


@pytest.mark.parametrize("induction", [False, True])
def test_the_zero_field_guard_fires_at_nonzero_field(monkeypatch, induction):
    """The patched dispatch above is the one the force field uses: with E != 0 both the tuner and
    the evaluation (with and without induction) hit it."""
    m = _model(E=250e6, induction=induction)
    p = ff.EwaldTuner(m).params(m.box0)
    _forbid_dipolar(monkeypatch)
    with pytest.raises(_DipolarCalled):
        ff.EwaldTuner(m).params(m.box0)
    with pytest.raises(_DipolarCalled):
        ff.evaluate(m, m.positions0, m.box0, p)


def test_ewald_retuned_when_the_box_moves():
    m = _model()
    tuner = ff.EwaldTuner(m)
    p0 = tuner.params(m.box0)
    assert tuner.params(stretched_box(m.box0, 1.005)) is p0 and tuner.n_tunes == 1
    p1 = tuner.params(stretched_box(m.box0, 1.05))
    assert tuner.n_tunes == 2 and p1 is not p0
    # the accuracy parameter is used
    m2 = _model(accuracy=1e-7)
    p2 = ff.EwaldTuner(m2).params(m2.box0)
    assert p2.est_force_error < 0.01 * p0.est_force_error


def test_induction_forces_are_gradient_of_polarisation_energy():
    # with self-consistent dipoles the forces at fixed mu are the gradient of
    # U_dd(mu) + prefactor |mu - mu0|^2 / (2c) (the mu-derivative vanishes at self-consistency)
    m = _model("sc", boundary="tinfoil", Y=1e3, induction=True)
    x = _displaced(m, 0.3, seed=4)
    p = ff.EwaldTuner(m).params(m.box0)
    ev = ff.evaluate(m, x, m.box0, p)
    assert np.max(np.abs(ev.mu / m.mu - 1)) > 1e-4          # induction changed the dipoles
    h = 1e-4 * SIGMA
    for i, a in [(0, 2), (5, 0)]:
        xp, xm = x.copy(), x.copy()
        xp[i, a] += h
        xm[i, a] -= h
        fd = -(ff.evaluate(m, xp, m.box0, p).energy - ff.evaluate(m, xm, m.box0, p).energy) / (2 * h)
        assert_allclose(ev.forces[i, a], fd, rtol=1e-4, atol=1e-5 * np.abs(ev.forces).max())


def test_auto_electrostatics_picks_pme_and_agrees_with_plain_ewald():
    """The automatic choice (SPME from N = 50) must not change the physics: forces, U_el and the
    pressure anisotropy that sets the strain agree with plain Ewald within the requested accuracy."""
    from kernel.forcefield import EwaldTuner, build_model, evaluate
    st = lattice.make_structure("bcc", eta=0.0083, sigma=200e-9, n_cells=4, delta=0.2, seed=3)
    kw = dict(E=250e6, Y=0.1e6, eps_p=100.0, eps_m=2.0, boundary="vacuum-box", accuracy=1e-5)
    m_auto = build_model(st, **kw)
    m_ew = build_model(st, el_method="ewald", **kw)
    assert m_auto.el_method == "pme" and m_ew.el_method == "ewald"
    assert build_model(st, induction=True, **kw).el_method == "pme"   # by speed, as without
    p_auto = EwaldTuner(m_auto).params(st.box)
    assert isinstance(p_auto, dipolar.PMEParams)
    a = evaluate(m_auto, st.positions, st.box, p_auto)
    b = evaluate(m_ew, st.positions, st.box, EwaldTuner(m_ew).params(st.box))
    fs = 3 * m_ew.prefactor * m_ew.mu_rms ** 2 / (st.volume / st.n) ** (4 / 3)
    rms = np.sqrt(np.mean(np.sum((a.forces - b.forces) ** 2, axis=1)))
    assert rms < 2e-5 * fs
    u_scale = m_ew.prefactor * m_ew.mu_rms ** 2 / (st.volume / st.n)
    assert abs(a.U_el - b.U_el) / st.n < 1e-5 * u_scale
    an = lambda W: W[2, 2] - 0.5 * (W[0, 0] + W[1, 1])
    np.testing.assert_allclose(an(a.W_el), an(b.W_el), rtol=1e-3)


def test_induction_with_spme_agrees_with_plain_ewald():
    """Mutual induction through the SPME field: the self-consistent dipoles, forces, U_el (with
    the polarisation term) and the pressure anisotropy agree with plain-Ewald induction within
    the requested accuracy (a perturbed BCC at a strong coupling, 2 % induced change)."""
    st = lattice.make_structure("bcc", eta=0.05, sigma=SIGMA, n_cells=4, delta=0.2, seed=3)
    kw = dict(E=250e6, Y=0.1e6, eps_p=100.0, eps_m=2.0, boundary="vacuum-box", accuracy=1e-6,
              induction=True)
    m_pme, m_ew = ff.build_model(st, **kw), ff.build_model(st, el_method="ewald", **kw)
    assert m_pme.el_method == "pme"
    a = ff.evaluate(m_pme, st.positions, st.box, ff.EwaldTuner(m_pme).params(st.box))
    b = ff.evaluate(m_ew, st.positions, st.box, ff.EwaldTuner(m_ew).params(st.box))
    assert a.induction_info["converged"] and b.induction_info["converged"]
    assert b.induction_info["max_rel_change"] > 0.01
    assert_allclose(a.mu, b.mu, rtol=1e-6)
    fs = 3 * m_ew.prefactor * m_ew.mu_rms ** 2 / (st.volume / st.n) ** (4 / 3)
    assert np.sqrt(np.mean(np.sum((a.forces - b.forces) ** 2, axis=1))) < 2e-6 * fs
    u_scale = m_ew.prefactor * m_ew.mu_rms ** 2 / (st.volume / st.n)
    assert abs(a.U_el - b.U_el) / st.n < 1e-6 * u_scale
    an = lambda W: W[2, 2] - 0.5 * (W[0, 0] + W[1, 1])  # noqa: E731
    assert_allclose(an(a.W_el), an(b.W_el), rtol=1e-4)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_start_is_stress_free_at_zero_field(seed):
    """Springs at rest and no pair inside the core: zero forces and zero virial at E = 0."""
    from kernel import lattice
    from kernel.forcefield import build_model, evaluate
    st = lattice.make_structure("random", eta=0.0083, sigma=200e-9, n_particles=128, seed=seed)
    m = build_model(st, E=0.0, Y=0.1e6, eps_p=100.0, eps_m=2.0, boundary="vacuum-box")
    ev = evaluate(m, st.positions, st.box)
    assert ev.core_info.n_contacts == 0
    assert np.max(np.abs(ev.forces)) == 0.0 or np.max(np.abs(ev.forces)) < 1e-12 * m.chi * m.sigma
    assert np.max(np.abs(ev.W_core)) == 0.0
