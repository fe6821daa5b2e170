"""Clamping statistics (pipeline.analysis.clamping, the clamping figure) and the first-contact field.

Physics: E_first_contact is a property of the structure in its start box, not of the field
the task runs at (solves at two fields give the same value within the bisection's 1 %); below
it the start box relaxes without contacts, above it with. Statistics against numbers worked
out by hand for a synthetic cube; the Wilson interval against its defining equation; eqn A5's
E_c for the random composite from the printed formula."""
import math

import numpy as np
import pytest
import xarray as xr

from kernel import forcefield as ff, lattice, solvers
from kernel.dipoles import clausius_mossotti
from pipeline.analysis import clamping
from pipeline.figures.make import make_figure

SIGMA = 200e-9
ETA = 0.0083


def _cube(values, statuses=None, E=450e6):
    sizes = [128, 512]
    v = np.array(values, float)
    st = np.where(np.isfinite(v), "contact", "converged").astype(object) if statuses is None \
        else np.array(statuses, dtype=object)
    ds = xr.Dataset({"E_first_contact": (("N", "seed"), v), "status": (("N", "seed"), st)},
                    coords={"N": sizes, "seed": np.arange(v.shape[1])})
    ds.attrs.update(E=E, Y=1e5, eta=ETA, eps_p=100.0, eps_m=2.0, boundary="tinfoil")
    return ds


def test_statistics_over_seeds_by_hand():
    vals = [[100e6, 200e6, 300e6, np.nan], [150e6, 160e6, 170e6, 180e6]]
    stats = clamping.first_contact_by_size(_cube(vals))
    a, b = stats[128], stats[512]
    assert a["n_values"] == 3 and a["n_censored"] == 1 and a["n_failed"] == 0
    assert a["mean"] == pytest.approx(200e6) and a["median"] == pytest.approx(200e6)
    assert a["std"] == pytest.approx(100e6) and a["sem"] == pytest.approx(100e6 / math.sqrt(3))
    assert (a["min"], a["max"]) == (100e6, 300e6)
    assert b["mean"] == pytest.approx(165e6) and b["median"] == pytest.approx(165e6)
    assert b["std"] == pytest.approx(np.std([150, 160, 170, 180], ddof=1) * 1e6)
    # a task that failed is not a seed above the field
    failed = clamping.first_contact_by_size(
        _cube(vals, [["contact"] * 3 + ["failed"], ["contact"] * 4]))[128]
    assert failed["n_failed"] == 1 and failed["n_censored"] == 0


def test_contact_fraction_and_wilson_interval():
    vals = [[100e6, 200e6, 300e6, np.nan], [150e6, 160e6, 170e6, 180e6]]
    fields = np.array([50e6, 155e6, 250e6, 400e6, 500e6])
    f = clamping.contact_fraction(_cube(vals), fields)
    assert np.allclose(f[128]["fraction"][:4], [0, 0.25, 0.5, 0.75])
    assert np.isnan(f[128]["fraction"][4])           # above the tasks' field: unknown
    assert np.allclose(f[512]["fraction"][:4], [0, 0.25, 1.0, 1.0])
    assert f[512]["err"][1] == pytest.approx(math.sqrt(0.25 * 0.75 / 4))
    # Wilson bounds solve |p - k/n| = z sqrt(p (1 - p) / n)
    for k, n in ((0, 16), (5, 16), (16, 16)):
        for p in clamping.wilson_interval(k, n):
            if 0 < p < 1:
                assert abs(p - k / n) == pytest.approx(math.sqrt(p * (1 - p) / n), rel=1e-9)
    lo, hi = clamping.wilson_interval(0, 16)
    assert lo == 0.0 and 0 < hi < 0.1


def test_eqn_a5_for_the_random_composite():
    ec = clamping.critical_fields()
    rp = 0.554 * (math.pi / 6 / ETA) ** (1 / 3)
    assert ec["rp_reduced"] == pytest.approx(rp) and rp == pytest.approx(2.205, abs=1e-3)
    beta = clausius_mossotti(eps_p=100.0, eps_m=2.0)
    printed = (rp - 1) * math.sqrt(1e5 * 2.0 * rp) * 0.19e6 / beta
    assert ec["printed"] == pytest.approx(printed) and ec["printed"] == pytest.approx(161.4e6,
                                                                                      rel=1e-3)
    assert ec["A4"] / ec["printed"] == pytest.approx(math.sqrt(2 / (3 * 8.8541878128e-12))
                                                     / 0.19e6, rel=1e-6)


def _model(E, seed=0, n=128):
    s = lattice.make_structure("random", eta=ETA, sigma=SIGMA, n_particles=n, seed=seed)
    return ff.build_model(s, E=E, Y=1e5, eps_p=100.0, eps_m=2.0, boundary="tinfoil",
                          accuracy=1e-4)


def test_first_contact_field_is_a_property_of_the_structure():
    # seed 0 of N = 128 clamps in its start box between 150 and 250 MV/m
    r1 = solvers.solve_quasistatic(_model(250e6))
    r2 = solvers.solve_quasistatic(_model(320e6))
    assert r1.status == "contact" and r2.n_contacts >= r1.n_contacts > 0, r1.message
    e1, e2 = r1.E_first_contact, r2.E_first_contact
    assert 0 < e1 < 250e6 and abs(e1 - e2) <= 0.02 * e1
    below = solvers.solve_quasistatic(_model(0.97 * e1), first_contact=False)
    assert below.n_contacts == 0 and below.status == "converged", below.message


def test_clamping_figure_from_a_synthetic_cube(tmp_path):
    rng = np.random.default_rng(0)
    vals = np.vstack([rng.normal(250e6, 40e6, 16), rng.normal(160e6, 20e6, 16)])
    vals[0, 3] = np.nan
    _cube(vals).to_netcdf(tmp_path / "clamping.nc")
    paths = make_figure("clamping", tmp_path, dpi=60)
    assert {p.suffix for p in paths} == {".png", ".pdf", ".md"}
