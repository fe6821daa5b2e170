"""Finite-size analysis (pipeline.analysis.finite_size) on synthetic cubes with known answers, the
closed forms it quotes, and the two figures from small real cubes."""
from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr
from numpy.testing import assert_allclose
from scipy import stats

from pipeline.analysis import finite_size as fs

SIZES = np.array([128, 256, 512, 1024, 2048, 4096, 8192, 16384, 32768, 65536, 131072])
BOUNDARIES = ["tinfoil", "vacuum-box"]


def synthetic_cube(rng, *, S_inf=2.0e-21, a=-1.5e-19, exponent=1.0, s128=1.5e-21, seeds=32,
                   sizes=SIZES, offset=3.98e-21):
    """A linear-scene cube whose seed values are S_inf + a N^-p + noise of known standard
    deviation s128 sqrt(128/N) (self-averaging); the frozen part is -S_inf/2 + a/N plus its own
    noise, the relaxation part the rest; vacuum-box is tinfoil + offset (a fixed shape term)."""
    n = len(sizes)
    noise_sd = s128 * np.sqrt(128.0 / sizes)[:, None]
    total = S_inf + a * sizes[:, None] ** -exponent + noise_sd * rng.standard_normal((n, seeds))
    frozen = -S_inf / 2 + a / sizes[:, None] + noise_sd * rng.standard_normal((n, seeds))
    relax = total - frozen
    stack = lambda v: np.stack([v, v + offset * (v is not relax)], axis=-1)  # noqa: E731
    dims = ("N", "seed", "boundary")
    ds = xr.Dataset(
        {"strain_coefficient": (dims, stack(total)),
         "strain_coefficient_frozen": (dims, stack(frozen)),
         "strain_coefficient_relaxation": (dims, stack(relax)),
         "strain_coefficient_err": (dims, np.full((n, seeds, 2), 3e-25)),
         "status": (("N", "seed"), np.full((n, seeds), "converged", dtype=object))},
        coords={"N": sizes, "seed": np.arange(seeds), "boundary": BOUNDARIES})
    return ds


# --- seed statistics -------------------------------------------------------------------------

def test_excluded_statuses_are_left_out_and_counted():
    rng = np.random.default_rng(1)
    ds = synthetic_cube(rng, seeds=8, sizes=np.array([128, 512, 2048]))
    status = ds["status"].values.copy()
    status[0, 1] = "failed"
    status[0, 2] = "contact"          # an equilibrium, but not the linear-response one asked
    status[1, 0] = "not-converged"
    status[1, 5] = "missing"
    ds["status"] = (("N", "seed"), status)
    # garbage in the excluded tasks must not reach the mean
    for v in fs.PARTS.values():
        ds[v][0, 1, :] = np.nan
        ds[v][0, 2, :] = 1.0
        ds[v][1, 0, :] = 0.0
        ds[v][1, 5, :] = -7.0
    ds["strain_coefficient"][2, 3, :] = np.nan  # converged but no value: excluded and counted
    st = fs.seed_statistics(ds)
    keep = status == "converged"
    for part, var in fs.PARTS.items():
        vals = ds[var].sel(boundary="tinfoil").values
        for i in range(3):
            ok = keep[i] & np.isfinite(vals[i])
            assert_allclose(st["mean"].sel(part=part, boundary="tinfoil").values[i],
                            vals[i][ok].mean(), rtol=1e-13)
            assert_allclose(st["sem"].sel(part=part, boundary="tinfoil").values[i],
                            vals[i][ok].std(ddof=1) / math.sqrt(ok.sum()), rtol=1e-12)
    n_used = st["n_used"].sel(part="total", boundary="tinfoil").values
    assert list(n_used) == [6, 6, 7]
    assert list(st["n_excluded"].sel(part="total", boundary="tinfoil").values) == [2, 2, 1]
    ex = st["excluded"].sel(boundary="tinfoil")
    counts = {str(s): list(ex.sel(excluded_status=s).values) for s in ex["excluded_status"].values}
    assert counts == {"contact": [1, 0, 0], "failed": [1, 0, 0], "missing": [0, 1, 0],
                      "not-converged": [0, 1, 0], "non-finite": [0, 0, 1]}
    assert "excluded: 1 contact, 1 failed, 1 missing, 1 not-converged, 1 non-finite" \
        in fs.excluded_text(st.sel(boundary="tinfoil"))


