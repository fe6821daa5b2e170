"""MD through contacts: the r-RESPA split, its inner loop, energy conservation through first
contacts, and the md balance with pairs held against quasistatic.

Independent checks:
- the split is exact: slow (springs + dipoles - near field) + fast (core + near field) is the
  force field's own energy, forces and virial (``forcefield.evaluate``) at the same positions;
  the core part is ``core.repulsion_with_info``'s; the near field is a NumPy sum written here
  (quintic switch times the bare dipole pair) and its forces are minus its gradient by central
  differences; the fast virial is -dU/d(strain);
- the fused inner loop is the NumPy sub-stepper ``respa.verlet_substeps`` on that reference;
- the impulse map of a harmonic oscillator under a constant slow force samples the fast force
  at (omega dt / 2) cot(omega dt / 2) of the load at the outer steps (closed form of the map's
  fixed point), the sub-step average at the load itself (momentum balance); the fused loop's
  time-averaged virial holds a pair at the core against a constant pull;
- a head-on collision at the core: the turning gap is the one where U_core = the kinetic
  energy of the relative motion (energy conservation), the bounce is elastic, and the sub-steps
  resolve the stiffness there;
- NVE through first contacts on random N = 128 at 250 MV/m: the energy drift stays below the
  bound that the sub-step criterion implies;
- without a pair in the fast range the trajectory is ``integrators.nvt_nose_hoover``'s;
- the limits are named: max_inner_steps, energy_tol.
"""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel import core, fast_pairs, integrators, lattice, respa
from kernel import forcefield as ff
from kernel.constants import KB
from kernel.solvers import SAFE_OMEGA_DT, md_cycle, solve_md, solve_quasistatic
from kernel.solvers.result import Recorder
from kernel.space import minimum_image, wrap

SIGMA = 200e-9
SOFT = dict(eps_p=100.0, eps_m=2.0, boundary="vacuum-box-center")


def _random(n=128, *, E=250e6, Y=300.0, seed=0, accuracy=1e-4):
    s = lattice.make_structure("random", eta=0.0083, sigma=SIGMA, n_particles=n, seed=seed)
    return ff.build_model(s, E=E, Y=Y, accuracy=accuracy, **SOFT)


def _with_close_pairs(m, gaps):
    """Positions of m with disjoint bonded pairs moved to the given surface gaps [m]."""
    x, box, used, k = m.positions0.copy(), m.box0, set(), 0
    for i, j in m.bonds:
        if k == len(gaps):
            break
        if i in used or j in used:
            continue
        used |= {int(i), int(j)}
        d = minimum_image(x[j] - x[i], box)
        x[j] = x[i] + d / np.linalg.norm(d) * (SIGMA + gaps[k])
        k += 1
    return wrap(x, box), sorted(used)


def _near_reference(m, x, box, width=fast_pairs.DEFAULT_NEAR_WIDTH * SIGMA):
    """The near field in NumPy: S(h) prefactor mu_i mu_j (r^2 - 3 z^2) / r^5 over all pairs
    closer than sigma + w + width (energy [J], forces (N,3) [N])."""
    w = m.core.width
    pairs, d = lattice.close_pairs(x, box, SIGMA + w + width)

    def energy(dd):
        r = np.linalg.norm(dd, axis=1)
        t = np.clip((r - SIGMA - w) / width, 0.0, 1.0)
        s = 1.0 - t ** 3 * (10.0 - 15.0 * t + 6.0 * t * t)
        a = m.prefactor * m.mu[pairs[:, 0]] * m.mu[pairs[:, 1]]
        return s * a * (r ** 2 - 3.0 * dd[:, 2] ** 2) / r ** 5

    e = energy(d)
    f = np.zeros_like(x)
    h = 1e-6 * SIGMA           # central differences of the pair energy (error O(h^2 U'''))
    for a in range(3):
        dp, dm = d.copy(), d.copy()
        dp[:, a] += h
        dm[:, a] -= h
        g = -(energy(dp) - energy(dm)) / (2 * h)
        np.add.at(f[:, a], pairs[:, 0], g)
        np.add.at(f[:, a], pairs[:, 1], -g)
    return float(e.sum()), f


