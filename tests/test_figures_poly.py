"""The polydispersity study: its figure from a synthetic cube with known statistics, its
campaign's keys, and the small-p behaviour of the linear strain coefficient (physics derived
below, not read from the code).

Small p at fixed seed: the radii are R_i = R0 exp(s z_i) / mean(exp(3 s z))^(1/3) with
s = sqrt(ln(1 + p^2)) ~ p and z_i fixed by the seed (kernel.lattice.lognormal_radii), so the
moments mu_i = mu0 (1 + d_i) are smooth in p with d_i = O(p) and sum_i d_i = 0 exactly (mean
R^3 held). The frozen part is bilinear in the moments at fixed positions: W = sum_ij mu_i mu_j
g_ij, so W(p) - W(0) = mu0^2 (2 sum_i d_i G_i + sum_ij d_i d_j g_ij) with G_i = sum_j g_ij.
- On a Bravais lattice (BCC, FCC: every site equivalent) G_i is one number, the linear term is
  2 G sum_i d_i = 0, and the spring forces of the strain path (f) and the dipolar forces (F)
  both vanish at p = 0 by symmetry and are O(p): the relaxation part -x_f.F is O(p^2) and
  exactly zero at p = 0. So S(p) - S(0) ~ p^2: doubling p multiplies it by 4.
- On a random structure G_i differs from site to site and f, F are nonzero at p = 0: the
  change is linear in p (doubling p doubles it), as long as the positions stay those of p = 0.
"""
import math

import numpy as np
import pytest
import xarray as xr
from matplotlib.text import Text
from numpy.testing import assert_allclose

from kernel import forcefield as ff, lattice, linear
from pipeline.figures.style import DOUBLE, MIN_FONT_PT, caption_lines
from pipeline.figures.make import make_figure
from pipeline.figures.polydispersity import boundary_offsets, fig_polydispersity, poly_statistics

from figure_rules import problems

BOUNDS = ["tinfoil", "vacuum-sphere", "slab", "vacuum-box", "vacuum-box-center"]
OFFSET = {"vacuum-box": 4e-21, "vacuum-box-center": 6.5e-21}


def _cube():
    """lattice (bcc, fcc, random) x polydispersity (0, 0.25, 0.5) x seed (3) x boundary; seed-free
    p = 0 lattices repeat one task; one random task failed."""
    lats, ps, seeds = ["bcc", "fcc", "random"], np.array([0.0, 0.25, 0.5]), np.arange(3)
    rng = np.random.default_rng(1)
    shape = (3, 3, 3)
    base = np.array([-0.7, -1.1, 3.0])[:, None, None] * 1e-21
    frozen = base - 0.5e-21 * ps[None, :, None] ** 2 + 0.1e-21 * rng.normal(size=shape)
    relax = 8e-21 * ps[None, :, None] ** 2 + 0.05e-21 * rng.normal(size=shape)
    keys = np.array([[[f"{l}-{p}-{s}" for s in seeds] for p in ps] for l in lats], dtype=object)
    status = np.full(shape, "converged", dtype=object)
    for i in range(2):                       # perfect lattices at p = 0: one task
        frozen[i, 0, :] = frozen[i, 0, 0]
        relax[i, 0, :] = 0.0
        keys[i, 0, :] = keys[i, 0, 0]
    status[2, 1, 1] = "failed"
    frozen[2, 1, 1] = relax[2, 1, 1] = np.nan
    off = np.array([OFFSET.get(b, 0.0) for b in BOUNDS])
    fz = frozen[..., None] + off
    rz = np.repeat(relax[..., None], len(BOUNDS), axis=-1)
    dims4, dims3 = ("lattice", "polydispersity", "seed", "boundary"), ("lattice",
                                                                      "polydispersity", "seed")
    n = np.broadcast_to(np.array([1024, 864, 1024])[:, None, None], shape)
    err = np.full(shape + (len(BOUNDS),), 3e-24)
    ds = xr.Dataset(
        {"strain_coefficient": (dims4, fz + rz, {"units": "m2 V-2"}),
         "strain_coefficient_frozen": (dims4, fz, {"units": "m2 V-2"}),
         "strain_coefficient_relaxation": (dims4, rz, {"units": "m2 V-2"}),
         "strain_coefficient_err": (dims4, err, {"units": "m2 V-2"}),
         "status": (dims3, status), "task_key": (dims3, keys), "N": (dims3, n)},
        coords={"lattice": lats, "polydispersity": ps, "seed": seeds, "boundary": BOUNDS,
                "Y": 1e5, "eta": 0.0083, "eps_p": 100.0, "eps_m": 2.0})
    return ds, fz + rz, rz


