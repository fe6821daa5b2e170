"""Polydisperse inclusions (``make_structure(polydispersity=p)``; the paper's Section 7, "First"):
checks derived independently of the code under test.

- Default: polydispersity absent, 0.0 and 0 give one model, bit for bit in every output; the
  per-particle branches fed R_i = sigma/2 give the monodisperse model (a second code path in the
  same process: bit for bit where the code promises it, else to bounds on rounding); a default
  task keeps its campaign key.
- Radii: mean and variance of ln R are ln(sigma/2) - 3 s^2/2 and s^2 = ln(1 + p^2) within the
  sampling error derived below; the volume fraction is eta to rounding; every pair is at least
  1.05 (R_i + R_j) apart (brute force over all pairs).
- Dipoles: mu_i = 4 pi eps0 R_i^3 beta E. The Ewald sums with these moments agree with the slow
  NumPy sums of ``kernel.direct``: the central cell of image blocks (Richardson-extrapolated) for
  the energy, the term-by-term real and reciprocal sums for energy, forces and virial, and the
  virial with -dE/dstrain. The error estimate (from mu_rms) still bounds the measured error.
- Core: a pair just outside R_i + R_j + w feels nothing, just inside it the closed form; the
  cell list equals a brute-force sum; forces = -grad E.
- Graded springs: the calibrated network's modulus is Y~, measured by L-BFGS relaxation (a
  second method); force = -grad E and virial = -dE/dstrain; the harmonic stiffness operator
  equals finite differences of the forces; the Newton Hessian's spring and core parts too.
- Linear response equals the quasi-static strain as E -> 0 on polydisperse random and lattice
  structures (the difference shrinks as E^2); its error estimate covers the measured Ewald error.
- Mutual induction with alpha_i ~ R_i^3: self-consistent, forces = -grad of the variational
  energy. The time-step bound is above the highest mass-weighted frequency.
"""
import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from kernel import core, dipolar, dipoles, direct, forcefield as ff, harmonic, lattice, linear
from kernel import springs
from kernel.constants import EPS0
from kernel.solvers import hessian, solve_quasistatic, stability
from kernel.solvers.newton import gap_scale
from kernel.space import minimum_image

SIGMA = 200e-9
ETA = 0.0083


def _brute_pairs(positions, box):
    """All minimum-image pair distances (i < j) and their indices, by NumPy broadcasting."""
    d = positions[:, None, :] - positions[None, :, :]
    d -= box * np.round(d / box)
    r = np.sqrt(np.sum(d * d, axis=-1))
    i, j = np.triu_indices(len(positions), k=1)
    return i, j, r[i, j], d[i, j]


def _model(s, *, E, Y=300.0, accuracy=1e-7, **kw):
    return ff.build_model(s, E=E, Y=Y, eps_p=100.0, eps_m=2.0, boundary="tinfoil",
                          accuracy=accuracy, **kw)


# ------------------------------------------------------------------------------ default path

EPS = np.finfo(float).eps
# The monodisperse cases: lattices plain, distorted and displaced, and a dense random packing.
MONO_CASES = {
    "sc": ("sc", dict(eta=0.0083, n_cells=3, ell=1.3, delta=0.3, seed=2)),
    "bcc": ("bcc", dict(eta=0.0083, n_cells=3, seed=1)),
    "fcc": ("fcc", dict(eta=0.02, n_cells=3, ell=0.8, delta=0.5, seed=5)),
    "random": ("random", dict(eta=0.05, n_particles=128, ell=1.2, seed=3)),
}


def _mono(name, **extra):
    kind, kw = MONO_CASES[name]
    return lattice.make_structure(kind, sigma=SIGMA, **kw, **extra)


def _one_contact(s, m):
    """The start displaced by 0.01 sigma noise, with the first bonded pair that can be pushed
    to 1.01 sigma (inside the core's skin) alone: springs, dipoles and core all act."""
    x0 = s.positions + np.random.default_rng(7).normal(scale=0.01 * SIGMA, size=s.positions.shape)
    for i, j in m.bonds:
        x = x0.copy()
        d = minimum_image(x[j] - x[i], s.box)
        x[j] = x[i] + d / np.linalg.norm(d) * 1.01 * SIGMA
        info = core.repulsion_with_info(x, s.box, params=m.core)[1]
        if info.n_contacts == 1 and info.n_overlaps == 0:
            return x
    raise AssertionError("no bonded pair can be pushed into the skin alone")


def _close(actual, desired, rtol, what):
    """Bit for bit when rtol is 0, else within rtol of the largest |desired| (sums of terms of
    both signs: the rounding of each element is relative to the terms, not to the element)."""
    if rtol == 0:
        assert_array_equal(actual, desired, err_msg=what)
    else:
        assert_allclose(actual, desired, rtol=rtol, atol=rtol * np.max(np.abs(desired)),
                        err_msg=what)


def _outputs(m, x, box, params):
    """Everything the model computes at x: energies, virials and forces of each term, the
    approximate Hessian, the time-step bound at x and at the start, the network response."""
    ev = ff.evaluate(m, x, box, params)
    sp = springs.springs(x, box, m.bonds, m.rest, chi=m.chi, weights=m.bond_weights)
    co = core.repulsion(x, box, params=m.core)
    el = dipolar.dipolar(x, m.mu, box, params=params, boundary=m.boundary, prefactor=m.prefactor)
    net = harmonic.network_response(m.positions0, m.box0, m.bonds, m.rest, weights=m.bond_weights)
    return {"U_spring": ev.U_spring, "W_spring": ev.W_spring, "F_spring": sp.forces,
            "U_core": ev.U_core, "W_core": ev.W_core, "F_core": co.forces,
            "U_el": ev.U_el, "W_el": ev.W_el, "F_el": el.forces,
            "forces": ev.forces, "hessian": hessian.approximate_hessian(m, x, box).toarray(),
            "omega": stability.stiffest_frequency(m, x, box)[0],
            "dt": stability.safe_time_step(m),
            "network": np.concatenate([[net.affine, net.modulus_per_chi],
                                       net.relaxation.ravel()])}