def _parts(m, box):
    p = ff.EwaldTuner(m).params(box)
    init_f, propagate, near = fast_pairs.propagator(
        m.core, m.mass, box, mu=m.mu, prefactor=m.prefactor, safe_omega_dt=SAFE_OMEGA_DT)
    slow = md_cycle._slow_function(Recorder(m, "md"), box, p, near)
    return p, init_f, propagate, near, slow


def test_the_split_is_exact_and_the_near_field_is_the_bare_pair_switched_off():
    m = _random()
    gaps = [2.5, 3.0, 3.5, 3.9, 6.0, 20.0, 60.0, 120.0, 190.0]   # nm: skin 4 nm, switch 200
    x, _ = _with_close_pairs(m, [g * 1e-9 for g in gaps])
    box = m.box0
    p, init_f, _, near, slow = _parts(m, box)
    e_fast, f_fast, step = init_f(x)
    e_slow, f_slow, (terms, w_near) = slow(x)
    full = ff.evaluate(m, x, box, p)
    ref_core, info = core.repulsion_with_info(x, box, params=m.core)
    assert step.info == info and info.n_contacts == 4
    assert_allclose(step.U_core, ref_core.energy, rtol=1e-13)
    assert_allclose(step.W_core, ref_core.virial, rtol=1e-12, atol=1e-15 * abs(ref_core.virial).max())
    # slow + fast is the force field (summation order only)
    assert_allclose(e_slow + e_fast, full.energy, rtol=1e-12)
    scale = np.abs(full.forces).max()
    assert_allclose(f_slow + f_fast, full.forces, rtol=0, atol=1e-11 * scale)
    w_total = terms.spring.virial + terms.el.virial - w_near + step.virial_mean
    assert_allclose(w_total, full.virial, rtol=0, atol=1e-11 * np.abs(full.virial).max())
    # the near field against the NumPy reference (forces by central differences)
    e_ref, f_ref = _near_reference(m, x, box)
    e_near, f_near, _ = near(x)
    assert_allclose(e_near, e_ref, rtol=1e-12)
    assert_allclose(f_near, f_ref, rtol=0, atol=1e-7 * np.abs(f_ref).max())
    # fast virial = -dU_fast/d(strain) for L_z -> (1 + eps) L_z with positions affine
    def u_fast(eps):
        b = box * np.array([1.0, 1.0, 1.0 + eps])
        return fast_pairs.propagator(m.core, m.mass, b, mu=m.mu, prefactor=m.prefactor,
                                     safe_omega_dt=SAFE_OMEGA_DT)[0](x * [1, 1, 1 + eps])[0]
    eps = 1e-8
    assert_allclose(step.virial_mean[2, 2], -(u_fast(eps) - u_fast(-eps)) / (2 * eps), rtol=1e-6)


def test_the_fused_inner_loop_is_the_numpy_substeps():
    m = _random()
    x, moved = _with_close_pairs(m, [g * 1e-9 for g in (2.8, 3.2, 3.6, 20.0, 90.0)])
    box = m.box0
    v = np.random.default_rng(3).normal(scale=1.0, size=x.shape)       # 1 m/s: impact speeds
    init_f, propagate, _ = fast_pairs.propagator(m.core, m.mass, box, mu=m.mu,
                                                 prefactor=m.prefactor, safe_omega_dt=0.5)
    _, f0, _ = init_f(x)
    x1, v1, e1, f1, step = propagate(x, v, f0, 380e-12)
    assert step.n_inner > 1 and step.info.n_contacts > 0

    def reference(q):
        co, _ = core.repulsion_with_info(wrap(q, box), box, params=m.core)
        e, f = _near_reference(m, wrap(q, box), box)
        return co.energy + e, co.forces + f, None

    ri, rp = respa.verlet_substeps(reference, step.n_inner, m.mass)
    _, g0, _ = ri(x)
    x2, v2, e2, f2, _ = rp(x, v, g0, 380e-12)
    assert_allclose(x1, x2, rtol=0, atol=1e-9 * SIGMA)
    assert_allclose(v1, v2, rtol=0, atol=1e-6 * np.abs(v).max())
    assert_allclose(e1, e2, rtol=1e-6)


