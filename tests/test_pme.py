"""Smooth PME for z-dipoles (kernel/pme.py) against independent references.

References: the exact Ewald structure-factor sum (kernel.ewald.reciprocal, and a tiny NumPy
k-sum written here), central finite differences of the energy in positions and box lengths,
a brute-force NumPy pair sum for the real-space term, and the B-spline recursion written out.
"""
import dataclasses
import math

import numba
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.special import erfc

from kernel import ewald, pme


def _system(n, box, seed):
    rng = np.random.default_rng(seed)
    box = np.asarray(box, dtype=float)
    return rng.random((n, 3)) * box, rng.normal(1.0, 0.3, n), box


def _rms(a):
    return float(np.sqrt(np.mean(np.sum(a * a, axis=1))))


def _kmax(box, alpha, tol=1e-16):
    # exp(-k^2/4a^2) < tol beyond k = 2 pi n / L
    kc = 2.0 * alpha * math.sqrt(-math.log(tol))
    return tuple(int(math.ceil(kc * L / (2 * math.pi))) + 1 for L in box)


def _numpy_kspace(pos, mu, box, alpha, kmax):
    """(2 pi/V) sum_k exp(-k^2/4a^2) kz^2/k^2 |S|^2 written out, with forces (obviously correct)."""
    V = np.prod(box)
    grids = np.meshgrid(*[np.arange(-k, k + 1) for k in kmax], indexing="ij")
    K = np.stack([2 * np.pi * g.ravel() / L for g, L in zip(grids, box)], axis=1)
    K = K[K[:, 2] != 0]
    k2 = np.sum(K * K, axis=1)
    w = 2 * np.pi / V * np.exp(-k2 / (4 * alpha**2)) * K[:, 2] ** 2 / k2
    ph = np.exp(1j * pos @ K.T)
    S = (mu[:, None] * ph).sum(axis=0)
    E = float(np.sum(w * np.abs(S) ** 2))
    F = -2.0 * (np.real(np.conj(S)[None, :] * 1j * mu[:, None] * ph) * w[None, :]) @ K
    return E, F


BOXES = {"cubic": (6.0, 6.0, 6.0), "c/a=2": (4.7622, 4.7622, 9.5244), "c/a=0.4": (8.1433, 8.1433, 3.2573)}


@pytest.mark.parametrize("shape", list(BOXES))
def test_reciprocal_matches_plain_ewald(shape):
    pos, mu, box = _system(80, BOXES[shape], seed=1)
    alpha = 1.1
    ref = ewald.reciprocal(pos, mu, box, alpha=alpha, k_max=_kmax(box, alpha), prefactor=1.0)
    mesh = tuple(int(4 * math.ceil(1.25 * alpha * L)) for L in box)  # alpha h ~ 0.2
    got = pme.reciprocal(pos, mu, box, alpha=alpha, mesh=mesh, order=7, prefactor=1.0)
    scale = _rms(ref.forces)
    assert _rms(got.forces - ref.forces) / scale < 1e-5
    assert_allclose(got.energy, ref.energy, rtol=1e-6, atol=1e-6 * abs(ref.energy))
    assert_allclose(got.virial, ref.virial, atol=1e-5 * np.abs(ref.virial).max())


def test_numpy_kspace_reference_agrees_with_ewald():
    """The test's own k-sum and A's reciprocal: two independent codes of the same formula."""
    pos, mu, box = _system(30, (5.0, 5.0, 7.0), seed=2)
    alpha = 1.0
    km = _kmax(box, alpha, tol=1e-12)
    E, F = _numpy_kspace(pos, mu, box, alpha, km)
    ref = ewald.reciprocal(pos, mu, box, alpha=alpha, k_max=(km[0] + 2, km[1] + 2, km[2] + 2), prefactor=1.0)
    assert_allclose(ref.energy, E, rtol=1e-10)
    assert_allclose(ref.forces, F, atol=1e-9 * np.abs(F).max())
    got = pme.reciprocal(pos, mu, box, alpha=alpha, mesh=(32, 32, 40), order=8, prefactor=1.0)
    assert_allclose(got.energy, E, rtol=1e-6)