@pytest.mark.parametrize("name", MONO_CASES)
def test_explicit_zero_is_the_monodisperse_model(name):
    # polydispersity absent, 0.0 and 0: one code path, so bit for bit in everything
    s0 = _mono(name)
    assert not s0.polydisperse and np.all(s0.radii == 0.5 * SIGMA)
    models = {}
    for p in (None, 0.0, 0):
        s = s0 if p is None else _mono(name, polydispersity=p)
        for field in ("positions", "box", "sites", "radii"):
            assert_array_equal(getattr(s, field), getattr(s0, field), err_msg=field)
        models[p] = m = _model(s, E=250e6, Y=1e3)
        assert m.radii is None and m.bond_weights is None and m.core.radii is None
        assert isinstance(m.mass, float) and isinstance(m.alpha_p, float)
    ref = models[None]
    x = _one_contact(s0, ref)
    out = _outputs(ref, x, s0.box, ff.EwaldTuner(ref).params(s0.box))
    for p in (0.0, 0):
        m = models[p]
        for field in ("bonds", "rest", "chi", "Y_MD", "mu", "mass", "alpha_p"):
            assert_array_equal(getattr(m, field), getattr(ref, field), err_msg=field)
        assert m.core == ref.core
        got = _outputs(m, x, s0.box, ff.EwaldTuner(m).params(s0.box))
        for key, value in out.items():
            assert_array_equal(got[key], value, err_msg=key)


@pytest.mark.parametrize("name", MONO_CASES)
def test_per_particle_branches_with_equal_radii_are_the_monodisperse_model(name):
    """The polydisperse branches (taken when polydispersity > 0; they read only the radii) fed
    R_i = sigma/2 give the monodisperse model: a second code path in the same process.

    Bit for bit where the code promises it or runs the same arithmetic: the bonds; the weights
    (r^2 + r^2) / (2 r^2) = 1 exactly; springs with unit weights (``springs``' docstring) and a
    core with R_i = sigma/2 (``core``'s); chi where both paths relax the network (the same solve,
    weights None are ones). Elsewhere to rounding: mu, alpha_p and mass come from another product
    of the same factors (<= 6 roundings of eps/2 per path: 8 eps); chi of a perfect lattice is
    the affine closed form against the relaxed solve (a sum of M bond terms in another order,
    the relaxation zero by symmetry: 2 M eps); each term then to the relative difference of
    the parameter it is linear in (chi, mu^2, the core's F_c ~ mu^2 at E > 0) plus a few eps.
    """
    s0 = _mono(name)
    s1 = dataclasses.replace(s0, polydispersity=0.3, radii=np.full(s0.n, 0.5 * SIGMA))
    assert s1.polydisperse
    mono, poly = _model(s0, E=250e6, Y=1e3), _model(s1, E=250e6, Y=1e3)
    assert poly.radii is not None and np.shape(poly.mass) == (s0.n,)    # the other path
    assert_array_equal(poly.bonds, mono.bonds)
    assert_array_equal(poly.rest, mono.rest)
    assert_array_equal(poly.bond_weights, np.ones(len(mono.bonds)))
    r_chi = 0.0 if springs.needs_relaxation(s0) else 2 * len(mono.bonds) * EPS
    _close(poly.chi, mono.chi, r_chi, "chi")
    _close(poly.Y_MD, mono.Y_MD, r_chi, "Y_MD")
    r_mu = 8 * EPS
    for field in ("mu", "alpha_p", "mass"):
        _close(getattr(poly, field), np.broadcast_to(getattr(mono, field), (s0.n,)), r_mu, field)
    r_el = 2 * r_mu + 4 * EPS                 # quadratic in mu
    r_spring = r_chi + 4 * EPS if r_chi else 0.0      # linear in chi
    r_core = max(r_el, r_spring)              # F_c: the larger of 2 f_dip ~ mu^2 and chi sigma
    _close(poly.core.force_scale, mono.core.force_scale, r_core, "F_c")
    _close(poly.core.r_cut, mono.core.r_cut, 4 * EPS, "r_cut")
    # the core's own promise, at the same F_c: radii sigma/2 are no radii
    x = _one_contact(s0, mono)
    equal = dataclasses.replace(mono.core, radii=np.full(s0.n, 0.5 * SIGMA))
    (efv, info), (efv0, info0) = (core.repulsion_with_info(x, s0.box, params=c)
                                  for c in (equal, mono.core))
    assert efv.energy == efv0.energy and info == info0 and info.n_contacts == 1
    assert_array_equal(efv.forces, efv0.forces)
    assert_array_equal(efv.virial, efv0.virial)
    params = ff.EwaldTuner(mono).params(s0.box)
    assert ff.EwaldTuner(poly).params(s0.box) == params
    got, out = _outputs(poly, x, s0.box, params), _outputs(mono, x, s0.box, params)
    tol = {"spring": r_spring, "core": r_core, "el": r_el}
    for term, rtol in tol.items():
        for key in (f"U_{term}", f"W_{term}", f"F_{term}"):
            _close(got[key], out[key], rtol, key)
    scale = sum(np.abs(out[f"F_{t}"]).max() for t in tol)
    assert_allclose(got["forces"], out["forces"], rtol=0, atol=max(tol.values()) * scale)
    _close(got["hessian"], out["hessian"], max(tol.values()), "hessian")
    _close(got["network"], out["network"], 0.0, "network")
    _close(got["dt"], out["dt"], r_el + r_spring + r_mu, "dt")       # springs, dipoles / mass
    # omega at x: the core's stiffness ~ h^-(n+2) at the pair's gap h = r - sigma, with r
    # rounded relative to the coordinates (<= 2 eps max|x|) by the two paths' distance loops
    gap = core.repulsion_with_info(x, s0.box, params=mono.core)[1].min_gap
    r_omega = (mono.core.exponent + 2) * 4 * EPS * float(np.abs(x).max()) / gap + r_core + r_mu
    _close(got["omega"], out["omega"], r_omega, "omega")


