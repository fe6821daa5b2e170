"""The strong regime through the pipeline: the quasi-static limits are campaign parameters, a
user's budget reaches the kernel whole, a task stopped by a limit names the parameter that
raises it, a collapsed state keeps its contacts when its box changes, and the CI copy of the
strong campaign ends every task in an equilibrium or a named physical status.
"""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel.constants import EQUILIBRIUM_STATUSES
from pipeline.campaign import PARAMS, defaults
from pipeline.campaign.expand import resolve_size
from pipeline.scenes import registry as scenes

LIMITS = ("max_relax_steps", "max_expansions", "max_saddle_restarts", "max_branch_restarts")
SIGMA = 200e-9


def _params(**kw):
    p = defaults("strain")
    p.update(kw)
    return resolve_size(p)


@pytest.mark.parametrize("name", LIMITS)
def test_quasistatic_limits_are_campaign_parameters_of_the_strain_scene(name):
    assert name in PARAMS and not PARAMS[name].common
    assert name in scenes.SCENES["strain"].params
    assert name not in scenes.SCENES["trajectory"].params   # md only: no quasistatic limits
    with pytest.raises(Exception, match="expected an integer"):
        PARAMS[name].check(2.5)
    with pytest.raises(Exception, match="expected an integer"):
        PARAMS[name].check(-1)


def test_the_campaign_help_lists_the_limits():
    from pipeline.campaign.schema import schema_table
    text = schema_table()
    for name in LIMITS:
        assert name in text


def test_a_user_budget_and_limits_reach_the_kernel_whole(monkeypatch):
    # the strain scene once cut max_force_evals to 2000 for quasistatic tasks; a spy that calls
    # through records what the solver receives
    from kernel import solvers
    seen = []
    real = solvers.solve_strain

    def spy(model, **options):
        seen.append(options)
        return real(model, **options)

    monkeypatch.setattr(solvers, "solve_strain", spy)
    p = _params(lattice="random", N=64, E=50e6, boundary="tinfoil", max_force_evals=50_000,
                max_task_seconds=900.0, max_relax_steps=700, max_expansions=11,
                max_saddle_restarts=3, max_branch_restarts=5)
    out = scenes.SCENES["strain"].run(p)
    assert out["status"] in EQUILIBRIUM_STATUSES, out["message"]
    (opts,) = seen
    assert opts["max_force_evals"] == 50_000 and opts["max_seconds"] == 900.0
    assert (opts["max_relax_steps"], opts["max_expansions"], opts["max_saddle_restarts"],
            opts["max_branch_restarts"]) == (700, 11, 3, 5)
    seen.clear()
    scenes.SCENES["strain"].run(_params(lattice="random", N=64, E=50e6, boundary="tinfoil"))
    assert seen[0]["max_relax_steps"] is None and seen[0]["max_force_evals"] == 1_000_000


def _bcc_beyond_clamping():
    from kernel import lattice, theory
    rp = lattice.lattice_constant("bcc", eta=0.0083, sigma=SIGMA) / SIGMA
    return 8 * theory.critical_field(eps_p=100.0, eps_m=2.0, Y=1e5, rp_reduced=rp)


@pytest.mark.parametrize("case,name", [
    # two Newton steps cannot relax a random structure at 100 MV/m on a soft matrix
    (dict(lattice="random", N=128, E=100e6, Y=300.0, boundary="tinfoil", max_relax_steps=1),
     "max_relax_steps"),
    # the SC lattice at 250 MV/m contracts by 74 %: one secant step cannot bracket that
    (dict(lattice="sc", n_cells=3, E=250e6, Y=300.0, boundary="vacuum-box-center",
          max_expansions=1), "max_expansions"),
    # BCC at 8 E_c is a saddle (test_solvers: it collapses into contact from there)
    (dict(lattice="bcc", n_cells=3, E="8 E_c", Y=1e5, boundary="vacuum-box", accuracy=1e-4,
          max_saddle_restarts=0), "max_saddle_restarts"),
    (dict(lattice="random", N=128, E=100e6, boundary="tinfoil", max_force_evals=3),
     "max_force_evals"),
    (dict(lattice="random", N=128, E=250e6, Y=300.0, boundary="tinfoil",
          max_task_seconds=0.05), "max_task_seconds"),
])
def test_a_task_stopped_by_a_limit_names_the_parameter_to_raise(case, name):
    case = dict(case)
    if case["E"] == "8 E_c":
        case["E"] = _bcc_beyond_clamping()
    out = scenes.SCENES["strain"].run(_params(**case))
    assert out["status"] == "not-converged" and math.isnan(out["outputs"]["strain"])
    assert f"raise {name}" in out["message"] or f"campaign parameter {name}" in out["message"], \
        out["message"]


