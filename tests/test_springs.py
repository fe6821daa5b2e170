"""Tests of kernel.springs: bond network, energy/forces/virial, network modulus and calibration."""
import math

import numpy as np
import pytest
import scipy.sparse as sp
from numpy.testing import assert_allclose
from scipy.sparse.linalg import spsolve

from kernel import lattice, springs, theory

SIGMA = 200e-9
ETA = 0.0083


def _structure(kind, **kw):
    if kind == "random":
        kw.setdefault("n_particles", 300)
    else:
        kw.setdefault("n_cells", 3)
    return lattice.make_structure(kind, eta=kw.pop("eta", ETA), sigma=SIGMA, **kw)


def _min_image(d, box):
    return d - box * np.round(d / box)


# ---------------------------------------------------------------------------------------------
# Bond network

# Expected shells (count per particle, length / r_p). The paper (Section 4) prints the SC second
# shell as "r_p sqrt 2" but counts 8 neighbours: 8 is the number of body diagonals, at sqrt(3) r_p
# (the 12 face diagonals would be at sqrt 2), so the SC network is 6 at r_p + 8 at sqrt(3) r_p.
# Likewise the paper prints the BCC first shell at "r_p sqrt(3/2)" and the FCC shell at
# "r_p sqrt 2"; the 8 BCC nearest neighbours are at (sqrt 3 / 2) r_p and the 12 FCC ones at
# r_p / sqrt 2 (with r_p the cubic lattice constant), which is what is built and checked here.
SHELLS = {
    "sc": {1.0: 6, math.sqrt(3): 8},
    "bcc": {math.sqrt(3) / 2: 8, 1.0: 6},
    "fcc": {1 / math.sqrt(2): 12},
}


@pytest.mark.parametrize("kind", ["sc", "bcc", "fcc"])
@pytest.mark.parametrize("n_cells", [3, 4])
def test_lattice_bond_counts_and_shells(kind, n_cells):
    s = _structure(kind, n_cells=n_cells)
    bonds, rest = springs.bond_network(s)
    assert bonds.dtype == np.int64 and bonds.shape[1] == 2
    assert np.all(bonds[:, 0] < bonds[:, 1])
    assert len(np.unique(bonds, axis=0)) == len(bonds)
    per = springs.bonds_per_particle(bonds, s.n)
    n_b = sum(SHELLS[kind].values())
    assert np.all(per == n_b)           # SC 14, BCC 14, FCC 12 exactly
    assert len(bonds) == s.n * n_b // 2
    r_p = lattice.lattice_constant(kind, eta=ETA, sigma=SIGMA)
    # Shell membership per particle, from rest lengths.
    for length, count in SHELLS[kind].items():
        in_shell = np.isclose(rest, length * r_p, rtol=1e-12)
        assert_allclose(springs.bonds_per_particle(bonds[in_shell], s.n), count, rtol=0)
    assert np.all(np.any([np.isclose(rest, L * r_p, rtol=1e-12) for L in SHELLS[kind]], axis=0))
    # Rest lengths are the minimum-image distances of the bonded pairs.
    d = _min_image(s.positions[bonds[:, 0]] - s.positions[bonds[:, 1]], s.box)
    assert_allclose(np.linalg.norm(d, axis=1), rest, rtol=1e-13)


def test_distorted_lattice_keeps_topology():
    # SC at ell = 1.6: the 6 nearest split into 4 at a and 2 at c; the topology stays that of
    # the undistorted lattice (same bonded pairs), the rest lengths follow the distortion.
    s0 = _structure("sc")
    s1 = _structure("sc", ell=1.6)
    b0, _ = springs.bond_network(s0)
    b1, r1 = springs.bond_network(s1)
    assert np.array_equal(b0, b1)
    r_p = lattice.lattice_constant("sc", eta=ETA, sigma=SIGMA)
    a, c = r_p * 1.6 ** (-1 / 3), r_p * 1.6 ** (2 / 3)
    per_a = springs.bonds_per_particle(b1[np.isclose(r1, a, rtol=1e-12)], s1.n)
    per_c = springs.bonds_per_particle(b1[np.isclose(r1, c, rtol=1e-12)], s1.n)
    per_diag = springs.bonds_per_particle(
        b1[np.isclose(r1, math.sqrt(2 * a * a + c * c), rtol=1e-12)], s1.n)
    assert np.all(per_a == 4) and np.all(per_c == 2) and np.all(per_diag == 8)