def test_campaign_key_unchanged_at_the_default():
    from pipeline.campaign import parse_campaign
    from pipeline.campaign.expand import expand
    base = "scene: strain\nname: k\nparams:\n  lattice: random\n  N: 64\n"
    (plain,) = expand(parse_campaign(base))
    (zero,) = expand(parse_campaign(base + "  polydispersity: 0\n"))
    (some,) = expand(parse_campaign(base + "  polydispersity: 0.2\n"))
    assert zero.key == plain.key and some.key != plain.key


@pytest.mark.parametrize("bad", [-0.1, 0.51, float("nan"), "0.2"])
def test_polydispersity_out_of_range_is_refused(bad):
    with pytest.raises(ValueError, match="polydispersity"):
        lattice.make_structure("sc", eta=ETA, n_cells=3, polydispersity=bad)


def test_campaign_refuses_polydispersity_above_half():
    from pipeline.campaign import parse_campaign
    from pipeline.errors import CampaignError
    with pytest.raises(CampaignError, match="polydispersity"):
        parse_campaign("scene: strain\nname: k\nparams:\n  polydispersity: 0.6\n")


# ------------------------------------------------------------------------------ radii

def _ln_mean_sd(s2, n):
    """Sampling sd of mean(ln R) after the per-sample scaling mean(R^3) = (sigma/2)^3.

    ln R_i = s z_i + ln(sigma/2) - ln(mean_j exp(3 s z_j)) / 3; with u = exp(3 s z - 9 s^2/2) - 1
    (mean 0, variance e^(9 s^2) - 1, Cov(z, u) = 3 s by Stein's lemma) the error of mean(ln R)
    is mean(s z - u/3) to first order, of variance ((e^(9 s^2) - 1)/9 - s^2) / n."""
    return math.sqrt(((math.exp(9.0 * s2) - 1.0) / 9.0 - s2) / n)


@pytest.mark.parametrize("p", [0.1, 0.3, 0.5])
def test_lognormal_radii_have_the_requested_statistics(p):
    n = 200_000
    r = lattice.lognormal_radii(n, sigma=SIGMA, polydispersity=p, rng=np.random.default_rng(5))
    s2 = math.log1p(p * p)
    ln = np.log(r)
    assert abs(ln.mean() - (math.log(0.5 * SIGMA) - 1.5 * s2)) < 5 * _ln_mean_sd(s2, n)
    assert abs(ln.var(ddof=1) - s2) < 5 * s2 * math.sqrt(2.0 / (n - 1))
    assert_allclose(np.mean(r ** 3), (0.5 * SIGMA) ** 3, rtol=1e-13)
    # relative standard deviation of R: p for the population (sd of the estimate ~ 2p/sqrt(n))
    assert abs(r.std() / r.mean() - p) < 5 * 2 * p / math.sqrt(n)


@pytest.mark.parametrize("kind,kw", [("random", {"n_particles": 3000}),
                                     ("bcc", {"n_cells": 8}),
                                     ("fcc", {"n_cells": 6, "delta": 0.5, "ell": 1.4})])
def test_structures_hold_eta_and_lognormal_radii(kind, kw):
    p = 0.4
    s = lattice.make_structure(kind, eta=ETA, polydispersity=p, seed=9, **kw)
    n = s.n
    assert s.polydisperse and s.radii.shape == (n,)
    volume = np.sum(math.pi / 6.0 * (2.0 * s.radii) ** 3)
    assert_allclose(volume / np.prod(s.box), ETA, rtol=1e-13)
    s2 = math.log1p(p * p)
    ln = np.log(s.radii)
    assert abs(ln.mean() - (math.log(0.5 * SIGMA) - 1.5 * s2)) < 5 * _ln_mean_sd(s2, n)
    assert abs(ln.var(ddof=1) - s2) < 5 * s2 * math.sqrt(2.0 / (n - 1))
    # the same box as the monodisperse structure
    assert_array_equal(s.box, lattice.make_structure(kind, eta=ETA, seed=9, **kw).box)


def test_radii_are_seeded_and_independent_of_the_displacements():
    a = lattice.make_structure("bcc", eta=ETA, n_cells=4, polydispersity=0.3, seed=3)
    b = lattice.make_structure("bcc", eta=ETA, n_cells=4, polydispersity=0.3, seed=3, delta=0.5)
    c = lattice.make_structure("bcc", eta=ETA, n_cells=4, polydispersity=0.3, seed=4)
    assert_array_equal(a.radii, b.radii)
    assert not np.array_equal(a.radii, c.radii)
    assert_array_equal(lattice.make_structure("bcc", eta=ETA, n_cells=4, polydispersity=0.3,
                                              seed=3).radii, a.radii)


