"""The strong regime's figures (fig6-strong, coupling) read back against the synthetic cubes'
known values, and the scale invariance behind the coupling figure, derived here:

At a fixed structure the quasi-static (T = 0) balance has three forces: dipolar, proportional to
mu^2 / (eps0 eps_m) ~ E^2 / eps_m (eqn 15: mu = 4 pi eps0 R^3 beta E), springs, chi ~ Y (the
calibration is linear in Y), and the core, whose force scale F_c = max(2 x the head-to-tail
contact force, chi sigma) follows the larger of the two. Under (Y, E) -> (lam Y, sqrt(lam) E)
every force is multiplied by lam at every configuration, so the minimum-energy positions, the
box at P_z = P_xy and the contact set are unchanged, and so are the solver's criteria (f_tol is
the larger of strain_tol chi l and the relative Ewald error, both ~ lam). The strain is a
function of g ~ E^2 / Y alone, contacts included. The test below solves a structure with
many pairs held at two (Y, E) with equal g and compares the strains within their errors.
"""
import math

import numpy as np
import pytest
import xarray as xr

from pipeline import figures
from pipeline.figures.make import _companions, make_figure
from pipeline.figures.style import caption_lines, style
from matplotlib.container import ErrorbarContainer

from figure_cubes import (STRONG_E, _g_independent, cube_coupling, cube_fig6_strong,
                          cube_fig6_strong_md)
from figure_rules import problems, read_value

EPS0 = 8.8541878128e-12


def _draw(name, cube, **kw):
    with style():
        return figures.figure_function(name)(cube, **kw)


def _container(ax, label):
    found = [c for c in ax.containers if isinstance(c, ErrorbarContainer)
             and c.get_label() == label]
    assert len(found) == 1, (label, [c.get_label() for c in ax.containers])
    return found[0]


def _point(container, x):
    """(y, half length of the error bar) of the point at abscissa x of an errorbar series."""
    line, _, bars = container.lines
    xs, ys = np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)
    (i,) = np.flatnonzero(np.isclose(xs, x, rtol=1e-12, atol=0))
    err = np.nan
    if bars:
        seg = np.asarray(bars[0].get_segments()[i], float)
        err = 0.5 * abs(seg[1, 1] - seg[0, 1])
    return ys[i], err


def _strain_panel(fig, k=0):
    return [ax for ax in fig.axes if ax.get_title(loc="left").startswith(
        f"({'abcdefghijkl'[k]}) strain")][0]


# ------------------------------------------------------------------------------ fig6-strong
def test_random_means_keep_statuses_apart_and_leave_out_non_equilibria():
    """Y = 300 Pa, 250 MV/m, random: contact seeds -10 % and -20 %, a converged +5 % and a
    not-converged +90 % poison. The contact mean is -15 % with the standard error
    std(-10, -20)/sqrt 2 = 5 % (with strain_err 0.1 % per task in quadrature: sqrt(0.1^2 +
    0.1^2)/2), the converged mean 5 % +- 0.1 %; 90 % is drawn nowhere."""
    fig = _draw("fig6-strong", cube_fig6_strong())
    ax = _strain_panel(fig)
    y, e = _point(_container(ax, "random, pairs in contact"), 250)
    sem = np.std([-10.0, -20.0], ddof=1) / math.sqrt(2)
    assert y == pytest.approx(-15.0, rel=1e-12)
    assert e == pytest.approx(math.hypot(sem, math.sqrt(2 * 0.1 ** 2) / 2), rel=1e-9)
    y, e = _point(_container(ax, "random"), 250)
    assert (y, e) == (pytest.approx(5.0, rel=1e-12), pytest.approx(0.1, rel=1e-9))
    for c in ax.containers:
        assert not np.any(np.isclose(c.lines[0].get_ydata(), 90.0))
    assert read_value(ax, -15.0) == pytest.approx(-0.15, rel=1e-9)
    assert any("random at $Y$ = 300 Pa: 1 not-converged" in ln for ln in caption_lines(fig))


def test_contact_and_contact_free_are_different_marks():
    fig = _draw("fig6-strong", cube_fig6_strong())
    ax = _strain_panel(fig)
    contact = _container(ax, "random, pairs in contact").lines[0]
    free = _container(ax, "random").lines[0]
    assert contact.get_markerfacecolor() == "white" and contact.get_linestyle() == "--"
    assert free.get_markerfacecolor() != "white" and free.get_linestyle() == "-"


def test_a_perfect_lattice_counts_once_in_its_mean():
    """BCC is one task stored for 4 seeds: its error is its own strain_err (0.1 %), not
    sqrt(4 x 0.1^2)/4 = 0.05 % as four independent seeds would give."""
    fig = _draw("fig6-strong", cube_fig6_strong())
    y, e = _point(_container(_strain_panel(fig), "BCC"), 250)
    assert y == pytest.approx(100 * 0.2 * 3e-4 * 1e5 / 300, rel=1e-12)
    assert e == pytest.approx(0.1, rel=1e-9)