def test_displaced_lattice_same_topology_stress_free():
    s0 = _structure("bcc")
    s1 = _structure("bcc", delta=0.8, seed=2)
    b0, _ = springs.bond_network(s0)
    b1, r1 = springs.bond_network(s1)
    assert np.array_equal(b0, b1)
    efv = springs.springs(s1.positions, s1.box, b1, r1, chi=3.0)
    # Zero up to rounding of the lengths (relative 1e-15 of a bond length).
    assert_allclose(efv.energy, 0.0, atol=b1.shape[0] * 3.0 * (1e-14 * SIGMA) ** 2)
    assert_allclose(efv.forces, 0.0, atol=3.0 * 1e-14 * SIGMA)


def test_random_bonds_are_union_of_14_nearest():
    s = _structure("random", n_particles=200, seed=5)
    bonds, rest = springs.bond_network(s)
    per = springs.bonds_per_particle(bonds, s.n)
    assert per.min() >= 14 and per.max() > 14
    # Brute-force 14 nearest by minimum image (independent of the k-d tree).
    d = _min_image(s.positions[:, None, :] - s.positions[None, :, :], s.box)
    r = np.linalg.norm(d, axis=2)
    np.fill_diagonal(r, np.inf)
    nearest = np.argsort(r, axis=1)[:, :14]
    expected = {(min(i, j), max(i, j)) for i in range(s.n) for j in nearest[i]}
    assert expected == set(map(tuple, bonds.tolist()))
    assert_allclose(rest, r[bonds[:, 0], bonds[:, 1]], rtol=1e-13)


@pytest.mark.parametrize("kind,n_cells", [("sc", 2), ("bcc", 2), ("fcc", 1)])
def test_small_box_raises(kind, n_cells):
    s = _structure(kind, n_cells=n_cells)
    with pytest.raises(ValueError, match="needs n_cells >= "):
        springs.bond_network(s)


def test_small_random_raises():
    s = _structure("random", n_particles=10)
    with pytest.raises(ValueError, match="need more than 14 particles"):
        springs.bond_network(s)
    s = _structure("random", n_particles=20)
    with pytest.raises(ValueError, match="box too small for the random bond network"):
        springs.bond_network(s)


# ---------------------------------------------------------------------------------------------
# Energy, forces, virial


def _strained_network(seed=0):
    s = _structure("fcc", n_cells=2, ell=1.3)
    bonds, rest = springs.bond_network(s)
    rng = np.random.default_rng(seed)
    pos = s.positions + 0.05 * SIGMA * rng.normal(size=s.positions.shape)
    return pos, np.array(s.box), bonds, rest


def test_forces_are_minus_gradient():
    pos, box, bonds, rest = _strained_network()
    chi = 2.5e-3
    efv = springs.springs(pos, box, bonds, rest, chi=chi)
    h = 1e-4 * SIGMA
    for i in (0, 7, 31):
        for a in range(3):
            p, m = pos.copy(), pos.copy()
            p[i, a] += h
            m[i, a] -= h
            fd = -(springs.springs(p, box, bonds, rest, chi=chi).energy
                   - springs.springs(m, box, bonds, rest, chi=chi).energy) / (2 * h)
            assert_allclose(efv.forces[i, a], fd, rtol=1e-6,
                            atol=1e-8 * np.abs(efv.forces).max())
    # Newton's third law: total force vanishes.
    assert_allclose(efv.forces.sum(axis=0), 0.0, atol=1e-12 * np.abs(efv.forces).max())


def test_energy_is_half_chi_stretch_squared():
    pos, box, bonds, rest = _strained_network()
    d = _min_image(pos[bonds[:, 0]] - pos[bonds[:, 1]], box)
    expected = 0.5 * 4.0 * np.sum((np.linalg.norm(d, axis=1) - rest) ** 2)
    assert_allclose(springs.springs(pos, box, bonds, rest, chi=4.0).energy, expected, rtol=1e-12)