@pytest.mark.parametrize("omega_dt", [0.3, 1.0, 1.9, 2.5])
def test_impulse_map_samples_the_fast_force_biased_and_its_substep_average_exact(omega_dt):
    # two particles on z, fast: a harmonic bond k, slow: a constant pull F (the dipoles on a
    # pair at contact); the outer-step map's fixed point lies at (omega dt / 2) cot(omega
    # dt / 2) F / k (omega^2 = 2 k / m), the orbit circles it, so the mean of the sampled
    # bond force is that fraction of F; the trapezoid over the sub-steps is the impulse the
    # bond delivers, whose mean balances F
    k, m, F, n = 150.0, 2.5e-17, 1.0e-8, 32
    omega = math.sqrt(2 * k / m)
    dt = omega_dt / omega

    def bond(x):
        s = x[1, 2] - x[0, 2]
        f = np.zeros_like(x)
        f[0, 2], f[1, 2] = k * s, -k * s
        return 0.5 * k * s * s, f, s

    def init_fast(x):
        e, f, s = bond(x)
        return e, f, (s, s)

    def propagate(x, v, f, dt):        # velocity Verlet sub-steps, and the trapezoid of s
        h = dt / n
        acc = 0.5 * bond(x)[2]
        for j in range(n):
            v = v + 0.5 * h * f / m
            x = x + h * v
            e, f, s = bond(x)
            v = v + 0.5 * h * f / m
            acc += s * (0.5 if j == n - 1 else 1.0)
        return x, v, e, f, (s, acc / n)

    def slow_fn(x):
        f = np.zeros_like(x)
        f[0, 2], f[1, 2] = F, -F
        return -F * (x[1, 2] - x[0, 2]), f, None

    init, step = respa.nve_respa(slow_fn, (init_fast, propagate), dt=dt, masses=m)
    x0 = np.zeros((2, 3))
    x0[1, 2] = -0.7 * F / k                   # 30 % off the balance -F / k
    st = init(x0, velocities=np.zeros((2, 3)))
    sampled, averaged = [], []
    for _ in range(4000):
        st = step(st)
        sampled.append(-k * st.fast_aux[0])       # the bond's push against the pull
        averaged.append(-k * st.fast_aux[1])
    theory = 0.5 * omega_dt / math.tan(0.5 * omega_dt)
    assert_allclose(np.mean(sampled) / F, theory, rtol=3e-3)
    assert_allclose(np.mean(averaged) / F, 1.0, rtol=3e-3)


def test_the_time_averaged_core_virial_holds_a_pair_against_a_constant_pull():
    # one pair under a constant pull F_c / 2 at an outer step where the core's omega dt ~ 2:
    # the end-of-step core force is biased (previous test), the sub-step average is the pull
    m = _random(E=250e6)
    params = m.core
    F = 0.5 * params.force_scale
    box = np.full(3, 20 * SIGMA)
    x = np.array([[5, 5, 5], [5, 5, 5]], float) * SIGMA
    x[1, 2] += SIGMA + core.gap_at_force(F, params=params)
    k = float(core.contact_stiffness(x[1, 2] - x[0, 2], params=params))
    dt = 1.9 / math.sqrt(2 * k / m.mass)
    init_f, propagate, _ = fast_pairs.propagator(params, m.mass, box, safe_omega_dt=0.5)

    def slow_fn(q):
        f = np.zeros_like(q)
        f[0, 2], f[1, 2] = F, -F
        return 0.0, f, None

    init, step = respa.nve_respa(slow_fn, (init_f, propagate), dt=dt, masses=m.mass)
    st = init(x + [[0, 0, 0], [0, 0, 0.2 * core.gap_at_force(F, params=params)]],
              velocities=np.zeros_like(x))
    end, mean, r = [], [], []
    for _ in range(4000):
        st = step(st)
        end.append(st.fast_aux.W_core[2, 2])
        mean.append(st.fast_aux.virial_mean[2, 2])
        r.append(st.positions[1, 2] - st.positions[0, 2])
    load = F * np.mean(r)            # r F: the virial of the pull that the core balances
    assert_allclose(np.mean(mean), load, rtol=2e-3)
    assert abs(np.mean(end) / load - 1) > 0.1          # what sampling at the step would give


