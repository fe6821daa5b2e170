"""Integrators on a small anharmonic spring network built here (independent of the kernel's
force field): NVE energy conservation and time reversibility, the Nose-Hoover chain's canonical
kinetic-energy distribution and conserved extended energy, FIRE convergence to the known minimum.

Canonical kinetic energy with N_f quadratic momentum degrees of freedom: K/kT ~ Gamma(N_f/2, 1),
so <K> = N_f kT / 2 and var K = N_f (kT)^2 / 2 (sum of N_f independent (1/2) kT chi^2_1 terms, each
of variance (kT)^2/2).
"""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel import integrators as it

A = 1.0e-6       # lattice constant [m]
K = 1.0          # spring constant [N/m]
MASS = 2.5e-17   # [kg] (a 200 nm BaTiO3 sphere)
OMEGA = math.sqrt(K / MASS)
N_SIDE = 3


def _network(n=N_SIDE, quartic=0.0):
    g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    sites = g * A
    box = np.full(3, n * A)
    idx = {tuple(p): i for i, p in enumerate(g)}
    bonds = []
    for p, i in idx.items():
        for d in np.eye(3, dtype=int):   # 6 nearest + 12 face diagonals: rigid in 3D
            bonds.append((i, idx[tuple((np.array(p) + d) % n)]))
        for d in ([1, 1, 0], [1, -1, 0], [1, 0, 1], [1, 0, -1], [0, 1, 1], [0, 1, -1]):
            bonds.append((i, idx[tuple((np.array(p) + d) % n)]))
    bonds = np.array(bonds)
    rest = np.linalg.norm(_mi(sites[bonds[:, 0]] - sites[bonds[:, 1]], box), axis=1)
    k4 = quartic * K / A ** 2

    def force_fn(x):
        d = _mi(x[bonds[:, 0]] - x[bonds[:, 1]], box)
        r = np.linalg.norm(d, axis=1)
        s = r - rest
        e = float(np.sum(0.5 * K * s ** 2 + 0.25 * k4 * s ** 4))
        f = -(K * s + k4 * s ** 3)[:, None] * d / r[:, None]
        n = len(x)
        forces = np.stack([np.bincount(bonds[:, 0], f[:, a], n) - np.bincount(bonds[:, 1], f[:, a], n)
                           for a in range(3)], axis=1)
        return e, forces, None

    return sites, box, force_fn


def _mi(d, box):
    return d - box * np.round(d / box)


def test_nve_energy_conserved_and_time_reversible():
    sites, box, force_fn = _network(quartic=50.0)
    dt = 0.05 / OMEGA
    init, step = it.nve_verlet(force_fn, dt=dt, masses=MASS)
    kT = 1e-3 * K * A ** 2   # displacements ~ 3 % of A: anharmonic term matters
    s = init(sites, kT=kT, seed=3)
    e0 = s.total_energy
    es = []
    for _ in range(4000):
        s = step(s)
        es.append(s.total_energy)
    es = np.array(es)
    # Verlet: bounded energy error of order (omega dt)^2/8 of the kinetic energy; no drift
    kin = 3 * len(sites) * kT / 2
    assert np.max(np.abs(es - e0)) < 0.02 * kin
    drift = abs(es[-500:].mean() - es[:500].mean())
    assert drift < 2e-3 * kin
    # time reversal: flip velocities and integrate back to the start
    s = it.NVEState(s.positions, -s.velocities, s.forces, s.energy, None, s.masses)
    for _ in range(4000):
        s = step(s)
    back = init(sites, kT=kT, seed=3)
    assert_allclose(s.positions, back.positions, atol=1e-8 * A)
    assert_allclose(-s.velocities, back.velocities, atol=1e-8 * np.abs(back.velocities).max())