def test_contact_stretch_keeps_held_pairs_and_maps_the_rest_affinely():
    from kernel.solvers.relaxed import contact_stretch
    box = np.array([10.0, 10.0, 10.0]) * SIGMA
    lam = 0.9
    new_box = box * np.array([lam ** -0.5, lam ** -0.5, lam])
    x = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 2.02], [1.3, 1.0, 3.0],    # a bent chain of 3
                  [5.0, 5.0, 9.5], [5.0, 5.0, 0.48],                     # a pair across z = 0
                  [7.0, 3.0, 4.0]]) * SIGMA                              # a free particle
    contacts = frozenset({(0, 1), (1, 2), (3, 4)})
    y = contact_stretch(x, box, new_box, contacts)

    def dist(p, q, b):
        d = p - q
        d -= b * np.round(d / b)
        return np.linalg.norm(d)

    for i, j in contacts:
        assert_allclose(dist(y[i], y[j], new_box), dist(x[i], x[j], box), rtol=1e-12)
    f = new_box / box
    assert_allclose(y[5], x[5] * f, rtol=1e-12)
    assert_allclose(y[:3].mean(axis=0), x[:3].mean(axis=0) * f, rtol=1e-12)
    # each held bond turns towards its affinely mapped direction
    e = (x[2] - x[1]) * f
    assert_allclose((y[2] - y[1]) / np.linalg.norm(y[2] - y[1]), e / np.linalg.norm(e),
                    rtol=1e-12)
    # a chain that spans the box along z (closing on its own image) maps affinely
    col = np.array([[2.0, 2.0, k * 1.0 + 0.2] for k in range(10)]) * SIGMA
    chain = frozenset((k, k + 1) for k in range(9)) | {(0, 9)}
    assert_allclose(contact_stretch(col, box, new_box, chain), col * f, rtol=1e-12)


def test_quick_strong_campaign_ends_every_task_in_an_equilibrium_or_a_named_status(
        results, tmp_path):
    from pipeline import api
    cube = api.run_campaign("fig6-strong-quick.yaml", workers=1, results=results,
                            progress=False)
    status = cube["status"].values.ravel()
    strain = cube["strain"].values.ravel()
    assert len(status) > 0
    for st, s in zip(status, strain):
        st = str(st)
        if st in EQUILIBRIUM_STATUSES:
            assert np.isfinite(s)
        else:   # clamped is the one physical status a quasistatic task may end in
            assert st == "clamped" and np.isnan(s), st
    # the soft matrix at 250 MV/m: the random composites hold pairs at their equilibria
    soft = cube.sel(Y=300.0, E=250e6, lattice="random")
    assert np.all(soft["n_contacts"].values > 0)


def test_the_start_that_stalled_from_the_warm_start_relaxes_from_it():
    # random N = 1024, seed 1, Y = 300 Pa, 75 MV/m: the relaxation of the start box from the
    # linear-response warm start stalled ("line search failed after 154 Newton steps, max force
    # 2.6e-12 N") and the solve was restarted from the affine start (+1.199 %, 269 pairs). The
    # stall was the Newton relaxation's slow escape from a weak saddle with the line search lost
    # in the real-space cut-off's energy jumps (kernel/solvers/escape.py, newton.py, issue 17):
    # the warm start now reaches a contact equilibrium itself (+1.235 %, 269 pairs: another
    # contact minimum, the one the designed path leads to). Checked outside the solver: the
    # forces of a fresh evaluation (freshly tuned Ewald parameters) at the stored positions are
    # below f_tol plus twice the force field's error, and the pairs it reports held are the
    # pairs inside the core's range there
    from kernel import forcefield as ff
    from kernel.solvers.hessian import close_pairs
    p = _params(lattice="random", N=1024, E=75e6, Y=300.0, boundary="vacuum-box-center",
                seed=1, keep_positions=True)
    out = scenes.SCENES["strain"].run(p)
    assert out["status"] == "contact", out["message"]
    assert "restarted from the affine start" not in out["message"], out["message"]
    o = out["outputs"]
    assert 0.0 < o["strain"] < 0.05 and o["n_contacts"] > 100
    from pipeline.scenes.common import model, structure
    m = model(p, structure(p))
    x, box = o["positions_final"], o["box_final"]
    prm = ff.EwaldTuner(m).params(box)
    f = ff.evaluate(m, x, box, prm).forces
    from kernel.solvers.tolerances import default_f_tol
    f_tol = default_f_tol(m, p["strain_tol"], ff.EwaldTuner(m).params(m.box0))
    assert np.sqrt(np.max(np.sum(f * f, axis=1))) < f_tol + 2 * prm.est_force_error
    pairs, _ = close_pairs(x, box, m.core.r_cut)
    assert len(pairs) == o["n_contacts"]