def test_error_decreases_with_mesh_and_order():
    pos, mu, box = _system(60, (5.0, 5.0, 7.5), seed=3)
    alpha = 1.2
    ref = ewald.reciprocal(pos, mu, box, alpha=alpha, k_max=_kmax(box, alpha), prefactor=1.0)

    def err(m, p):
        mesh = (m, m, int(1.5 * m))
        got = pme.reciprocal(pos, mu, box, alpha=alpha, mesh=mesh, order=p, prefactor=1.0)
        return _rms(got.forces - ref.forces) / _rms(ref.forces)

    by_mesh = [err(m, 5) for m in (12, 16, 24, 32)]
    by_order = [err(20, p) for p in (3, 4, 5, 6, 7, 8)]
    assert all(a > 1.5 * b for a, b in zip(by_mesh, by_mesh[1:])), by_mesh
    assert all(a > 1.2 * b for a, b in zip(by_order, by_order[1:])), by_order


def test_forces_are_minus_gradient():
    pos, mu, box = _system(40, (5.0, 5.0, 8.0), seed=4)
    kw = dict(alpha=1.0, mesh=(16, 16, 24), order=5, prefactor=1.0)
    res = pme.reciprocal(pos, mu, box, **kw)
    h = 1e-5
    for i, a in [(0, 0), (3, 1), (7, 2), (11, 2)]:
        p1, p2 = pos.copy(), pos.copy()
        p1[i, a] += h
        p2[i, a] -= h
        fd = -(pme.reciprocal(p1, mu, box, **kw).energy - pme.reciprocal(p2, mu, box, **kw).energy) / (2 * h)
        assert_allclose(res.forces[i, a], fd, rtol=1e-6, atol=1e-7 * _rms(res.forces))


@pytest.mark.parametrize("shape", ["cubic", "c/a=2", "c/a=0.4"])
def test_virial_is_minus_strain_derivative(shape):
    """W_aa = -dE/d eps_aa for L_a -> (1 + eps) L_a with positions scaled along (fixed mesh)."""
    pos, mu, box = _system(40, BOXES[shape], seed=5)
    kw = dict(alpha=1.0, mesh=(20, 20, 20), order=6, prefactor=1.0)
    res = pme.reciprocal(pos, mu, box, **kw)
    h = 1e-6
    for a in range(3):
        s = np.ones(3)
        s[a] = 1 + h
        ep = pme.reciprocal(pos * s, mu, box * s, **kw).energy
        s[a] = 1 - h
        em = pme.reciprocal(pos * s, mu, box * s, **kw).energy
        assert_allclose(res.virial[a, a], -(ep - em) / (2 * h), rtol=1e-6, atol=1e-8 * abs(res.energy))


def test_total_force_nearly_zero():
    pos, mu, box = _system(100, (6.0, 6.0, 6.0), seed=6)
    res = pme.reciprocal(pos, mu, box, alpha=1.2, mesh=(24, 24, 24), order=6, prefactor=1.0)
    assert np.linalg.norm(res.forces.sum(axis=0)) / len(mu) < 1e-4 * _rms(res.forces)


def test_results_identical_for_one_and_two_threads():
    pos, mu, box = _system(500, (8.0, 8.0, 8.0), seed=7)
    params = pme.PMEParams(alpha=1.3, r_cut=2.5, mesh=(20, 24, 30), order=6)
    old = numba.get_num_threads()
    out = []
    try:
        for t in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(t)
            out.append(pme.dipolar_pme(pos, mu, box, params=params, prefactor=1.0))
    finally:
        numba.set_num_threads(old)
    assert out[0].energy == out[1].energy
    assert_array_equal(out[0].forces, out[1].forces)
    assert_array_equal(out[0].virial, out[1].virial)


def test_concurrent_and_stagewise_two_thread_paths_identical(monkeypatch):
    """dipolar_pme on 2 threads: real/reciprocal run concurrently (small N) or each stage in
    parallel (large N); both give the bits of the 1-thread evaluation."""
    pos, mu, box = _system(400, (7.5, 7.5, 9.0), seed=15)
    params = pme.PMEParams(alpha=1.4, r_cut=2.4, mesh=(24, 24, 27), order=7)
    old = numba.get_num_threads()
    out = []
    try:
        numba.set_num_threads(1)
        out.append(pme.dipolar_pme(pos, mu, box, params=params, prefactor=1.0))
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        for limit in (10**6, 0):
            monkeypatch.setattr(pme, "TASK_SPLIT_MAX_N", limit)
            out.append(pme.dipolar_pme(pos, mu, box, params=params, prefactor=1.0))
        for mode in (True, False):  # explicit choice, overriding the rule by N
            monkeypatch.setattr(pme, "TASK_SPLIT_MAX_N", 0 if mode else 10**6)
            p = dataclasses.replace(params, concurrent=mode)
            out.append(pme.dipolar_pme(pos, mu, box, params=p, prefactor=1.0))
    finally:
        numba.set_num_threads(old)
    for o in out[1:]:
        assert o.energy == out[0].energy
        assert_array_equal(o.forces, out[0].forces)
        assert_array_equal(o.virial, out[0].virial)


