"""Per-solve budget (force evaluations, wall time) and the refusal of meaningless precisions.

A solve that runs out ends not-converged with strain NaN, within the budget, and the message
names the budget and the campaign parameter that raises it; settings that would otherwise run
unbounded (a strain tolerance of 1e-15, dt = 1e-20 s, 10^9 cycles) are refused or bounded.
"""
import math

import numpy as np
import pytest

from kernel import forcefield as ff, lattice, solvers
from kernel.solvers.budget import MIN_STRAIN_TOL

SIGMA = 200e-9
ETA = 0.0083


def _model(kind="bcc", *, E=250e6, Y=1e5, delta=0.3, n_cells=3, accuracy=1e-4):
    s = lattice.make_structure(kind, eta=ETA, sigma=SIGMA, n_cells=n_cells, delta=delta, seed=0)
    return ff.build_model(s, E=E, Y=Y, eps_p=100.0, eps_m=2.0, boundary="tinfoil",
                          accuracy=accuracy)


MD_SHORT = dict(temperature=5.0, t_equil=10 * 380e-12, t_gather=5 * 380e-12, s=4e-3)


def test_quasistatic_force_budget_stops_within_it_with_nan():
    m = _model()
    full = solvers.solve_quasistatic(m)
    assert full.status == "converged" and full.n_force_evals > 4, full.message
    r = solvers.solve_quasistatic(m, max_force_evals=4)
    assert r.status == "not-converged" and math.isnan(r.strain) and math.isnan(r.strain_err)
    assert r.n_force_evals <= 4
    assert "max_force_evals = 4 " in r.message and "campaign parameter max_force_evals" in r.message


def test_md_force_budget_is_exact_and_the_strain_nan():
    m = _model("sc", Y=1e3, delta=0.0)
    r = solvers.solve_md(m, **MD_SHORT, max_cycles=10 ** 9, max_force_evals=37)
    assert r.status == "not-converged" and math.isnan(r.strain)
    assert r.n_force_evals == 37          # the budget stops before call 38, mid-cycle
    assert "max_force_evals" in r.message
    # the box reached is kept for diagnosis, not as a strain
    assert r.details["strain_at_stop"] == pytest.approx(-2 * 4e-3)


@pytest.mark.parametrize("method", ["quasistatic", "md"])
def test_time_budget_ends_a_long_solve(method):
    if method == "md":
        m, opts = _model("sc", Y=1e3), dict(MD_SHORT, t_equil=1.0, dt="auto")
    else:   # a contact equilibrium of N = 2048 with its first-contact field: many seconds
        s = lattice.make_structure("random", eta=ETA, sigma=SIGMA, n_particles=2048, seed=1)
        m = ff.build_model(s, E=250e6, Y=1e5, eps_p=100.0, eps_m=2.0, boundary="tinfoil",
                           accuracy=1e-4)
        opts = dict(max_force_evals=None)
    r = solvers.solve_strain(m, method=method, max_seconds=0.5, **opts)
    assert r.status == "not-converged" and math.isnan(r.strain), r.message
    assert "max_seconds = 0.5 s" in r.message and "max_task_seconds" in r.message
    assert r.wall_time < 5.0


def test_meaningless_precisions_are_refused():
    m = _model()
    with pytest.raises(ValueError, match="strain_tol = 1e-15 is below what double precision"):
        solvers.solve_quasistatic(m, strain_tol=1e-15)
    solvers.solve_quasistatic(m, strain_tol=MIN_STRAIN_TOL, max_force_evals=3)  # accepted
    with pytest.raises(ValueError, match="f_tol must be a finite force"):
        solvers.solve_quasistatic(m, f_tol=0.0)
    with pytest.raises(ValueError, match="dt = 1e-20 s is below what double precision can use"):
        solvers.solve_md(m, dt=1e-20)
    with pytest.raises(ValueError, match="s = 1e-16 is below"):
        solvers.solve_md(m, dt="auto", s=1e-16)
    with pytest.raises(ValueError, match="s_min = 1e-17 is below"):
        solvers.solve_md(m, dt="auto", refine_s=True, s_min=1e-17)
    with pytest.raises(ValueError, match="n_window must be an integer >= 2"):
        solvers.solve_md(m, dt="auto", n_window=1)


@pytest.mark.parametrize("kw,match", [
    (dict(max_force_evals=0), "max_force_evals must be an integer >= 1 or None"),
    (dict(max_force_evals=2.5), "max_force_evals must be an integer"),
    (dict(max_force_evals=True), "max_force_evals must be an integer"),
    (dict(max_seconds=-1.0), "max_seconds must be a finite number of seconds > 0"),
    (dict(max_seconds=float("nan")), "max_seconds must be a finite number"),
])
@pytest.mark.parametrize("method", ["quasistatic", "md"])
def test_bad_budgets_are_refused(method, kw, match):
    with pytest.raises(ValueError, match=match):
        solvers.solve_strain(_model(), method=method, **kw)


def test_every_non_equilibrium_status_stores_nan():
    # runaway: the SC columns collapse onto cores that hold a tenth of the head-to-tail contact
    # force (F_c = f_dip / 100): no balance before the structure touches (clamped); and a
    # refused time step
    import dataclasses
    m = _model("sc", E=250e6, Y=10.0, delta=0.0, accuracy=1e-3)
    m = dataclasses.replace(m, core=dataclasses.replace(m.core,
                                                        force_scale=m.core.force_scale / 200))
    r = solvers.solve_quasistatic(m)
    assert r.status == "clamped" and math.isnan(r.strain) and math.isnan(r.strain_err)
    assert np.isfinite(r.details["lam"])
    r = solvers.solve_md(_model(Y=3e9, delta=0.0))
    assert r.status == "unstable" and math.isnan(r.strain)