def test_head_on_collision_turns_at_the_energy_gap_and_bounces_elastically():
    m = _random(E=250e6)
    params, mass = m.core, m.mass
    box = np.full(3, 20 * SIGMA)
    v0 = 3.0                                         # m/s each, towards each other
    x = np.array([[5, 5, 5], [5, 5, 5]], float) * SIGMA
    x[1, 2] += SIGMA + 1.5 * params.width
    v = np.array([[0, 0, v0], [0, 0, -v0]], float)
    # turning gap: U_core(h) = (m / 4) (2 v0)^2, the kinetic energy of the relative motion
    e_rel = 0.25 * mass * (2 * v0) ** 2
    from scipy.optimize import brentq
    h_turn = brentq(lambda h: float(core.pair_energy(SIGMA + h, params=params)) - e_rel,
                    1e-3 * params.width, params.width)

    def no_slow(q):
        return 0.0, np.zeros_like(q), None

    def run(dt, n_steps):
        fast = fast_pairs.propagator(params, mass, box, safe_omega_dt=SAFE_OMEGA_DT)[:2]
        init, step = respa.nve_respa(no_slow, fast, dt=dt, masses=mass)
        st = init(x, velocities=v)
        e0, gaps, n_inner = st.conserved_energy, [], []
        for _ in range(n_steps):
            st = step(st)
            gaps.append(st.fast_aux.info.min_gap)
            n_inner.append(st.fast_aux.n_inner)
        return st, e0, min(gaps), max(n_inner)

    # outer steps of 10 ps sample the turn (the gap moves by < 0.2 % of h_turn in 5 ps there)
    _, _, gap, _ = run(10e-12, 900)
    assert gap == pytest.approx(h_turn, rel=5e-3)
    # the paper's 380 ps: the sub-steps resolve the stiffness at the turning gap, and the
    # bounce is elastic to the sub-step criterion's energy bound (omega h)^2 / 8
    st, e0, _, n_max = run(380e-12, 12)
    k = float(core.contact_stiffness(SIGMA + h_turn, params=params))
    assert n_max >= math.sqrt(2 * k / mass) * 380e-12 / SAFE_OMEGA_DT
    assert abs(st.conserved_energy - e0) <= SAFE_OMEGA_DT ** 2 / 8 * e_rel
    assert_allclose(st.velocities[:, 2], [-v0, v0], rtol=SAFE_OMEGA_DT ** 2 / 8)


def test_nve_through_first_contacts_conserves_the_energy():
    # Done-when test: random N = 128, soft matrix, 250 MV/m, thermostat off, the paper's 380 ps
    # outer step; pairs fall into the core from ~14 ns on, releasing 1e3 x the thermal energy
    m = _random(E=250e6)
    box = m.box0
    p, init_f, propagate, near, slow = _parts(m, box)
    init, step = respa.nve_respa(slow, (init_f, propagate), dt=380e-12, masses=m.mass,
                                 shift_fn=lambda q: wrap(q, box))
    st = init(m.positions0, kT=KB * 300.0, seed=1)
    h0, u0 = st.conserved_energy, st.energy
    drift, released, contacts = 0.0, 0.0, 0
    for _ in range(105):                                          # 40 ns
        st = step(st)
        drift = max(drift, abs(st.conserved_energy - h0))
        released = max(released, u0 - st.energy)
        contacts = max(contacts, st.fast_aux.info.n_contacts)
    thermal = 1.5 * m.n * KB * 300.0
    assert contacts >= 1 and released > 100 * thermal
    # velocity Verlet at omega dt <= SAFE_OMEGA_DT keeps a mode's energy within (omega dt)^2/8
    # of its value; the energy in motion is at most the thermal plus the released energy
    assert drift <= SAFE_OMEGA_DT ** 2 / 8 * (thermal + released)