def test_virial_is_minus_strain_derivative():
    pos, box, bonds, rest = _strained_network(seed=1)
    chi = 1.0
    efv = springs.springs(pos, box, bonds, rest, chi=chi)
    h = 1e-6

    def energy_scaled(f):
        return springs.springs(pos * f, box * f, bonds, rest, chi=chi).energy

    for a in range(3):
        fp = np.ones(3)
        fp[a] += h
        fm = np.ones(3)
        fm[a] -= h
        fd = -(energy_scaled(fp) - energy_scaled(fm)) / (2 * h)
        assert_allclose(efv.virial[a, a], fd, rtol=1e-6, atol=1e-9 * np.abs(efv.virial).max())
    # Constant-volume stretch L_z = lam L_z (kernel.efv): -dE/dlam = W_zz - (W_xx + W_yy)/2 at 1.
    lam = lambda x: np.array([x ** -0.5, x ** -0.5, x])
    fd = -(energy_scaled(lam(1 + h)) - energy_scaled(lam(1 - h))) / (2 * h)
    w = efv.virial
    assert_allclose(w[2, 2] - 0.5 * (w[0, 0] + w[1, 1]), fd, rtol=1e-6)
    assert_allclose(w, w.T, rtol=1e-14, atol=1e-14 * np.abs(w).max())


@pytest.mark.parametrize("kind,kw", [("sc", {"ell": 0.7}), ("bcc", {"delta": 0.5}),
                                     ("fcc", {}), ("random", {"n_particles": 100})])
def test_zero_force_at_rest_length(kind, kw):
    s = _structure(kind, **kw)
    bonds, rest = springs.bond_network(s)
    efv = springs.springs(s.positions, s.box, bonds, rest, chi=1.0)
    # Zero up to rounding (bond lengths recomputed to ~1e-16 relative); compare with the scale
    # of a force chi * sigma and an energy chi * sigma^2.
    assert_allclose(efv.energy, 0.0, atol=bonds.shape[0] * (1e-14 * SIGMA) ** 2)
    assert_allclose(efv.forces, 0.0, atol=1e-13 * SIGMA)
    assert_allclose(efv.virial, 0.0, atol=bonds.shape[0] * 1e-13 * SIGMA ** 2)


def test_chi_changes_result():
    pos, box, bonds, rest = _strained_network()
    e1 = springs.springs(pos, box, bonds, rest, chi=1.0)
    e2 = springs.springs(pos, box, bonds, rest, chi=2.0)
    assert_allclose(e2.energy, 2 * e1.energy, rtol=1e-14)
    assert_allclose(e2.forces, 2 * e1.forces, rtol=1e-14)


def test_springs_bad_input():
    pos, box, bonds, rest = _strained_network()
    with pytest.raises(ValueError, match="bond indices must lie in"):
        springs.springs(pos, box, bonds + 1000, rest, chi=1.0)
    with pytest.raises(ValueError, match="positions must have shape"):
        springs.springs(pos[:, :2], box, bonds, rest, chi=1.0)
    with pytest.raises(ValueError, match="rest"):
        springs.springs(pos, box, bonds, rest[:-1], chi=1.0)


# ---------------------------------------------------------------------------------------------
# Modulus


def _finite_strain_modulus(s, bonds, rest, chi, eps):
    """Eqn 38 from the measured spring energy of the affinely strained network, +-eps averaged
    (the odd O(eps) terms cancel)."""
    ys = []
    for e in (eps, -eps):
        l = np.array([(1 + e) ** -0.5, (1 + e) ** -0.5, 1 + e])
        energy = springs.springs(s.positions * l, s.box * l, bonds, rest, chi=chi).energy
        ys.append(theory.modulus_from_energy_density(energy / np.prod(s.box), l))
    return 0.5 * (ys[0] + ys[1])


# Hand derivation of the affine modulus per unit chi at ell = 1 (Y = chi/(4V) sum r^2 (3nz^2-1)^2):
# SC: only the 6 nearest contribute (body diagonals have nz^2 = 1/3): per particle
#   (2*4 + 4*1) r_p^2 / 2 over V/N = r_p^3  ->  Y = 1.5 chi / r_p;
# BCC: only the 6 second-shell bonds: same sum, V/N = r_p^3 / 2  ->  Y = 3 chi / r_p;
# FCC: 8 bonds with nz^2 = 1/2 (factor 1/4) + 4 in-plane (factor 1), r^2 = r_p^2 / 2, V/N =
#   r_p^3 / 4  ->  Y = 1.5 chi / r_p.
# With chi = (4 pi / 3) Y r_p (eqn 42) that is Y_MD / Y = 2 pi, 4 pi, 2 pi.
HAND_Y_PER_CHI = {"sc": 1.5, "bcc": 3.0, "fcc": 1.5}