def test_statistics_use_converged_seeds_and_count_structures():
    ds, total, relax = _cube()
    st = poly_statistics(ds)
    t = st.sel(part="total")
    # the failed random seed is left out: the mean and s.e. of the other two
    kept = total[2, 1, [0, 2], 0]
    assert int(t["n_used"].sel(lattice="random", polydispersity=0.25)) == 2
    assert_allclose(t["mean"].sel(lattice="random", polydispersity=0.25), kept.mean(),
                    rtol=1e-12)
    assert_allclose(t["err"].sel(lattice="random", polydispersity=0.25),
                    kept.std(ddof=1) / math.sqrt(2), rtol=1e-12)
    assert int(st["excluded"].sel(excluded_status="failed").sum()) == 1
    # a seed-free lattice at p = 0: three seeds, one structure, the task's error bar
    n = st["n_structures"]
    assert n.sel(lattice="bcc", polydispersity=0.0) == 1
    assert n.sel(lattice="fcc", polydispersity=0.5) == 3
    assert n.sel(lattice="random", polydispersity=0.25) == 2
    assert_allclose(t["err"].sel(lattice="fcc", polydispersity=0.0), 3e-24)
    three = total[1, 2, :, 0]
    assert_allclose(t["err"].sel(lattice="fcc", polydispersity=0.5),
                    three.std(ddof=1) / math.sqrt(3), rtol=1e-12)


def test_boundary_offsets_are_read_from_the_cube():
    ds, _, _ = _cube()
    rows = {r[0]: r[1:] for r in boundary_offsets(ds)}
    assert sorted(rows) == ["vacuum-box", "vacuum-box-center"]   # the rest equal tinfoil
    for b, (mean, spread, relax) in rows.items():
        assert_allclose(mean, OFFSET[b], rtol=1e-9)
        assert spread < 1e-9 * OFFSET[b] and relax == 0.0
    # a convention whose difference is not one constant is reported with its spread
    ds["strain_coefficient"].loc[{"boundary": "vacuum-box", "lattice": "bcc"}] += 1e-21
    (label, mean, spread, _), = [r for r in boundary_offsets(ds) if r[0] == "vacuum-box"]
    assert_allclose(spread, 1e-21, rtol=1e-6)
    title = " ".join(caption_lines(fig_polydispersity(ds)))
    assert "spread 1" in title