def test_without_pairs_in_reach_the_trajectory_is_the_nose_hoover_one():
    s = lattice.make_structure("bcc", eta=0.0083, sigma=SIGMA, n_cells=3)
    m = ff.build_model(s, E=250e6, Y=1e5, eps_p=100.0, eps_m=2.0, boundary="vacuum-box",
                       accuracy=1e-4)
    box = m.box0
    p = ff.EwaldTuner(m).params(box)
    kw = dict(dt=380e-12, kT=KB * 300.0, tau=38e-9)
    i1, s1 = integrators.nvt_nose_hoover(ff.force_function(m, box, p), masses=m.mass,
                                         shift_fn=lambda q: wrap(q, box), **kw)
    i2, s2 = md_cycle.integrator(m, box, p, Recorder(m, "md"), chain_length=3,
                                 max_inner_steps=16, **kw)
    a, b = i1(m.positions0, seed=3), i2(m.positions0, seed=3)
    for _ in range(100):
        a, b = s1(a), s2(b)
    assert b.fast_aux.n_pairs == 0 and b.fast_aux.n_inner == 1
    assert_allclose(b.positions, a.positions, rtol=1e-12)
    assert_allclose(b.velocities, a.velocities, rtol=1e-12, atol=1e-12 * np.abs(a.velocities).max())
    assert b.conserved_energy == pytest.approx(a.conserved_energy, rel=1e-12)


def test_the_limits_of_the_run_are_named():
    m = _random(E=250e6)
    short = dict(t_equil=60 * 380e-12, t_gather=20 * 380e-12, max_cycles=2)
    r = solve_md(m, max_inner_steps=2, **short)
    assert r.status == "unstable" and "max_inner_steps = 2" in r.message
    r = solve_md(m, energy_tol=1e-9, **short)
    assert r.status == "unstable" and "energy_tol = 1e-09" in r.message
    with pytest.raises(ValueError, match="energy_tol"):
        solve_md(m, energy_tol=0.0, **short)
    with pytest.raises(ValueError, match="max_inner_steps"):
        solve_md(m, max_inner_steps=0, **short)


def _quasistatic_contact(E, seed=0, n=64):
    from kernel import linear
    m = _random(n, E=E, seed=seed)
    qs = solve_quasistatic(m, initial_displacement=linear.warm_start(m), max_force_evals=20000)
    assert qs.status == "contact", qs.message
    return m, qs


def test_md_at_the_quasistatic_contact_equilibrium_holds_it_and_balances():
    # random N = 64 at 50 MV/m: quasistatic holds 12 pairs at the core (strain about +1 %);
    # NVT at its balance box from its positions, 5 K, 76 ns: the same pairs stay at the core
    # and the time average of P_z - P_xy is the quasistatic balance within its noise
    m, qs = _quasistatic_contact(50e6)
    box = qs.box
    p = ff.EwaldTuner(m).params(box)
    init, step = md_cycle.integrator(m, box, p, Recorder(m, "md"), dt=380e-12, kT=KB * 5.0,
                                     tau=38e-9, chain_length=3, max_inner_steps=4096)
    st = init(qs.positions, seed=1)
    dP, close = [], []
    for _ in range(200):
        st = step(st)
        P = md_cycle._pressure(st, box, m.mass)
        dP.append(P[2, 2] - 0.5 * (P[0, 0] + P[1, 1]))
        close.append(st.fast_aux.n_close)
    assert min(close) == max(close) == qs.n_contacts
    sem = np.std(dP) / math.sqrt(len(dP))          # steps are correlated: a lower bound ...
    assert abs(np.mean(dP) - (qs.P_z - qs.P_xy)) <= 4 * sem      # ... hence 4 of them
    # and that bound is a fraction of the stress that sets the strain, Y_MD |strain| (3 Pa;
    # the noise is mostly the contacts' ringing at the outer step, 0.35 Pa per step)
    assert 4 * sem < 0.05 * m.Y_MD * abs(qs.strain)


def test_md_protocol_from_the_quasistatic_contact_state_finds_its_strain():
    # random N = 64 at 25 MV/m (quasistatic: 3 pairs held, strain +0.39 %), 30 K, 38 ns
    # cycles, refined s: md balances at the quasistatic strain within its own error
    m, qs = _quasistatic_contact(25e6)
    r = solve_md(m, start=(qs.positions, qs.box), temperature=30.0, t_equil=38e-9,
                 t_gather=19e-9, s=1e-3, refine_s=True, s_min=2e-5, max_cycles=200, seed=1)
    assert r.status == "contact", r.message
    assert r.details["n_contacts_window_mean"] > 0
    assert abs(r.strain - qs.strain) <= 2 * (r.strain_err + qs.strain_err)
    assert r.strain_err < 0.25 * qs.strain