@pytest.mark.parametrize("kind,kw", [("random", {"n_particles": 400, "eta": 0.1}),
                                     ("sc", {"n_cells": 5, "eta": 0.05, "delta": 0.6}),
                                     ("fcc", {"n_cells": 3, "eta": 0.02})])
def test_every_pair_starts_beyond_its_contact_gap(kind, kw):
    s = lattice.make_structure(kind, polydispersity=0.5, seed=2, **kw)
    i, j, r, _ = _brute_pairs(np.asarray(s.positions), np.asarray(s.box))
    ratio = r / (s.radii[i] + s.radii[j])
    assert ratio.min() >= lattice.CONTACT_GAP
    # closest_contact looks at pairs within CONTACT_GAP times the largest contact distance
    near = r < lattice.CONTACT_GAP * np.sort(s.radii)[-2:].sum()
    expected = ratio[near].min() if np.any(near) else math.inf
    assert lattice.closest_contact(s.positions, s.box, s.radii)[0] == pytest.approx(expected)
    if kind == "random":
        assert ratio.min() < 1.2     # the rule is what keeps the pairs apart, not the spacing


def test_random_insertion_uses_the_pair_contact_not_sigma():
    # dense random packing: with sigma as every pair's contact, large pairs would overlap
    s = lattice.make_structure("random", eta=0.15, n_particles=300, polydispersity=0.5, seed=1)
    i, j, r, _ = _brute_pairs(np.asarray(s.positions), np.asarray(s.box))
    assert np.any(r < 1.05 * SIGMA)          # small pairs closer than the nominal rule
    assert np.all(r >= 1.05 * (s.radii[i] + s.radii[j]))


def test_lattice_with_overlapping_radii_is_refused():
    with pytest.raises(ValueError, match="contact distance"):
        lattice.make_structure("fcc", eta=0.3, n_cells=3, polydispersity=0.5, seed=0)


# ------------------------------------------------------------------------------ dipoles

def test_dipoles_masses_scale_with_the_particle_volume():
    s = lattice.make_structure("random", eta=ETA, n_particles=64, polydispersity=0.5, seed=1)
    E = 1e8
    m = _model(s, E=E, density=5000.0)
    beta = (100.0 - 2.0) / (100.0 + 4.0)
    assert_allclose(m.mu, 4 * math.pi * EPS0 * s.radii ** 3 * beta * E, rtol=1e-13)
    assert_allclose(m.alpha_p, 4 * math.pi * EPS0 * s.radii ** 3 * beta, rtol=1e-13)
    assert_allclose(m.mass, 5000.0 * 4 * math.pi / 3 * s.radii ** 3, rtol=1e-13)
    # the total dipole (the polarisation) is the monodisperse one: mean R^3 = (sigma/2)^3
    mono = _model(lattice.make_structure("random", eta=ETA, n_particles=64, seed=1), E=E)
    assert_allclose(np.sum(m.mu), np.sum(mono.mu), rtol=1e-12)


@pytest.fixture(scope="module")
def poly_dipoles():
    """8 polydisperse dipoles (p = 0.5: moments spread over a factor ~30) in their box [SI]."""
    s = lattice.make_structure("random", eta=0.02, n_particles=8, polydispersity=0.5, seed=4)
    mu, _ = dipoles.structure_dipoles(s, E=1e8, eps_p=100.0, eps_m=2.0)
    assert mu.max() / mu.min() > 5.0
    return np.array(s.positions), mu, np.array(s.box), dipoles.prefactor(2.0)


def test_ewald_energy_with_per_particle_moments_against_image_blocks(poly_dipoles):
    pos, mu, box, pref = poly_dipoles
    p = dipolar.tune(box, len(mu), float(np.sqrt(np.mean(mu ** 2))), accuracy=1e-10,
                     prefactor=pref, method="ewald")
    ref = dipolar.dipolar(pos, mu, box, params=p, boundary="vacuum-box-center",
                          prefactor=pref).energy
    Ks = np.array([4, 6, 8, 10])
    e = np.array([direct.central_cell_energy(pos, mu, box, K=int(K), prefactor=pref)
                  for K in Ks])
    A = np.vstack([np.ones_like(Ks, float), Ks ** -2.0, Ks ** -4.0]).T
    e_inf = np.linalg.lstsq(A, e, rcond=None)[0][0]
    scale = abs(ref) + pref * np.sum(mu ** 2) / np.prod(box)
    assert abs(e_inf - ref) < 2e-4 * scale
    assert abs(e_inf - ref) < 0.05 * abs(e[-1] - ref)
    # a mean moment would not do: the energy of the same positions with mu_rms everywhere
    rms = np.full_like(mu, np.sqrt(np.mean(mu ** 2)))
    other = dipolar.dipolar(pos, rms, box, params=p, boundary="vacuum-box-center",
                            prefactor=pref).energy
    assert abs(other - ref) > 100 * abs(e_inf - ref)