def test_not_a_linear_cube_is_refused():
    with pytest.raises(ValueError, match="not a linear-scene cube: missing strain_coefficient"):
        fs.seed_statistics(xr.Dataset({"strain": ("N", [1.0])}))


# --- fits ------------------------------------------------------------------------------------

def test_noise_free_data_are_fitted_exactly():
    y = 2e-21 - 3e-19 / SIZES + 5e-17 / SIZES**2
    f = fs.fit_finite_size(SIZES, y, np.full(len(SIZES), 1e-23), (1.0, 2.0))
    assert_allclose(f.coefficients, [2e-21, -3e-19, 5e-17], rtol=1e-8)
    assert f.chi2 < 1e-12 and f.dof == len(SIZES) - 3 and not f.scaled
    assert_allclose(f.predict(SIZES), y, rtol=1e-9)


def test_fit_is_weighted_least_squares():
    # three points, straight line in 1/N, one with a 10x larger error: against the closed-form
    # weighted solution of the 2x2 normal equations
    N = np.array([100.0, 200.0, 400.0])
    y = np.array([1.0, 2.0, 2.2])
    e = np.array([0.1, 1.0, 0.1])
    w = 1 / e**2
    x = 1 / N
    sw, sx, sy, sxx, sxy = w.sum(), (w * x).sum(), (w * y).sum(), (w * x * x).sum(), \
        (w * x * y).sum()
    det = sw * sxx - sx**2
    b = (sw * sxy - sx * sy) / det
    a = (sy - b * sx) / sw
    f = fs.fit_finite_size(N, y, e)
    chi2 = float(np.sum(w * (y - a - b * x) ** 2))
    assert_allclose(f.coefficients, [a, b], rtol=1e-10)
    assert_allclose(f.chi2, chi2, rtol=1e-10)
    scale = chi2 / 1 if chi2 > 1 else 1.0
    assert_allclose(f.S_inf_err, math.sqrt(sxx / det * scale), rtol=1e-10)
    assert f.scaled == (chi2 > 1)


def test_extrapolation_is_calibrated_on_synthetic_cubes():
    """S_inf + a/N + noise, 32 seeds per size: the 1/N fit recovers S_inf within its stated
    error in ~68 % of the draws and within two errors in ~95 % (pulls of unit spread)."""
    rng = np.random.default_rng(20261216)
    S_inf, pulls, chosen = 2.0e-21, [], []
    for _ in range(200):
        st = fs.seed_statistics(synthetic_cube(rng, S_inf=S_inf))
        ex = fs.extrapolate(st, "total", "tinfoil")
        f = ex.fits["1/N"]
        pulls.append((f.S_inf - S_inf) / f.S_inf_err)
        chosen.append(ex.chosen)
    pulls = np.asarray(pulls)
    inside1, inside2 = np.mean(np.abs(pulls) < 1), np.mean(np.abs(pulls) < 2)
    # binomial spread of a fraction over 200 draws: ~0.033 at 68 %, ~0.015 at 95 %
    assert 0.58 <= inside1 <= 0.78, inside1
    assert inside2 >= 0.90, inside2
    assert 0.8 <= np.std(pulls) <= 1.2 and abs(np.mean(pulls)) < 0.25
    # the data choose the model they were drawn from, most of the time
    assert chosen.count("1/N") / len(chosen) > 0.5


def test_the_data_choose_a_slow_correction_when_there_is_one():
    rng = np.random.default_rng(5)
    st = fs.seed_statistics(synthetic_cube(rng, S_inf=1e-21, a=-4e-20, exponent=1 / 3,
                                           s128=0.5e-21))
    ex = fs.extrapolate(st, "total", "tinfoil")
    assert ex.chosen == "N^-1/3"
    assert not ex.fits["1/N"].acceptable        # the wrong exponent fails its chi^2
    f = ex.best
    assert abs(f.S_inf - 1e-21) < 3 * f.S_inf_err


def test_boundary_offset_moves_only_the_extrapolated_value():
    rng = np.random.default_rng(3)
    st = fs.seed_statistics(synthetic_cube(rng, offset=3.98e-21))
    a = fs.extrapolate(st, "frozen", "tinfoil").fits["1/N"]
    b = fs.extrapolate(st, "frozen", "vacuum-box").fits["1/N"]
    assert_allclose(b.S_inf - a.S_inf, 3.98e-21, rtol=1e-9)
    assert_allclose(b.S_inf_err, a.S_inf_err, rtol=1e-9)