@pytest.mark.parametrize("kind", ["sc", "bcc", "fcc"])
def test_affine_modulus_hand_derivation_and_chi_guess(kind):
    s = _structure(kind)
    bonds, rest = springs.bond_network(s)
    r_p = lattice.lattice_constant(kind, eta=ETA, sigma=SIGMA)
    y = springs.network_modulus(s.positions, s.box, bonds, rest, chi=1.0, relax=False)
    assert_allclose(y, HAND_Y_PER_CHI[kind] / r_p, rtol=1e-12)
    chi = springs.chi_guess(Y=1e5, r0=r_p)
    assert_allclose(chi, 4 * math.pi / 3 * 1e5 * r_p, rtol=1e-15)
    ratio = springs.network_modulus(s.positions, s.box, bonds, rest, chi=chi, relax=False) / 1e5
    assert_allclose(ratio, {"sc": 2 * math.pi, "bcc": 4 * math.pi, "fcc": 2 * math.pi}[kind],
                    rtol=1e-12)


@pytest.mark.parametrize("kind", ["sc", "bcc", "fcc"])
@pytest.mark.parametrize("ell", [1.0, 0.6, 1.7])
def test_calibrated_lattice_modulus_matches_finite_strain_energy(kind, ell):
    s = _structure(kind, n_cells=2 if kind == "fcc" else 3, ell=ell)
    bonds, rest = springs.bond_network(s)
    target = theory.composite_modulus(Y=1e5, eta=ETA)
    chi, y_md = springs.calibrate_chi(s, bonds, rest, Y_target=target)
    assert_allclose(y_md, target, rtol=1e-12)
    # Independent: energy of the affinely strained network through eqn 38.
    assert_allclose(_finite_strain_modulus(s, bonds, rest, chi, 1e-4), target, rtol=1e-6)
    # Default target: Y~ of eqn 31 from the host Y.
    chi2, y2 = springs.calibrate_chi(s, bonds, rest, Y=1e5)
    assert_allclose((chi2, y2), (chi, y_md), rtol=1e-14)


def test_distorted_bravais_lattice_needs_no_relaxation():
    # BCC with ell = 1.7 is still a Bravais lattice: relaxation must not lower the modulus.
    s = _structure("bcc", ell=1.7)
    bonds, rest = springs.bond_network(s)
    y_aff = springs.network_modulus(s.positions, s.box, bonds, rest, chi=1.0, relax=False)
    y_rel = springs.network_modulus(s.positions, s.box, bonds, rest, chi=1.0, relax=True)
    assert_allclose(y_rel, y_aff, rtol=1e-6)


def _linear_response_modulus(positions, box, bonds, rest, chi):
    """Relaxed small-strain modulus from the harmonic network's stiffness matrix (independent
    of the L-BFGS relaxation): E = (1/2) u.K.u + eps u.f + eps^2 a / 2, minimised over u:
    Y = (a - f.K^-1.f) / V, with one particle pinned to remove the translations."""
    n = positions.shape[0]
    d = _min_image(positions[bonds[:, 0]] - positions[bonds[:, 1]], box)
    r = np.linalg.norm(d, axis=1)
    nv = d / r[:, None]
    g = (2 * d[:, 2] ** 2 - d[:, 0] ** 2 - d[:, 1] ** 2) / (2 * r)   # n . G . r, G = diag(-1/2,-1/2,1)
    a = chi * np.sum(g ** 2)
    f = np.zeros((n, 3))
    np.add.at(f, bonds[:, 0], chi * nv * g[:, None])
    np.add.at(f, bonds[:, 1], -chi * nv * g[:, None])
    rows, cols, vals = [], [], []
    for (i, j), u in zip(bonds, nv):
        block = chi * np.outer(u, u)
        for (p, q, sgn) in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
            for x in range(3):
                for y in range(3):
                    rows.append(3 * p + x)
                    cols.append(3 * q + y)
                    vals.append(sgn * block[x, y])
    K = sp.csr_matrix((vals, (rows, cols)), shape=(3 * n, 3 * n))
    keep = np.arange(3, 3 * n)
    sol = spsolve(K[keep][:, keep].tocsc(), f.reshape(-1)[keep])
    return (a - f.reshape(-1)[keep] @ sol) / np.prod(box)