def test_nve_harmonic_oscillator_phase():
    # one particle in a harmonic well: x(t) = x0 cos(omega_h t), omega_h from Verlet's
    # exact dispersion relation sin(omega_h dt/2) = omega dt / 2
    x0 = np.array([[1e-8, 0, 0]])

    def force_fn(x):
        return 0.5 * K * float(np.sum(x ** 2)), -K * x, None

    dt = 0.1 / OMEGA
    init, step = it.nve_verlet(force_fn, dt=dt, masses=MASS)
    s = init(x0, velocities=np.zeros((1, 3)))
    n = 500
    for _ in range(n):
        s = step(s)
    om = 2 / dt * math.asin(OMEGA * dt / 2)
    # Verlet's trajectory is x_n = x0 cos(n om dt) exactly for a start at rest only up to
    # O(dt^2) in the phase offset; compare with a tolerance well above that
    assert_allclose(s.positions[0, 0], x0[0, 0] * math.cos(n * om * dt), atol=2e-3 * x0[0, 0])


def _soft_sphere_fluid(n=32):
    """Harmonic soft spheres U = eps (1 - r/d)^2 (r < d) at number density 0.5/d^3: a chaotic
    fluid, so a single chain thermostat is ergodic on it (a near-harmonic lattice is not)."""
    d0, eps = A, 1e-18
    box = np.full(3, d0 * (n / 0.5) ** (1 / 3))
    iu = np.triu_indices(n, 1)

    def force_fn(x):
        d = _mi(x[:, None, :] - x[None, :, :], box)
        r = np.sqrt((d ** 2).sum(-1)) + np.eye(n) * 10 * d0
        s = np.clip(1 - r / d0, 0, None)
        fr = 2 * eps * s / d0 / r
        return eps * float(np.sum(s[iu] ** 2)), (fr[..., None] * d).sum(1), None

    g = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    return (g + 0.5) * box / 4, box, force_fn, math.sqrt(2 * eps / d0 ** 2 / MASS), eps


def test_nose_hoover_chain_samples_canonical_kinetic_energy():
    x0, box, force_fn, omega, eps = _soft_sphere_fluid()
    kT = 0.1 * eps
    dt = 0.05 / omega
    init, step = it.nvt_nose_hoover(force_fn, dt=dt, kT=kT, masses=MASS, tau=20 * dt,
                                    shift_fn=lambda x: np.mod(x, box))
    s = init(x0, seed=1)
    nf = s.chain.n_dof
    assert nf == 3 * len(x0) - 3
    for _ in range(1500):          # equilibrate
        s = step(s)
    h0 = s.conserved_energy
    ke, hs = [], []
    for _ in range(12000):
        s = step(s)
        ke.append(s.kinetic)
        hs.append(s.conserved_energy)
    ke = np.array(ke)
    # <K> = N_f kT/2 (3 %; block error about 0.5 %), var K = N_f kT^2/2 (15 %; block error
    # about 6 % at this run length)
    assert_allclose(ke.mean(), nf * kT / 2, rtol=0.03)
    assert_allclose(ke.var(), nf * kT ** 2 / 2, rtol=0.15)
    # extended energy conserved to a small fraction of the thermal energy
    assert np.ptp(np.array(hs)) < 0.02 * nf * kT / 2
    # total momentum stays zero (forces conserve it, the chain only rescales)
    assert_allclose(np.sum(s.velocities * MASS, axis=0), 0,
                    atol=1e-10 * MASS * math.sqrt(kT / MASS))


@pytest.mark.parametrize("sy_order", [1, 5, 7])
def test_nose_hoover_conserved_energy_for_each_suzuki_yoshida_order(sy_order):
    x0, box, force_fn, omega, eps = _soft_sphere_fluid()
    kT = 0.1 * eps
    dt = 0.05 / omega
    init, step = it.nvt_nose_hoover(force_fn, dt=dt, kT=kT, masses=MASS, tau=10 * dt,
                                    sy_order=sy_order, chain_length=4,
                                    shift_fn=lambda x: np.mod(x, box))
    s = init(x0, seed=2)
    hs = []
    for _ in range(1500):
        s = step(s)
        hs.append(s.conserved_energy)
    assert np.ptp(np.array(hs)) < 0.02 * s.chain.n_dof * kT / 2