def test_sign_confidence_is_the_normal_tail():
    N = SIZES.astype(float)
    e = np.full(len(N), 1e-22)
    f = fs.fit_finite_size(N, 3e-22 + 0 / N, e, (1.0,))   # chi2 = 0: no scaling
    s = f.sign()
    assert_allclose(s["z"], 3e-22 / f.S_inf_err, rtol=1e-12)
    assert_allclose(s["p_positive"], stats.norm.cdf(s["z"]), rtol=1e-12)
    assert s["sign"] == (1 if s["p_positive"] >= 0.95 else 0)
    # scaled errors use Student's t with the fit's degrees of freedom
    y = 3e-22 + np.where(np.arange(len(N)) % 2, 3e-22, -3e-22)
    g = fs.fit_finite_size(N, y, e, (1.0,))
    assert g.scaled
    assert_allclose(g.sign()["p_positive"], stats.t(g.dof).cdf(g.S_inf / g.S_inf_err))


def test_fewer_sizes_than_parameters_is_refused():
    with pytest.raises(ValueError, match="2 usable sizes for a 3-parameter fit"):
        fs.fit_finite_size([128, 256], [1.0, 2.0], [0.1, 0.1], (1.0, 2.0))
    fits = fs.fit_models([128, 256], [1.0, 2.0], [0.1, 0.1])
    assert "1/N + 1/N^2" not in fits and "1/N" in fits


# --- disorder --------------------------------------------------------------------------------

def test_crossing_and_its_error_by_propagation():
    # two points (-1 +- e, +1 +- e): the crossing 0.5 with error sqrt(e^2/4 + e^2/4)/2 from
    # x_c = x_a - y_a (x_b - x_a)/(y_b - y_a) linearised
    e = 0.01
    c = fs.crossing([0.0, 1.0], [-1.0, 1.0], [e, e], draws=4000)
    assert_allclose(c["x_mean"], 0.5)
    assert c["fraction"] == 1.0
    assert_allclose(c["x_err"], math.sqrt(0.5) * e / 2, rtol=0.1)
    none = fs.crossing([0.0, 1.0, 2.0], [1.0, 2.0, 3.0], [0.01] * 3, draws=200)
    assert math.isnan(none["x_mean"]) and none["fraction"] == 0.0


def test_approach_finds_where_the_curve_meets_the_reference():
    x = np.linspace(0, 1.4, 15)
    m = -5.0 + 5.0 * np.exp(-x / 0.2)   # meets -5 at large x
    a = fs.approach(x, m, np.full(15, 0.1), -5.0, 0.05)
    z_expected = (m + 5.0) / math.hypot(0.1, 0.05)
    assert_allclose(a["z"], z_expected)
    first = x[np.flatnonzero(np.abs(z_expected) <= 2)[0]]
    assert_allclose(a["x_from"], first)


def test_random_reference_is_taken_at_delta_zero_and_the_trend_tested():
    """A disorder cube whose random row drifts with delta (slope -0.4 per sigma): the reference
    is the delta = 0 row, the pooled mean is biased, and the straight-line fit finds the slope."""
    rng = np.random.default_rng(11)
    deltas = np.linspace(0, 1.4, 15)
    seeds = 64
    base = 3.0 - 0.4 * deltas[:, None] + 0.5 * rng.standard_normal((15, seeds))
    data = np.stack([base, base - 20.0], axis=0)           # lattice: random, sc
    dims = ("lattice", "delta", "seed")
    ds = xr.Dataset({v: (dims, data) for v in fs.PARTS.values()}
                    | {"status": (dims, np.full(data.shape, "converged", dtype=object))},
                    coords={"lattice": ["random", "sc"], "delta": deltas,
                            "seed": np.arange(seeds)})
    m, e, n, n_ex, d0 = fs.reference_of(ds)
    assert d0 == 0.0 and n == seeds and n_ex == 0
    assert_allclose(m, base[0].mean(), rtol=1e-12)
    pooled = fs.pooled_reference(ds)
    assert_allclose(pooled[0], base.mean(), rtol=1e-12) and pooled[2] == 15 * seeds
    t = fs.delta_trend(fs.seed_statistics(ds))
    assert abs(t.coefficients[1] + 0.4) < 3 * math.sqrt(t.cov[1, 1])
    assert abs(t.coefficients[1]) > 3 * math.sqrt(t.cov[1, 1])   # the drift is detected