def test_structure_panels_average_the_equilibria_only():
    """cluster_fraction of the random seeds at 300 Pa, 250 MV/m: 0.6, 0.4 (contact), 0
    (converged) and a 0.99 poison (not-converged): mean 1/3, error std/sqrt 3."""
    fig = _draw("fig6-strong", cube_fig6_strong())
    ax = [a for a in fig.axes if a.get_title(loc="left").startswith("(b) clusters")][0]
    star = [c for c in ax.containers if c.lines[0].get_marker() == "*"][0]
    y, e = _point(star, 250)
    assert y == pytest.approx(1 / 3, rel=1e-12)
    assert e == pytest.approx(np.std([0.6, 0.4, 0.0], ddof=1) / math.sqrt(3), rel=1e-9)
    pairs = [a for a in fig.axes if a.get_title(loc="left").startswith("(c) contacts")][0]
    star = [c for c in pairs.containers if c.lines[0].get_marker() == "*"][0]
    assert _point(star, 250)[0] == pytest.approx((64 + 32 + 0) / 3 / 128, rel=1e-12)


def test_md_cube_is_drawn_as_a_second_mark(tmp_path):
    fig = _draw("fig6-strong", cube_fig6_strong(), md=cube_fig6_strong_md())
    ax = _strain_panel(fig)
    md = _container(ax, "random, md, pairs in contact")
    assert md.lines[0].get_marker() == "D"
    assert _point(md, 250)[0] == pytest.approx(-15.0, rel=1e-12)
    assert problems(fig) == []
    cube_fig6_strong().to_netcdf(tmp_path / "fig6-strong.nc")
    cube_fig6_strong_md().to_netcdf(tmp_path / "fig6-strong-md.nc")
    make_figure("fig6-strong", tmp_path, formats=("png",), dpi=40)
    text = (tmp_path / "figures" / "fig6-strong.caption.md").read_text(encoding="utf-8")
    assert "md (Appendix B protocol, cubes fig6-strong-md*): diamonds" in text


def test_the_lattices_md_cube_is_drawn_beside_the_random_one(tmp_path):
    # fig6-strong-md holds the random composite's seeds, fig6-strong-md-lattices one thermal
    # replica per lattice (no seed axis, other box steps): each series comes from its cube
    md = cube_fig6_strong_md()
    rnd, lat = md.sel(lattice=["random"]), md.sel(lattice=["bcc"]).isel(seed=0)
    rnd.to_netcdf(tmp_path / "fig6-strong-md.nc")
    lat.to_netcdf(tmp_path / "fig6-strong-md-lattices.nc")
    both = _companions("fig6-strong", tmp_path)["md"]
    assert [list(m["lattice"].values) for m in both] == [["random"], ["bcc"]]
    fig = _draw("fig6-strong", cube_fig6_strong(), md=both)
    ax = _strain_panel(fig)
    bcc = _container(ax, "BCC, md")
    assert bcc.lines[0].get_marker() == "D"
    e0 = float(lat["E"].values[0])
    assert _point(bcc, e0 / 1e6)[0] == pytest.approx(100 * float(lat["strain"].sel(E=e0, lattice="bcc").squeeze()),
                                                     rel=1e-12)
    assert _point(_container(ax, "random, md, pairs in contact"), 250)[0] == \
        pytest.approx(-15.0, rel=1e-12)
    assert problems(fig) == []
    cube_fig6_strong().to_netcdf(tmp_path / "fig6-strong.nc")
    make_figure("fig6-strong", tmp_path, formats=("png",), dpi=40)
    assert (tmp_path / "figures" / "fig6-strong.png").exists()


# ------------------------------------------------------------------------------ coupling
def _g_formula(E, Y, eta=0.0083, eps_p=100.0, eps_m=2.0, sigma=200e-9):
    """g = rho^2 mu^2 / (4 pi eps0 eps_m Y) with rho = eta / (pi sigma^3 / 6) and the bare
    dipole mu = 4 pi eps0 (sigma/2)^3 beta E (eqn 15)."""
    rho = eta / (math.pi * sigma ** 3 / 6)
    beta = (eps_p - eps_m) / (eps_p + 2 * eps_m)
    mu = 4 * math.pi * EPS0 * (sigma / 2) ** 3 * beta * E
    return rho ** 2 * mu ** 2 / (4 * math.pi * EPS0 * eps_m * Y)


@pytest.mark.parametrize("stored", [True, False])
def test_coupling_axis_is_the_dipolar_coupling(stored):
    """The abscissae of the Y = 0.1 MPa BCC series are g(E, Y) of the formula, from the stored
    variable or, without it, from the fixed parameters; at 250 MV/m g = 1.21e-4."""
    cube = cube_fig6_strong(with_coupling=stored)
    fig = _draw("coupling", cube)
    ax = fig.axes[1]
    solid = [c for c in ax.containers if c.lines[0].get_linestyle() == "-"
             and c.lines[0].get_color() == "red"][0]
    want = sorted(_g_formula(E, 1e5) for E in STRONG_E if E > 0)
    assert np.asarray(solid.lines[0].get_xdata(), float) == pytest.approx(want, rel=1e-9)
    assert _g_formula(250e6, 1e5) == pytest.approx(1.21e-4, rel=5e-3)