@pytest.mark.parametrize("method", ["ewald", "pme"])
def test_ewald_terms_with_per_particle_moments_against_direct_sums(poly_dipoles, method):
    pos, mu, box, pref = poly_dipoles
    n = len(mu)
    p = dipolar.tune(box, n, float(np.sqrt(np.mean(mu ** 2))), accuracy=1e-9, prefactor=pref,
                     method=method)
    real_ref, _ = direct.ewald_real_pairs(pos, mu, box, alpha=p.alpha, r_cut=p.r_cut,
                                          prefactor=pref)
    # reciprocal reference: every k with exp(-k^2 / 4 alpha^2) > 1e-16 (k < 12 alpha)
    k_ref = tuple(int(k) for k in np.ceil(12.0 * p.alpha * box / (2 * math.pi)))
    e_k, f_k, _ = direct.ewald_kspace(pos, mu, box, alpha=p.alpha, k_max=k_ref, prefactor=pref)
    self_e = -pref * 2 * p.alpha ** 3 / (3 * math.sqrt(math.pi)) * np.sum(mu ** 2)
    got = dipolar.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=pref)
    f_scale = np.abs(real_ref.forces + f_k).max()
    assert_allclose(got.energy, real_ref.energy + e_k + self_e,
                    rtol=1e-6, atol=1e-7 * pref * np.sum(mu ** 2) / np.prod(box))
    assert_allclose(got.forces, real_ref.forces + f_k, atol=1e-5 * f_scale)


def test_dipolar_virial_with_per_particle_moments_is_minus_strain_derivative(poly_dipoles):
    pos, mu, box, pref = poly_dipoles
    p = dipolar.tune(box, len(mu), float(np.sqrt(np.mean(mu ** 2))), accuracy=1e-10,
                     prefactor=pref, method="ewald")
    w = dipolar.dipolar(pos, mu, box, params=p, boundary="vacuum-box", prefactor=pref).virial
    h = 1e-6
    for a in range(3):
        fp, fm = np.ones(3), np.ones(3)
        fp[a] += h
        fm[a] -= h
        ep = dipolar.dipolar(pos * fp, mu, box * fp, params=p, boundary="vacuum-box",
                             prefactor=pref).energy
        em = dipolar.dipolar(pos * fm, mu, box * fm, params=p, boundary="vacuum-box",
                             prefactor=pref).energy
        assert_allclose(w[a, a], -(ep - em) / (2 * h), rtol=1e-5, atol=1e-8 * np.abs(w).max())


def test_error_estimate_holds_for_per_particle_moments():
    """With moment_spread the estimate covers SPME's self-aliasing error of unequal moments
    (without it SPME measured 1.3-3.6 times its target here: estimates.moment_spread)."""
    s = lattice.make_structure("random", eta=ETA, n_particles=200, polydispersity=0.5, seed=6)
    mu, _ = dipoles.structure_dipoles(s, E=1e8, eps_p=100.0, eps_m=2.0)
    pos, box, pref = np.array(s.positions), np.array(s.box), dipoles.prefactor(2.0)
    mu_rms = float(np.sqrt(np.mean(mu ** 2)))
    ref = dataclasses.replace(dipolar.tune(box, s.n, mu_rms, accuracy=1e-11, prefactor=pref,
                                           method="ewald"), exact=True)
    f_ref = dipolar.dipolar(pos, mu, box, params=ref, boundary="tinfoil", prefactor=pref).forces
    fs = dipolar.force_scale(box, s.n, mu_rms, prefactor=pref)
    for method in ("ewald", "pme"):
        for acc in (1e-3, 1e-5):
            p = dipolar.tune(box, s.n, mu_rms, accuracy=acc, prefactor=pref, method=method,
                             spread=dipolar.moment_spread(mu))
            f = dipolar.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=pref).forces
            meas = float(np.sqrt(np.mean(np.sum((f - f_ref) ** 2, axis=1))))
            assert meas <= acc * fs, (method, acc, meas / fs)
            assert meas / 2 <= p.est_force_error
    assert dipolar.moment_spread(mu) > 2.0
    assert dipolar.moment_spread(np.full(5, 3.7e-20)) == 1.0


# ------------------------------------------------------------------------------ core

def _pair_core(R1, R2, r, *, skin=0.02, fc=1e-9):
    params = core.CoreParams(sigma=SIGMA, force_scale=fc, skin=skin, radii=np.array([R1, R2]))
    box = np.full(3, 40 * SIGMA)
    pos = np.array([[10 * SIGMA, 10 * SIGMA, 10 * SIGMA], [10 * SIGMA, 10 * SIGMA, 10 * SIGMA + r]])
    return core.repulsion_with_info(pos, box, params=params), params


@pytest.mark.parametrize("R1,R2", [(0.3 * SIGMA, 0.35 * SIGMA), (0.9 * SIGMA, 1.4 * SIGMA),
                                   (0.2 * SIGMA, 1.6 * SIGMA)])
def test_core_acts_at_the_sum_of_the_radii(R1, R2):
    w = 0.02 * SIGMA
    contact = R1 + R2
    (efv, info), params = _pair_core(R1, R2, (contact + w) * (1 + 1e-9))
    assert efv.energy == 0.0 and np.all(efv.forces == 0.0) and info.n_contacts == 0
    h = 0.5 * w
    (efv, info), params = _pair_core(R1, R2, contact + h)
    # closed form (module docstring): f = F_c ((w/h)^13 - 1), U = F_c w/12 ((w/h)^12 - 1 - 12 (1 - h/w))
    f = 1e-9 * (2.0 ** 13 - 1.0)
    assert_allclose(efv.forces[1], [0.0, 0.0, f], rtol=1e-9, atol=1e-12 * f)
    assert_allclose(efv.forces[0], [0.0, 0.0, -f], rtol=1e-9, atol=1e-12 * f)
    assert_allclose(efv.energy, 1e-9 * w / 12 * (2.0 ** 12 - 1 - 6), rtol=1e-9)
    assert_allclose(efv.virial[2, 2], (contact + h) * f, rtol=1e-9)
    assert info.n_contacts == 1 and info.n_overlaps == 0
    assert_allclose([info.min_gap, info.max_force], [h, f], rtol=1e-9)
    (efv, info), _ = _pair_core(R1, R2, contact * (1 - 1e-9))
    assert np.isinf(efv.energy) and info.n_overlaps == 1