def test_real_space_chunks_any_order_give_the_same_bits():
    """The concurrent 2-thread path hands real-space chunks to whichever thread is free: chunks
    computed one by one in reverse order give the bits of the one-call evaluation."""
    pos, mu, box = _system(500, (8.0, 8.0, 9.5), seed=21)
    alpha, rc = 1.3, 2.3
    whole = pme.real_space_cells(pos, mu, box, alpha=alpha, r_cut=rc, prefactor=1.0)
    plan = pme._fast_plan(pos, mu, box, pme._real_layout(len(mu), box, alpha, rc), alpha, rc)
    assert plan is not None
    for c in reversed(range(pme._REAL_CHUNKS)):
        plan.run(c, c + 1)
    part = plan.finish(1.0)
    assert part.energy == whole.energy
    assert_array_equal(part.forces, whole.forces)
    assert_array_equal(part.virial, whole.virial)


def test_concurrent_path_with_general_real_space_stencil():
    """A box too thin for the z-row fast path: the concurrent path runs the general real space
    whole on the helper thread; same bits as 1 thread."""
    pos, mu, box = _system(150, (13.0, 13.0, 2.2), seed=22)
    rc = 0.5 * 2.2 * 0.98
    assert not pme._real_layout(len(mu), np.asarray(box, float), 1.9, rc)[0]
    params = pme.PMEParams(alpha=1.9, r_cut=rc, mesh=(48, 48, 10), order=6, concurrent=True)
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = pme.dipolar_pme(pos, mu, box, params=params, prefactor=1.0)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = pme.dipolar_pme(pos, mu, box, params=params, prefactor=1.0)
    finally:
        numba.set_num_threads(old)
    assert two.energy == one.energy
    assert_array_equal(two.forces, one.forces)


@pytest.mark.parametrize("box, rc", [((6.0, 6.0, 6.0), None), ((4.0, 4.0, 9.0), None),
                                     ((13.0, 13.0, 2.2), None),
                                     # >= 5 cells on every axis: the z-row fast path (tabulated b, c, d)
                                     ((7.0, 7.0, 8.5), 2.2), ((6.0, 7.5, 6.0), 1.1)])
def test_real_space_cells_matches_brute_force(box, rc):
    """Cell-list real space = NumPy minimum-image pair sum (few cells per axis in the third box,
    the fast path with its periodic row shifts in the last two)."""
    pos, mu, box = _system(150, box, seed=8)
    alpha, rc = 1.3, (0.5 * min(box) * 0.98 if rc is None else rc)
    d = pos[:, None, :] - pos[None, :, :]
    d -= box * np.rint(d / box)
    r = np.linalg.norm(d, axis=2)
    np.fill_diagonal(r, np.inf)
    m = r < rc
    x = alpha * np.where(m, r, 1.0)
    rr = np.where(m, r, 1.0)
    g = 2 * x / np.sqrt(np.pi) * np.exp(-x * x)
    B = (erfc(x) + g) / rr**3
    C = (3 * erfc(x) + g * (3 + 2 * x * x)) / rr**5
    D = (15 * erfc(x) + g * (15 + 10 * x * x + 4 * x**4)) / rr**7
    mm = np.where(m, mu[:, None] * mu[None, :], 0.0)
    z = d[..., 2]
    E = 0.5 * np.sum(mm * (B - z * z * C))
    Fp = (mm * (C - z * z * D))[..., None] * d
    Fp[..., 2] += 2 * mm * C * z
    W = 0.5 * np.einsum("ija,ijb->ab", d, Fp)
    res = pme.real_space_cells(pos, mu, box, alpha=alpha, r_cut=rc, prefactor=2.0)
    # erfc comes from a cubic table of erfcx (relative error < 1e-11): tolerances 1e-9
    assert_allclose(res.energy, 2.0 * E, rtol=1e-9)
    assert_allclose(res.forces, 2.0 * Fp.sum(axis=1), atol=1e-9 * np.abs(Fp.sum(axis=1)).max())
    assert_allclose(res.virial, 2.0 * W, atol=1e-9 * np.abs(W).max())
    ref = ewald.real_space(pos, mu, box, alpha=alpha, r_cut=rc, prefactor=2.0)
    assert_allclose(res.forces, ref.forces, atol=1e-9 * np.abs(ref.forces).max())