def test_random_network_modulus_relaxed():
    s = _structure("random", n_particles=300, seed=7)
    bonds, rest = springs.bond_network(s)
    y_small = springs.network_modulus(s.positions, s.box, bonds, rest, chi=1.0, relax=True,
                                      strain=1e-3, method="lbfgs")
    y_large = springs.network_modulus(s.positions, s.box, bonds, rest, chi=1.0, relax=True,
                                      strain=4e-3, method="lbfgs")
    # Two strain sizes agree (measured: 3e-5 apart, the O(eps^2) anharmonic term); the brief
    # asks 2 %, we hold 1e-3.
    assert_allclose(y_large, y_small, rtol=1e-3)
    y_lin = _linear_response_modulus(s.positions, s.box, bonds, rest, 1.0)
    assert_allclose(y_small, y_lin, rtol=1e-4)   # measured 2e-6
    # The kernel's own linear-response (CG) solve, the default for relax=True.
    y_cg = springs.network_modulus(s.positions, s.box, bonds, rest, chi=1.0, relax=True)
    assert_allclose(y_cg, y_lin, rtol=1e-8)
    # Relaxation lowers the modulus below the affine bound.
    y_aff = springs.network_modulus(s.positions, s.box, bonds, rest, chi=1.0, relax=False)
    assert y_small < 0.95 * y_aff
    # Calibration reproduces the target (checked with the independent linear response).
    target = 1.03e5
    chi, y_md = springs.calibrate_chi(s, bonds, rest, Y_target=target)
    assert_allclose(y_md, target, rtol=1e-12)
    assert_allclose(_linear_response_modulus(s.positions, s.box, bonds, rest, chi), target,
                    rtol=1e-4)


def test_displaced_lattice_is_relaxed():
    s = _structure("sc", n_cells=4, delta=1.0, seed=3)
    bonds, rest = springs.bond_network(s)
    assert springs.needs_relaxation(s)
    chi, y_md = springs.calibrate_chi(s, bonds, rest, Y_target=1e5)
    assert_allclose(_linear_response_modulus(s.positions, s.box, bonds, rest, chi), 1e5,
                    rtol=1e-4)
    y_aff = springs.network_modulus(s.positions, s.box, bonds, rest, chi=chi, relax=False)
    assert y_aff > 1.1e5   # the displaced lattice is not Bravais: affine overestimates


def test_prestressed_bravais_lattice_modulus():
    # FCC with every rest length 2 % short: uniform tension, still force-free by symmetry. The
    # energy's second derivative along the strain then includes the tension terms; affine is
    # exact (Bravais), so closed form, linear response and L-BFGS second difference must agree.
    s = _structure("fcc", n_cells=2, ell=1.2)
    bonds, rest = springs.bond_network(s)
    rest = 0.98 * rest
    efv = springs.springs(s.positions, s.box, bonds, rest, chi=1.0)
    assert_allclose(efv.forces, 0.0, atol=1e-12 * float(np.max(np.abs(rest))))
    y_aff = springs.network_modulus(s.positions, s.box, bonds, rest, chi=1.0, relax=False)
    y_lin = springs.network_modulus(s.positions, s.box, bonds, rest, chi=1.0, relax=True)
    e = 1e-4
    es = [springs.springs(s.positions * springs.uniaxial_box(s.box, x) / s.box,
                          springs.uniaxial_box(s.box, x), bonds, rest, chi=1.0).energy
          for x in (-e, 0.0, e)]
    y_fd = (es[0] + es[2] - 2 * es[1]) / (np.prod(s.box) * e * e)
    assert_allclose(y_aff, y_fd, rtol=1e-5)
    assert_allclose(y_lin, y_aff, rtol=1e-8)
    stress_free = springs.network_modulus(s.positions, s.box, bonds, rest / 0.98, chi=1.0,
                                          relax=False)
    assert abs(y_aff / stress_free - 1) > 1e-3     # the tension term is really there


def test_modulus_bad_input():
    s = _structure("sc")
    bonds, rest = springs.bond_network(s)
    with pytest.raises(ValueError, match="Y_target"):
        springs.calibrate_chi(s, bonds, rest)
    with pytest.raises(ValueError, match="strain must be in"):
        springs.network_modulus(s.positions, s.box, bonds, rest, chi=1.0, relax=True, strain=0.5)
    with pytest.raises(ValueError, match="unknown method 'cg': allowed are linear, lbfgs"):
        springs.network_modulus(s.positions, s.box, bonds, rest, chi=1.0, relax=True, method="cg")
    with pytest.raises(ValueError, match="Y and r0 must be > 0"):
        springs.chi_guess(Y=-1.0, r0=1e-6)