def test_core_cell_list_equals_brute_force_and_forces_are_gradient():
    rng = np.random.default_rng(8)
    box = np.array([9.0, 10.0, 11.0]) * SIGMA
    # centres on a loose grid (3 sigma apart), each with a partner inside its own skin
    g = np.stack(np.meshgrid(np.arange(3), np.arange(3), np.arange(3), indexing="ij"), -1)
    centres = (g.reshape(-1, 3) + 0.5) * (box / 3)
    n = 2 * len(centres)
    radii = 0.5 * SIGMA * np.exp(0.3 * rng.normal(size=n)).clip(0.6, 1.6)
    pos = np.empty((n, 3))
    pos[0::2] = centres
    d = rng.normal(size=(len(centres), 3))
    gap = 0.02 * SIGMA * rng.uniform(0.3, 0.9, len(centres))
    pos[1::2] = centres + d / np.linalg.norm(d, axis=1)[:, None] * (
        radii[0::2] + radii[1::2] + gap)[:, None]
    pos = np.mod(pos, box)
    params = core.CoreParams(sigma=SIGMA, force_scale=1e-9, skin=0.02, radii=radii)
    ii, jj, r, d = _brute_pairs(pos, box)
    contact = radii[ii] + radii[jj]
    inside = r < contact + 0.02 * SIGMA
    assert inside.sum() == len(centres) and np.all(r[inside] > contact[inside])
    e = core.pair_energy(r[inside], params=params, contact=contact[inside])
    f = core.pair_force(r[inside], params=params, contact=contact[inside])
    forces = np.zeros_like(pos)
    np.add.at(forces, ii[inside], (f / r[inside])[:, None] * d[inside])
    np.add.at(forces, jj[inside], -(f / r[inside])[:, None] * d[inside])
    efv, info = core.repulsion_with_info(pos, box, params=params)
    assert info.n_contacts == inside.sum()
    assert_allclose(efv.energy, e.sum(), rtol=1e-12)
    assert_allclose(efv.forces, forces, rtol=1e-10, atol=1e-12 * np.abs(forces).max())
    hstep = 1e-7 * SIGMA
    for k in (int(ii[inside][0]), int(jj[inside][3])):
        for a in range(3):
            pp, pm = pos.copy(), pos.copy()
            pp[k, a] += hstep
            pm[k, a] -= hstep
            fd = -(core.repulsion(pp, box, params=params).energy
                   - core.repulsion(pm, box, params=params).energy) / (2 * hstep)
            assert_allclose(efv.forces[k, a], fd, rtol=1e-5, atol=1e-7 * np.abs(efv.forces).max())
    assert not core.outside_range(pos, box, params=params)
    far = np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.5]]) * box
    assert core.outside_range(far, box, params=dataclasses.replace(params, radii=radii[:2]))


def test_gap_scale_uses_the_pair_contact():
    radii = np.array([0.3, 0.9]) * SIGMA
    box = np.full(3, 20 * SIGMA)
    gap = 0.1 * SIGMA
    x = np.array([[5.0, 5.0, 5.0], [5.0, 5.0, 5.0]]) * SIGMA
    x[1, 2] += radii.sum() + gap
    dx = np.zeros_like(x)
    dx[1, 2] = -0.8 * gap                 # would leave 0.2 of the gap: halve to keep >= 1/2
    assert gap_scale(x, dx, box, SIGMA, 2 * SIGMA, radii=radii) == 0.5
    # with sigma as contact the pair would count as overlapping already, and never stop
    assert gap_scale(x, dx, box, SIGMA, 2 * SIGMA) == 1.0


# ------------------------------------------------------------------------------ graded springs

@pytest.fixture(scope="module")
def graded():
    s = lattice.make_structure("random", eta=ETA, n_particles=120, polydispersity=0.5, seed=3)
    bonds, rest = springs.bond_network(s)
    weights = springs.bond_weights(s, bonds)
    return s, bonds, rest, weights


def test_bond_weight_is_the_mean_surface(graded):
    s, bonds, rest, weights = graded
    # one bond stretched by h: energy chi w (h^2 / 2) with w from the two radii
    i, j = bonds[5]
    x = np.array(s.positions)
    d = minimum_image(x[j] - x[i], s.box)
    h = 0.01 * SIGMA
    x[j] += d / np.linalg.norm(d) * h
    surface = lambda R: 4 * math.pi * R ** 2
    w = (surface(s.radii[i]) + surface(s.radii[j])) / (2 * surface(0.5 * SIGMA))
    energy = springs.springs(x, s.box, bonds, rest, chi=2.0, weights=weights).energy
    # the other bonds of j change length too: subtract them with the unit-weight law
    others = [b for b in range(len(bonds)) if b != 5 and j in bonds[b]]
    e_others = sum(springs.springs(x, s.box, bonds[[b]], rest[[b]], chi=2.0,
                                   weights=weights[[b]]).energy for b in others)
    assert_allclose(energy - e_others, 0.5 * 2.0 * w * h ** 2, rtol=1e-6)
    assert weights.min() < 0.5 < 2.0 < weights.max()