# --- closed forms ----------------------------------------------------------------------------

def _spheroid_Nz(m):
    """Depolarising factor along the axis of a prolate spheroid of axis ratio m > 1."""
    s = math.sqrt(m * m - 1)
    return (m / (2 * s) * math.log((m + s) / (m - s)) - 1) / (m * m - 1)


def test_correlation_hole_coefficient_from_the_ellipsoidal_cavity():
    """-rho^2 mu^2 / (5 eps0 eps_m Y): the energy per particle of a dipole in its correlation
    hole, -(rho mu^2 / (2 eps0 eps_m)) N_z, with the hole stretched affinely at constant volume
    (axis ratio (1 + eps)^(3/2)); dN_z/deps from the spheroid's closed form by differences."""
    from kernel.constants import EPS0
    eta, sigma, eps_p, eps_m, Y, E = 0.0083, 200e-9, 100.0, 2.0, 102172.1349, 100e6
    mu = 4 * math.pi * EPS0 * (sigma / 2) ** 3 * (eps_p - eps_m) / (eps_p + 2 * eps_m) * E
    rho = eta / (math.pi * sigma**3 / 6)
    h = 1e-4
    dNz = (_spheroid_Nz((1 + h) ** 1.5) - 1 / 3) / h
    assert_allclose(dNz, -0.4, rtol=1e-3)
    expected = -(rho**2 * mu**2 / (2 * EPS0 * eps_m)) * (-dNz) / (Y * E**2)
    ds = xr.Dataset({"mu": ("seed", [mu] * 3), "Y_relaxed": ("seed", [Y] * 3),
                     "status": ("seed", ["converged"] * 3)},
                    attrs={"E": E, "eta": eta, "sigma": sigma, "eps_m": eps_m})
    assert_allclose(fs.correlation_hole_coefficient(ds), expected, rtol=1e-3)
    assert_allclose(fs.correlation_hole_coefficient(ds), -4.772e-21, rtol=1e-3)


def test_a_uniform_shell_exerts_no_virial_anisotropy():
    """Eqn 48's pair force on a shell of aligned dipoles (its hemisphere averages, eqns 49-52,
    are checked in test_theory.py): the virial anisotropy
    r_z F_z - (r_x F_x + r_y F_y)/2 is proportional to 6 c^2 - 7.5 c^4 - 0.5 (c = cos theta),
    whose average over the sphere is 0 (Gauss-Legendre, exact for polynomials)."""
    c, w = np.polynomial.legendre.leggauss(8)
    s2 = 1 - c**2
    # force direction of eqn 48: (1 - 5 c^2) e_r + 2 c e_z; virial components r_a F_a / r
    rz_fz = c * ((1 - 5 * c**2) * c + 2 * c)
    rxy_fxy = (1 - 5 * c**2) * s2
    anis = rz_fz - rxy_fxy / 2
    assert_allclose(anis, 6 * c**2 - 7.5 * c**4 - 0.5, atol=1e-14)
    assert abs(np.sum(w * anis) / 2) < 1e-14
    # <c^2> = 1/3 and <c^4> = 1/5: 6/3 - 7.5/5 - 1/2 = 0 exactly
    assert_allclose([np.sum(w * c**2) / 2, np.sum(w * c**4) / 2], [1 / 3, 1 / 5], rtol=1e-14)


# --- figures from small real cubes -----------------------------------------------------------

@pytest.fixture(scope="module")
def real_cubes(tmp_path_factory):
    """A small finite-size cube (random N = 64, 128, 256, 3 seeds) and a small disorder cube
    (SC and random, delta 0 and 0.5, N = 125/128, 3 seeds), run through the campaign runner."""
    from pipeline import api
    root = tmp_path_factory.mktemp("fs")
    results = root / "results"
    common = ("params: {E: 100.0e6, eta: 0.0083, Y: 1.0e5, eps_p: 100.0, eps_m: 2.0"
              "%s}\nseeds: 3\n")
    (root / "finite-size.yaml").write_text(
        "name: finite-size\nscene: linear\ngrid: {N: [64, 128, 256]}\n"
        + common % ", lattice: random")
    (root / "finite-size-disorder.yaml").write_text(
        "name: finite-size-disorder\nscene: linear\ngrid: {lattice: [sc, random], "
        "delta: [0.0, 0.5]}\n" + common % ", N: 128")
    cubes = {name: api.run_campaign(root / f"{name}.yaml", workers=1, results=results,
                                    progress=False)
             for name in ("finite-size", "finite-size-disorder")}
    return results, cubes