def test_coupling_series_collapse_and_mark_the_first_contact():
    """cube_coupling: strain = 0.5 g (BCC) contact-free below g = 1e-3 at both moduli, so the
    strain per coupling reads 0.5 on both, and the first-contact triangle sits at the smallest
    g above 1e-3 (from n_contacts; no E_first_contact stored)."""
    cube = cube_coupling()
    fig = _draw("coupling", cube)
    ax = fig.axes[0]
    for ls in ("-", "--"):
        c = [c for c in ax.containers if c.lines[0].get_linestyle() == ls
             and c.lines[0].get_color() == "red" and c.lines[0].get_markerfacecolor() == "red"]
        assert np.asarray(c[0].lines[0].get_ydata(), float) == pytest.approx(0.5, rel=1e-9)
    g = _g_independent(cube["E"].values, 300.0)
    (tri,) = [ln for ln in ax.lines if ln.get_gid() == "first-contact bcc 300.0"]
    assert tri.get_xdata()[0] == pytest.approx(g[g > 1e-3].min(), rel=1e-12)
    assert problems(fig) == []


def test_first_contact_from_the_stored_field():
    """E_first_contact 140 MV/m at the task of 150 MV/m: g_fc = g(150 MV/m) (140/150)^2 =
    g(140 MV/m) at 300 Pa."""
    fig = _draw("coupling", cube_fig6_strong())
    (tri,) = [ln for ln in fig.axes[0].lines if ln.get_gid() == "first-contact random 300.0"]
    assert tri.get_xdata()[0] == pytest.approx(_g_formula(140e6, 300.0), rel=1e-9)


# ------------------------------------------------------------------------------ invariance
def _solve(E, Y):
    from kernel import forcefield as ff, lattice, solvers
    s = lattice.make_structure("random", eta=0.0083, sigma=200e-9, ell=1.0, delta=0.0, seed=0,
                               n_particles=64)
    m = ff.build_model(s, E=E, Y=Y, eps_p=100.0, eps_m=2.0, boundary="tinfoil",
                       accuracy=1e-4)
    return m, solvers.solve_quasistatic(m, strain_tol=1e-6)


def test_equal_coupling_gives_equal_strain_with_pairs_held():
    """Random N = 64 at Y = 0.1 MPa, 1.8257 GV/m and at Y = 300 Pa, the same field times
    sqrt(300 / 1e5) (100 MV/m): equal g (to rounding), 27 pairs at the core in both; the strains
    agree within their errors, the contact counts exactly; every force scale is lam = 1/333
    times the other (the core's F_c included)."""
    lam = 300.0 / 1e5
    E = 1.8257e9
    m1, r1 = _solve(E, 1e5)
    m2, r2 = _solve(E * math.sqrt(lam), 300.0)
    assert _g_formula(E, 1e5) == pytest.approx(_g_formula(E * math.sqrt(lam), 300.0),
                                               rel=1e-12)
    assert r1.status == r2.status == "contact", (r1.message, r2.message)
    assert r1.n_contacts == r2.n_contacts > 10
    assert abs(r1.strain - r2.strain) <= math.hypot(r1.strain_err, r2.strain_err)
    assert m2.chi / m1.chi == pytest.approx(lam, rel=1e-9)
    assert m2.core.force_scale / m1.core.force_scale == pytest.approx(lam, rel=1e-9)
    assert abs(r1.strain) > 10 * r1.strain_err             # a strain, not noise


def test_sizes_cube_draws_one_random_series_per_size():
    """A cube of random composites with an N axis (fig6-strong-sizes: lattice fixed): one
    strain series per N, each with its own mean; pairs per particle divide by that N."""
    cube = cube_fig6_strong().sel(lattice="random", drop=True)
    cube = xr.concat([cube, cube.assign(strain=2 * cube["strain"])], dim="N")
    cube = cube.assign_coords(N=("N", [128, 512]))
    cube.attrs["lattice"] = "random"
    del cube.attrs["N"]
    fig = _draw("fig6-strong-sizes", cube)
    ax = _strain_panel(fig)
    small = _point(_container(ax, "random, $N$ = 128, pairs in contact"), 250)[0]
    large = _point(_container(ax, "random, $N$ = 512, pairs in contact"), 250)[0]
    assert (small, large) == (pytest.approx(-15.0, rel=1e-12), pytest.approx(-30.0, rel=1e-12))
    pairs = [a for a in fig.axes if a.get_title(loc="left").startswith("(c) contacts")][0]
    ys = sorted(_point(c, 250)[0] for c in pairs.containers if np.isfinite(_point(c, 250)[0]))
    assert ys == pytest.approx([96 / 3 / 512, 96 / 3 / 128], rel=1e-12)
    assert problems(fig) == []