def test_graded_calibration_gives_Y_tilde_by_lbfgs_relaxation(graded):
    s, bonds, rest, weights = graded
    m = _model(s, E=0.0, Y=1e5)
    assert_array_equal(m.bond_weights, weights)
    # a second method: minimise the full graded spring energy at +-eps (scipy L-BFGS)
    y = springs.relaxed_modulus(s.positions, s.box, bonds, rest, chi=m.chi, strain=1e-3,
                                weights=weights)
    assert_allclose(y, m.Y_target, rtol=1e-4)
    # the weights matter: the same chi on an ungraded network gives another modulus
    y_plain = springs.network_modulus(s.positions, s.box, bonds, rest, chi=m.chi, relax=True)
    assert abs(y_plain / m.Y_target - 1) > 0.05


def test_graded_lattice_is_calibrated_with_relaxation():
    s = lattice.make_structure("bcc", eta=ETA, n_cells=3, polydispersity=0.3, seed=2)
    assert springs.needs_relaxation(s)
    m = _model(s, E=0.0, Y=1e5)
    y = springs.relaxed_modulus(s.positions, s.box, m.bonds, m.rest, chi=m.chi,
                                weights=m.bond_weights)
    assert_allclose(y, m.Y_target, rtol=1e-4)
    y_aff = springs.network_modulus(s.positions, s.box, m.bonds, m.rest, chi=m.chi,
                                    relax=False, weights=m.bond_weights)
    assert y_aff > 1.001 * m.Y_target        # graded: the affine path is not the equilibrium


@pytest.mark.parametrize("law", ["hookean", "fene"])
def test_graded_forces_and_virial_are_energy_derivatives(graded, law):
    s, bonds, rest, weights = graded
    rng = np.random.default_rng(1)
    pos = np.array(s.positions) + 0.05 * SIGMA * rng.normal(size=s.positions.shape)
    box = np.array(s.box)
    kw = dict(chi=1e-3, law=law, weights=weights)
    efv = springs.springs(pos, box, bonds, rest, **kw)
    h = 1e-4 * SIGMA
    for i in (0, 17, 63):
        for a in range(3):
            p, m = pos.copy(), pos.copy()
            p[i, a] += h
            m[i, a] -= h
            fd = -(springs.springs(p, box, bonds, rest, **kw).energy
                   - springs.springs(m, box, bonds, rest, **kw).energy) / (2 * h)
            assert_allclose(efv.forces[i, a], fd, rtol=1e-6, atol=1e-8 * np.abs(efv.forces).max())
    e = 1e-6

    def energy(f):
        return springs.springs(pos * f, box * f, bonds, rest, **kw).energy

    for a in range(3):
        fp, fm = np.ones(3), np.ones(3)
        fp[a] += e
        fm[a] -= e
        assert_allclose(efv.virial[a, a], -(energy(fp) - energy(fm)) / (2 * e), rtol=1e-6,
                        atol=1e-9 * np.abs(efv.virial).max())


def test_harmonic_operator_with_weights_equals_force_differences(graded):
    s, bonds, rest, weights = graded
    net = harmonic.network_response(s.positions, s.box, bonds, rest, weights=weights)
    v = np.random.default_rng(2).normal(size=s.positions.shape)
    h = 1e-6 * SIGMA
    fp = springs.springs(s.positions + h * v, s.box, bonds, rest, chi=1.0, weights=weights).forces
    fm = springs.springs(s.positions - h * v, s.box, bonds, rest, chi=1.0, weights=weights).forces
    assert_allclose(net.apply(v), -(fp - fm) / (2 * h), rtol=1e-6, atol=1e-8)
    plain = harmonic.network_response(s.positions, s.box, bonds, rest)
    assert abs(net.modulus_per_chi / plain.modulus_per_chi - 1) > 0.05


def _fd_hessian(m, x, box, params, h):
    """Dense Hessian [N/m] of the model's energy at x by central differences of its forces."""
    H = np.empty((x.size, x.size))
    for k in range(x.size):
        xp, xm = x.copy().reshape(-1), x.copy().reshape(-1)
        xp[k] += h
        xm[k] -= h
        H[:, k] = -(ff.evaluate(m, xp.reshape(-1, 3), box, params).forces
                    - ff.evaluate(m, xm.reshape(-1, 3), box, params).forces).reshape(-1) / (2 * h)
    return H


def test_newton_hessian_spring_and_core_parts_against_finite_differences():
    s = lattice.make_structure("random", eta=0.02, n_particles=64, polydispersity=0.5, seed=5)
    m = _model(s, E=0.0, Y=1e3)
    x = np.array(s.positions)
    # a bonded pair pushed to half the skin beyond its own contact distance
    i, j = m.bonds[0]
    d = minimum_image(x[j] - x[i], s.box)
    x[j] = x[i] + d / np.linalg.norm(d) * (s.radii[i] + s.radii[j] + 0.01 * SIGMA)
    x += 1e-3 * SIGMA * np.random.default_rng(3).normal(size=x.shape)
    ev = ff.evaluate(m, x, s.box)
    assert ev.core_info.n_contacts >= 1 and ev.core_info.n_overlaps == 0
    H = hessian.approximate_hessian(m, x, s.box).toarray()
    fd = _fd_hessian(m, x, s.box, None, 1e-7 * SIGMA)
    assert_allclose(H, fd, rtol=1e-5, atol=1e-6 * np.abs(H).max())