def test_nose_hoover_conserves_the_extended_energy_from_a_hot_start():
    # the soft-sphere fluid started at 1000 kT per degree of freedom (what chain formation
    # releases at 250 MV/m): G_1 = (2K / (N_f kT) - 1) / tau^2 makes the chain's own rate
    # sqrt(G_1) ~ 45 / tau; the propagator must sub-step it (integrators.CHAIN_SUBSTEP), or
    # the extended energy drifts by a sizeable fraction of the energy the chain removes
    x0, box, force_fn, omega, eps = _soft_sphere_fluid()
    kT = 0.1 * eps
    dt = 0.05 / omega
    init, step = it.nvt_nose_hoover(force_fn, dt=dt, kT=kT, masses=MASS, tau=20 * dt,
                                    shift_fn=lambda x: np.mod(x, box))
    v = np.random.default_rng(4).normal(size=x0.shape) * math.sqrt(1000 * kT / MASS)
    s = init(x0, velocities=v - v.mean(axis=0))
    h0, k0 = s.conserved_energy, s.kinetic
    hs = []
    for _ in range(400):
        s = step(s)
        hs.append(s.conserved_energy - h0)
    assert s.kinetic < 0.1 * k0                   # the chain took the energy out ...
    assert np.max(np.abs(hs)) < 1e-3 * k0         # ... keeping the extended energy


def test_nose_hoover_tau_sets_the_heating_time():
    # start cold (small displacements, zero velocities): tau = 10 dt heats to about kT within a
    # few tau; tau = 1000 dt scales velocities by only exp(t^2 / (2 tau^2)) ~ 1.05 in 300 steps
    sites, box, force_fn = _network()
    kT = 1e-3 * K * A ** 2
    dt = 0.05 / OMEGA
    x0 = sites + 1e-3 * A * np.random.default_rng(0).normal(size=sites.shape)
    mean_ke = []
    for tau in (10 * dt, 1000 * dt):
        init, step = it.nvt_nose_hoover(force_fn, dt=dt, kT=kT, masses=MASS, tau=tau)
        s = init(x0, velocities=np.zeros_like(sites))
        ke = []
        for _ in range(300):
            s = step(s)
            ke.append(s.kinetic)
        mean_ke.append(np.mean(ke[200:]) / (s.chain.n_dof * kT / 2))
    assert mean_ke[0] > 0.4 and mean_ke[1] < 0.1


def test_fire_finds_the_lattice_minimum():
    sites, box, force_fn = _network(quartic=5.0)
    rng = np.random.default_rng(4)
    x0 = sites + 0.05 * A * rng.normal(size=sites.shape)
    res = it.fire_minimize(force_fn, x0, dt0=0.1 / OMEGA, f_tol=1e-10 * K * A, masses=MASS)
    assert res.converged, res.message
    # minimum: the lattice up to a rigid translation (the mean displacement is conserved)
    shift = np.mean(res.positions - sites, axis=0)
    assert_allclose(res.positions - shift, sites, atol=1e-9 * A)
    assert res.energy < 1e-18 * K * A ** 2
    assert res.n_force_evals == res.n_steps + 1


def test_fire_reports_non_convergence_and_non_finite():
    sites, box, force_fn = _network()
    x0 = sites + 0.05 * A * np.random.default_rng(4).normal(size=sites.shape)
    res = it.fire_minimize(force_fn, x0, dt0=0.1 / OMEGA, f_tol=1e-30, max_steps=20, masses=MASS)
    assert not res.converged and "after 20 FIRE steps" in res.message

    def bad(x):
        return float("nan"), np.full_like(x, np.nan), None

    res = it.fire_minimize(bad, x0, dt0=1e-9, f_tol=1.0)
    assert not res.converged and "non-finite" in res.message


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="sy_order must be one of"):
        it.nvt_nose_hoover(lambda x: None, dt=1.0, kT=1.0, masses=1.0, tau=1.0, sy_order=4)
    with pytest.raises(ValueError, match="dt must be positive"):
        it.nve_verlet(lambda x: None, dt=0.0, masses=1.0)
