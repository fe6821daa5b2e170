"""Direct image sums in vacuum against Ewald with the box-shaped boundary conventions.

- central cell of a (2K+1)^3 block -> ``vacuum-box-center`` (error ~ 1/K^2: Richardson-extrapolated),
- total energy per particle of the finite block -> ``vacuum-box`` (error ~ 1/K: extrapolated),
- forces on the central cell -> the Ewald forces (no boundary dependence), ~ 1/K^2.
The direct sums themselves are also checked: forces = -grad of the central-cell energy."""
import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel import dipolar, direct


def _config(box, n, seed):
    rng = np.random.default_rng(seed)
    while True:
        pos = rng.random((n, 3)) * box
        d = pos[:, None] - pos[None]
        d -= box * np.round(d / box)
        r = np.sqrt(np.sum(d * d, axis=-1)) + np.eye(n) * 9
        if r.min() > 0.2 * box.min():
            return pos, rng.normal(1.0, 0.3, n)


BOXES = [np.array([1.0, 1.0, 1.0]), np.array([1.0, 1.3, 0.7])]


@pytest.fixture(scope="module", params=[0, 1], ids=["cubic", "noncubic"])
def system(request):
    box = BOXES[request.param]
    pos, mu = _config(box, 5, 7 + request.param)
    p = dipolar.tune(box, 5, 1.0, accuracy=1e-10, prefactor=1.0, method="ewald")
    return pos, mu, box, p


def test_central_cell_converges_to_vacuum_box_center(system):
    pos, mu, box, p = system
    ref = dipolar.dipolar(pos, mu, box, params=p, boundary="vacuum-box-center", prefactor=1.0).energy
    Ks = np.array([4, 6, 8, 10])
    e = np.array([direct.central_cell_energy(pos, mu, box, K=int(K)) for K in Ks])
    err = np.abs(e - ref)
    assert np.all(np.diff(err) < 0)                      # converging
    # fit e = e_inf + b/K^2 + c/K^4 (the surface multipoles of a box-shaped block)
    A = np.vstack([np.ones_like(Ks, float), Ks ** -2.0, Ks ** -4.0]).T
    e_inf = np.linalg.lstsq(A, e, rcond=None)[0][0]
    scale = np.abs(ref) + np.sum(mu ** 2) / box.prod()
    assert abs(e_inf - ref) < 2e-4 * scale, (e_inf, ref, err)
    assert abs(e_inf - ref) < 0.05 * err[-1]              # extrapolation gains >20x
    # and it is not the other conventions
    for b in ("tinfoil", "vacuum-box", "slab"):
        if np.isclose(dipolar.depolarisation_factor(box, b)[0], dipolar.depolarisation_factor(box, "vacuum-box-center")[0]):
            continue                                       # a cube: box and centre factors are both 1/3
        other = dipolar.dipolar(pos, mu, box, params=p, boundary=b, prefactor=1.0).energy
        assert abs(e_inf - other) > 100 * abs(e_inf - ref)


def test_block_energy_converges_to_vacuum_box(system):
    pos, mu, box, p = system
    n = len(mu)
    ref = dipolar.dipolar(pos, mu, box, params=p, boundary="vacuum-box", prefactor=1.0).energy / n
    Ks = np.array([2, 3, 4, 5])
    e = np.array([direct.block_energy_per_particle(pos, mu, box, K=int(K)) for K in Ks])
    # finite block of side (2K+1) L: surface corrections in 1/(2K+1) and 1/(2K+1)^2, ...
    s = 1.0 / (2 * Ks + 1.0)
    A = np.vstack([np.ones_like(s), s, s ** 2, s ** 3]).T
    e_inf = np.linalg.solve(A, e)[0]
    scale = np.abs(ref) + np.sum(mu ** 2) / box.prod()
    assert abs(e_inf - ref) < 2e-3 * scale, (e_inf, ref, e)
    assert abs(e_inf - ref) < 0.05 * abs(e[-1] - ref)
    for b in ("tinfoil", "vacuum-box-center", "slab"):
        if np.isclose(dipolar.depolarisation_factor(box, b)[0], dipolar.depolarisation_factor(box, "vacuum-box")[0]):
            continue                                       # a cube: box and centre factors are both 1/3
        other = dipolar.dipolar(pos, mu, box, params=p, boundary=b, prefactor=1.0).energy / n
        assert abs(e_inf - other) > 20 * abs(e_inf - ref)


def test_central_cell_forces_converge_to_ewald(system):
    pos, mu, box, p = system
    f_ref = dipolar.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=1.0).forces
    errs = []
    for K in (4, 8):
        f = direct.central_cell_forces(pos, mu, box, K=K)
        errs.append(np.abs(f - f_ref).max())
    assert errs[1] < errs[0] / 3                          # ~ 1/K^2
    assert errs[1] < 2e-2 * np.abs(f_ref).max()


def test_direct_forces_are_minus_gradient_of_central_energy(system):
    pos, mu, box, _ = system
    f = direct.central_cell_forces(pos, mu, box, K=2)
    h = 1e-6
    for i, a in ((0, 0), (2, 2), (4, 1)):
        pp, pm = pos.copy(), pos.copy()
        pp[i, a] += h
        pm[i, a] -= h
        fd = -(direct.central_cell_energy(pp, mu, box, K=2) - direct.central_cell_energy(pm, mu, box, K=2)) / (2 * h)
        assert_allclose(f[i, a], fd, rtol=1e-6, atol=1e-8 * np.abs(f).max())


def test_two_dipoles_closed_form():
    # K = 0 block of one cell, two dipoles on the z axis at distance r: U = -2 mu1 mu2 / r^3
    pos = np.array([[0.5, 0.5, 0.2], [0.5, 0.5, 0.7]])
    mu = np.array([1.5, 0.8])
    box = np.array([10.0, 10.0, 10.0])
    assert_allclose(direct.central_cell_energy(pos, mu, box, K=0), -2 * 1.2 / 0.5 ** 3, rtol=1e-14)
    assert_allclose(direct.block_energy_per_particle(pos, mu, box, K=0), -2 * 1.2 / 0.5 ** 3 / 2, rtol=1e-14)
    f = direct.central_cell_forces(pos, mu, box, K=0)
    assert_allclose(f[0], [0, 0, 6 * 1.2 / 0.5 ** 4], rtol=1e-14)   # head to tail: 0 pulled up to 1
    assert_allclose(f[1], -f[0], rtol=1e-14)