def test_erfc_table_matches_scipy():
    x = np.linspace(0.0, 9.0, 2001)
    got = np.array([pme._erfc_from_exp(v, math.exp(-v * v), pme._ERFCX_TAB) for v in x])
    assert_allclose(got, erfc(x), rtol=5e-11, atol=0)


def test_bcd_table_matches_scipy():
    """Tabulated b, c, d of the fast real-space path against the closed forms with scipy's erfc."""
    x = np.linspace(0.0, 7.99, 3001)
    tab = pme._BCD_TAB
    k = (x * 256.0).astype(int)
    t = x * 256.0 - k
    g = 2 / np.sqrt(np.pi) * x * np.exp(-x * x)
    ref = [erfc(x) + g, 3 * erfc(x) + g * (3 + 2 * x * x), 15 * erfc(x) + g * (15 + 10 * x * x + 4 * x**4)]
    for a, f in enumerate(ref):
        c = tab[k, 4 * a: 4 * a + 4]
        got = c[:, 0] + t * (c[:, 1] + t * (c[:, 2] + t * c[:, 3]))
        assert_allclose(got, f, rtol=1e-7, atol=1e-11 * f[0])


@pytest.mark.parametrize("boundary", ["tinfoil", "vacuum-box"])
def test_dipolar_pme_matches_ewald_dipolar(boundary):
    pos, mu, box = _system(120, (6.0, 6.0, 9.0), seed=9)
    alpha, rc = 1.2, 2.9
    ep = ewald.EwaldParams(alpha=alpha, r_cut=rc, k_max=_kmax(box, alpha))
    ref = ewald.dipolar(pos, mu, box, params=ep, boundary=boundary, prefactor=1.0)
    pp = pme.PMEParams(alpha=alpha, r_cut=rc, mesh=(32, 32, 48), order=7)
    got = pme.dipolar_pme(pos, mu, box, params=pp, boundary=boundary, prefactor=1.0)
    # the vacuum-box surface term cancels most of the energy: compare on the tin-foil scale
    tin = ewald.dipolar(pos, mu, box, params=ep, boundary="tinfoil", prefactor=1.0)
    assert_allclose(got.energy, ref.energy, atol=1e-6 * abs(tin.energy))
    assert _rms(got.forces - ref.forces) < 1e-5 * _rms(ref.forces)
    assert_allclose(got.virial, ref.virial, atol=1e-5 * np.abs(ref.virial).max())


def test_parameters_change_the_result():
    pos, mu, box = _system(30, (5.0, 5.0, 5.0), seed=10)
    base = dict(alpha=1.0, mesh=(16, 16, 16), order=5, prefactor=1.0)
    e0 = pme.reciprocal(pos, mu, box, **base).energy
    for k, v in [("alpha", 1.3), ("mesh", (16, 16, 20)), ("order", 4), ("prefactor", 2.0)]:
        assert pme.reciprocal(pos, mu, box, **{**base, k: v}).energy != e0, k


def test_bspline_weights_match_recursion():
    def M(n, x):
        if n == 2:
            return np.where((x >= 0) & (x <= 2), 1 - np.abs(x - 1), 0.0)
        return x / (n - 1) * M(n - 1, x) + (n - x) / (n - 1) * M(n - 1, x - 1)

    for p in (3, 4, 6, 8):
        th, dth = np.zeros(p), np.zeros(p)
        pme._bspline_row(0.37, p, th, dth)
        x = 0.37 + np.arange(p)
        assert_allclose(th, M(p, x), atol=1e-15)
        assert_allclose(dth, (M(p, x + 1e-6) - M(p, x - 1e-6)) / 2e-6, atol=1e-8)
        assert_allclose(th.sum(), 1.0, rtol=1e-14)


def test_tune_meets_accuracy_on_random_system():
    pos, mu, box = _system(200, (7.0, 7.0, 7.0), seed=11)
    acc = 1e-4
    prm = pme.tune(box, len(mu), float(np.sqrt(np.mean(mu**2))), accuracy=acc, prefactor=1.0)
    ref_p = ewald.EwaldParams(alpha=1.0, r_cut=3.49, k_max=_kmax(box, 1.0))
    ref = ewald.dipolar(pos, mu, box, params=ref_p, boundary="tinfoil", prefactor=1.0)
    got = pme.dipolar_pme(pos, mu, box, params=prm, prefactor=1.0)
    scale = pme.force_scale(box, len(mu), float(np.sqrt(np.mean(mu**2))), prefactor=1.0)
    assert _rms(got.forces - ref.forces) / scale < acc