def test_time_step_bound_covers_the_highest_mass_weighted_frequency():
    s = lattice.make_structure("random", eta=0.02, n_particles=64, polydispersity=0.5, seed=5)
    m = _model(s, E=2e8, Y=1e3, accuracy=1e-8)
    x = np.array(s.positions)
    H = _fd_hessian(m, x, s.box, ff.EwaldTuner(m).params(s.box), 1e-6 * SIGMA)
    inv = 1.0 / np.sqrt(np.repeat(m.mass, 3))
    w2 = np.linalg.eigvalsh(0.5 * (H + H.T) * inv[:, None] * inv[None, :]).max()
    omega, parts = stability.stiffest_frequency(m, x, s.box)
    assert math.sqrt(w2) <= omega
    assert omega < 10 * math.sqrt(w2)        # a bound, not a wild one


def test_lattice_bloch_check_refuses_unequal_particles():
    def no_calls(x):
        raise AssertionError("no force call for unequal particles")

    s = lattice.make_structure("sc", eta=ETA, n_cells=3, polydispersity=0.2, seed=1)
    assert stability.lattice_lowest_curvature(no_calls, s.positions, None, s.box, sigma=SIGMA,
                                              radii=s.radii) is None


# ------------------------------------------------------------------------------ induction

def test_induction_with_per_particle_polarisabilities():
    s = lattice.make_structure("random", eta=0.02, n_particles=64, polydispersity=0.5, seed=2)
    m = _model(s, E=2e8, Y=1e3, accuracy=1e-9, induction=True)
    assert np.shape(m.alpha_p) == (s.n,)
    params = ff.EwaldTuner(m).params(s.box)
    x = np.array(s.positions)
    ev = ff.evaluate(m, x, s.box, params)
    c = m.alpha_p / (4 * math.pi * EPS0)
    g = dipolar.field_z(x, ev.mu, s.box, params=params, boundary=m.boundary)
    assert_allclose(ev.mu, m.mu + c * g, rtol=1e-9)
    assert np.max(np.abs(ev.mu / m.mu - 1)) > 1e-4       # induction does something here
    # forces = -grad of the variational energy (U_el includes the polarisation term)
    h = 1e-5 * SIGMA
    for i, a in ((0, 2), (7, 0), (21, 1)):
        xp, xm = x.copy(), x.copy()
        xp[i, a] += h
        xm[i, a] -= h
        fd = -(ff.evaluate(m, xp, s.box, params).energy
               - ff.evaluate(m, xm, s.box, params).energy) / (2 * h)
        assert_allclose(ev.forces[i, a], fd, rtol=1e-5, atol=1e-6 * np.abs(ev.forces).max())


# ------------------------------------------------------------------------------ strain

@pytest.mark.parametrize("kind,kw,E1", [("random", {"n_particles": 128, "seed": 2}, 1e6),
                                        ("bcc", {"n_cells": 3, "seed": 1}, 2.5e6)])
def test_linear_response_equals_quasistatic_as_the_field_vanishes(kind, kw, E1):
    s = lattice.make_structure(kind, eta=ETA, polydispersity=0.3, **kw)
    rel = []
    for E in (E1, 2 * E1):
        m = _model(s, E=E)
        lin = linear.linear_strain(m)
        qs = solve_quasistatic(m, strain_tol=1e-3 * abs(lin.strain))
        assert qs.status == "converged", qs.message
        rel.append(qs.strain / lin.strain - 1.0)
    assert abs(rel[0]) < 0.01
    assert 3.0 < rel[1] / rel[0] < 5.0           # the next order is E^2 relative


def test_linear_strain_error_estimate_covers_the_ewald_error_of_unequal_moments():
    # the estimate's factors were measured on equal moments (kernel.linear); p = 0.5 measured
    # 0.01-0.17 of the estimate for random N = 128, 512, BCC and displaced FCC
    s = lattice.make_structure("random", eta=ETA, n_particles=128, polydispersity=0.5, seed=2)
    ref = linear.linear_strain(_model(s, E=1e8, Y=1e5, accuracy=1e-8))
    for acc in (1e-3, 1e-4):
        r = linear.linear_strain(_model(s, E=1e8, Y=1e5, accuracy=acc))
        assert abs(r.strain_frozen - ref.strain_frozen) <= r.strain_frozen_err
        assert abs(r.strain_relaxation - ref.strain_relaxation) <= r.strain_relaxation_err
        assert abs(r.strain - ref.strain) <= r.strain_err


def test_energy_scene_uses_per_particle_moments():
    from pipeline.scenes import registry as scenes
    from pipeline.campaign import defaults
    from pipeline.campaign.expand import resolve_size
    p = resolve_size({**defaults("energy"), "lattice": "random", "N": 64, "polydispersity": 0.4,
                      "seed": 3})
    out = scenes.SCENES["energy"].run(p)["outputs"]
    s = lattice.make_structure("random", eta=ETA, n_particles=64, polydispersity=0.4, seed=3)
    beta = (100.0 - 2.0) / (100.0 + 4.0)
    mu = 4 * math.pi * EPS0 * s.radii ** 3 * beta * p["E"]
    assert_allclose(out["mu"], np.sqrt(np.mean(mu ** 2)), rtol=1e-12)
    mono = scenes.SCENES["energy"].run({**p, "polydispersity": 0.0})["outputs"]
    assert mono["mu"] < out["mu"] and mono["U_el"] != out["U_el"]