def test_figure_draws_with_its_convention_and_counts(tmp_path):
    ds, _, _ = _cube()
    ds.to_netcdf(tmp_path / "polydispersity.nc")
    paths = make_figure("polydispersity", tmp_path, dpi=50)
    assert sorted(str(p) for p in paths) == [str(tmp_path / "figures" / f"polydispersity.{e}")
                                             for e in ("caption.md", "pdf", "png")]
    png = (tmp_path / "figures" / "polydispersity.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 2000
    fig = fig_polydispersity(ds)
    assert fig.get_figwidth() == DOUBLE
    title = " ".join(" ".join(caption_lines(fig)).split())
    assert "boundary tinfoil (= vacuum-sphere = slab)" in title
    assert "vacuum-box +4.000" in title and "vacuum-box-center +6.500" in title
    assert "2-3 converged seeds per point" in title and "1 failed" in title
    assert "BCC at $p$ = 0, FCC at $p$ = 0" in title      # the seed-free points are named
    assert "not the stress of any real sample" in title    # vacuum-box-center's warning
    letters = [ax.get_title(loc="left")[:3] for ax in fig.axes if ax.get_title(loc="left")]
    assert letters == ["(a)", "(b)", "(c)", "(d)"]
    assert problems(fig) == []      # the journal rules (tests/figure_rules.py)
    small = [t.get_text()[:30] for t in fig.findobj(Text)
             if t.get_visible() and t.get_text().strip() and t.get_fontsize() < MIN_FONT_PT]
    assert not small


def test_figure_refuses_a_cube_without_seeds():
    ds, _, _ = _cube()
    with pytest.raises(ValueError, match="seed axis"):
        poly_statistics(ds.isel(seed=0))


# ------------------------------------------------------------------------------ campaign keys

def test_polydisperse_lattice_seeds_are_separate_tasks():
    from pipeline.campaign import parse_campaign
    from pipeline.campaign.expand import expand
    text = ("scene: linear\nname: k\ngrid:\n  polydispersity: [0.0, 0.2]\nparams:\n"
            "  lattice: bcc\n  N: 54\nseeds: 3\n")
    tasks = expand(parse_campaign(text))
    keys = {p: {t.key for t in tasks if t.params["polydispersity"] == p} for p in (0.0, 0.2)}
    assert len(keys[0.0]) == 1          # equal spheres on a perfect lattice: seed-free
    assert len(keys[0.2]) == 3          # the seed draws the radii
    s = [lattice.make_structure("bcc", eta=0.0083, n_cells=3, polydispersity=0.2, seed=k).radii
         for k in (0, 1)]
    assert not np.array_equal(*s)


# ------------------------------------------------------------------------------ physics

def _coefficients(kind, p, **kw):
    """(total, frozen, relaxation) Sigma/E^2 [m^2/V^2] and the positions of one structure."""
    s = lattice.make_structure(kind, eta=0.0083, seed=3, polydispersity=p, **kw)
    m = ff.build_model(s, E=1e8, Y=1e5, eps_p=100.0, eps_m=2.0, boundary="tinfoil",
                       accuracy=1e-10)
    r = linear.linear_strain(m)
    e2 = 1e16
    return np.array([r.strain_coefficient, r.strain_frozen / e2,
                     r.strain_relaxation / e2]), np.array(s.positions)


PS = (0.01, 0.02, 0.04)


@pytest.mark.parametrize("kind,parts", [("bcc", (0, 1, 2)), ("fcc", (0, 2))])
def test_lattice_coefficient_leaves_the_monodisperse_value_as_p_squared(kind, parts):
    # FCC's frozen part has a small p^2 coefficient (its p^3 term shows at these p): not checked
    c0, x0 = _coefficients(kind, 0.0, n_cells=3)
    assert abs(c0[2]) <= 1e-12 * abs(c0[1])           # relaxation part zero at p = 0
    d = []
    for p in PS:
        c, x = _coefficients(kind, p, n_cells=3)
        np.testing.assert_array_equal(x, x0)          # same sites: only the radii change
        d.append(c - c0)
    d = np.array(d)
    assert np.all(np.abs(d[0]) < 0.01 * abs(c0[0]))    # continuous at p -> 0
    for k in parts:
        ratios = d[1:, k] / d[:-1, k]
        assert np.all((3.6 < ratios) & (ratios < 4.4)), (k, ratios)


def test_random_coefficient_changes_linearly_in_p():
    c0, x0 = _coefficients("random", 0.0, n_particles=128)
    d = []
    for p in PS:
        c, x = _coefficients("random", p, n_particles=128)
        np.testing.assert_array_equal(x, x0)          # precondition: no insertion redrawn
        d.append(c - c0)
    d = np.array(d)
    for k in (0, 2):
        ratios = d[1:, k] / d[:-1, k]
        assert np.all((1.8 < ratios) & (ratios < 2.2)), (k, ratios)