def test_tune_on_two_threads_chooses_the_cheaper_way_to_use_them():
    """tune(threads=2) stores how the two threads are used (1 thread: no choice); the pick is the
    cheaper mode by the cost model, and no 2-thread estimate exceeds the 1-thread one."""
    for n, L in ((1024, 8.0), (8192, 16.0)):
        box = np.full(3, L)
        one = pme.tune(box, n, 1.0, accuracy=1e-4, prefactor=1.0, threads=1)
        two = pme.tune(box, n, 1.0, accuracy=1e-4, prefactor=1.0, threads=2)
        assert one.concurrent is None and isinstance(two.concurrent, bool)
        other = pme._cost_ms(box, n, two.r_cut, two.mesh, two.order, 2, not two.concurrent)
        assert two.est_time_ms <= other
        assert two.est_time_ms < one.est_time_ms


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(mesh=(16, 16), order=5), "mesh must be three ints"),
        (dict(mesh=(16, 16, 3), order=3), "mesh must be three ints >= 4"),
        (dict(mesh=(16, 16, 6), order=7), "at least the B-spline order"),
        (dict(mesh=(16, 16, 16), order=2), "order must be an int in 3..12"),
        (dict(mesh=(16, 16, 16), order=5, alpha=-1.0), "alpha must be > 0"),
    ],
)
def test_reciprocal_rejects_bad_input(kwargs, match):
    pos, mu, box = _system(5, (4.0, 4.0, 4.0), seed=12)
    kw = dict(alpha=1.0, prefactor=1.0)
    kw.update(kwargs)
    with pytest.raises(ValueError, match=match):
        pme.reciprocal(pos, mu, box, **kw)


def test_real_space_rejects_coincident_dipoles():
    pos, mu, box = _system(5, (4.0, 4.0, 4.0), seed=14)
    pos[3] = pos[1]
    with pytest.raises(ValueError, match="positions overlap exactly"):
        pme.real_space_cells(pos, mu, box, alpha=1.0, r_cut=1.9, prefactor=1.0)


def test_dipolar_pme_concurrent_path_reports_overlap_and_restores_threads():
    pos, mu, box = _system(200, (6.0, 6.0, 6.0), seed=16)
    pos[5] = pos[7]
    params = pme.PMEParams(alpha=1.3, r_cut=2.5, mesh=(20, 20, 20), order=6)
    old = numba.get_num_threads()
    t = min(2, numba.config.NUMBA_NUM_THREADS)
    try:
        numba.set_num_threads(t)
        with pytest.raises(ValueError, match="positions overlap exactly"):
            pme.dipolar_pme(pos, mu, box, params=params, prefactor=1.0)
        assert numba.get_num_threads() == t
    finally:
        numba.set_num_threads(old)


def test_real_space_rejects_long_cutoff():
    pos, mu, box = _system(5, (4.0, 4.0, 4.0), seed=13)
    with pytest.raises(ValueError, match="r_cut must be in"):
        pme.real_space_cells(pos, mu, box, alpha=1.0, r_cut=2.5, prefactor=1.0)


def test_bench_systems_have_the_issue_geometry():
    """pipeline.bench systems: BCC with a^2 c = 1 (volume 1/2 per site), each site moved by 0.05."""
    from pipeline import bench

    for ca in (1.0, 2.0):
        pos, mu, box = bench.bcc_system(3, c_over_a=ca, seed=1)
        assert pos.shape == (54, 3) and np.all(mu == 1.0)
        assert_allclose(np.prod(box), 54 / 2, rtol=1e-12)
        assert_allclose(box[2] / box[0], ca, rtol=1e-12)
        a = ca ** (-1.0 / 3.0)
        g = np.arange(3)
        s = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3).astype(float)
        sites = np.concatenate([s, s + 0.5]) * np.array([a, a, a * ca])
        d = pos - sites
        d -= box * np.rint(d / box)
        assert_allclose(np.linalg.norm(d, axis=1), 0.05, rtol=1e-9)
    assert bench.anchor_ms("bcc1024", 1e-4, 1) == [("lammps pppm/dipole order 7", 9.98)]