def _texts(fig):
    from matplotlib.text import Text
    return [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]


@pytest.mark.parametrize("name", ["finite-size", "finite-size-disorder"])
def test_figure_renders_from_a_real_cube(real_cubes, name):
    import re

    from pipeline import figures
    from pipeline.figures.style import DOUBLE, MIN_FONT_PT, style
    results, cubes = real_cubes
    assert set(np.unique(cubes[name]["status"].values.astype(str))) == {"converged"}
    paths = figures.make_figure(name, results, dpi=50)
    assert sorted(p.name for p in paths) == [f"{name}.caption.md", f"{name}.pdf", f"{name}.png"]
    assert all(p.stat().st_size > 2000 for p in paths if p.suffix != ".md")
    with xr.open_dataset(results / f"{name}.nc") as ds:
        ds.load()
    with style():
        fig = figures.FIGURES[name](ds)
    assert fig.get_figwidth() == DOUBLE
    assert not [t.get_text() for t in _texts(fig) if t.get_fontsize() < MIN_FONT_PT]
    letters = [m.group(1) for ax in fig.axes
               for m in [re.match(r"\((\w)\) ", ax.get_title(loc="left"))] if m]
    assert letters == sorted(set(letters)) and letters
    from figure_rules import problems
    assert problems(fig) == []      # the journal rules (tests/figure_rules.py)
    legend = " ".join(t.get_text() for lg in fig.legends for t in lg.get_texts())
    if name == "finite-size":
        assert "correlation hole" in legend and "frozen structure" in legend
        assert "relaxation" in legend
    else:
        # the random composite at the same N, and the extrapolated band from the cube beside
        assert "random, same $N$" in legend and r"$N\to\infty$" in legend


def test_disorder_figure_says_when_the_finite_size_cube_is_missing(real_cubes, tmp_path):
    from pipeline import figures
    from pipeline.figures.style import style
    results, _ = real_cubes
    import shutil
    shutil.copy(results / "finite-size-disorder.nc", tmp_path / "finite-size-disorder.nc")
    with xr.open_dataset(tmp_path / "finite-size-disorder.nc") as ds:
        ds.load()
    with style():
        fig = figures.fig_finite_size_disorder(ds)
    from pipeline.figures.style import caption_lines
    assert any("no finite-size cube beside this one" in line for line in caption_lines(fig))


def test_boundary_groups_of_a_real_cube(real_cubes):
    """tinfoil, vacuum-sphere and slab coincide (fixed shapes add no anisotropy); vacuum-box and
    vacuum-box-center differ from tinfoil in the frozen part only, by the shape derivative of
    their depolarising factor: (5/2) Sigma_hole dD/deps per task (docs/random-composites.md)."""
    from kernel.dipolar import depolarisation_factor
    _, cubes = real_cubes
    ds = cubes["finite-size"]
    groups = fs.boundary_groups(ds)
    assert groups == [["tinfoil", "vacuum-sphere", "slab"], ["vacuum-box"],
                      ["vacuum-box-center"]]
    assert_allclose(ds["strain_coefficient_relaxation"].sel(boundary="vacuum-box"),
                    ds["strain_coefficient_relaxation"].sel(boundary="tinfoil"), rtol=1e-12)
    hole = fs.correlation_hole_coefficient(ds)

    def box(e):
        return np.array([(1 + e) ** -0.5, (1 + e) ** -0.5, 1 + e])
    for b in ("vacuum-box", "vacuum-box-center"):
        h = 1e-6
        dD = (depolarisation_factor(box(h), b)[0] - depolarisation_factor(box(-h), b)[0]) / (2 * h)
        shift = (ds["strain_coefficient_frozen"].sel(boundary=b)
                 - ds["strain_coefficient_frozen"].sel(boundary="tinfoil"))
        assert_allclose(shift.values, 2.5 * hole * dD, rtol=1e-6)


def test_linear_memory_estimate_bounds_the_measured_peaks():
    """pipeline.campaign.limits' model of the linear scene against the peaks measured with
    benchmarks/finite_size_timing.py (resident memory above the warmed-up process)."""
    from pipeline.campaign.limits import task_memory
    for n, peak in ((8192, 39e6), (65536, 362e6), (131072, 633e6)):
        assert peak < task_memory("linear", n) < 3 * peak + 0.5e9
