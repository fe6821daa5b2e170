"""Scenes: the wiring of kernel calls and the edge cases a user can ask for.

Physics of the kernel calls is tested in the kernel's own tests; here: the linear scene's
all-boundary result equals one linear strain per boundary (two kernel paths), the budget reaches
the solver, and no-dipole and zero-temperature tasks give a value with a reason.
"""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel.constants import BOUNDARIES
from pipeline.scenes import registry as scenes
from pipeline.campaign import defaults
from pipeline.campaign.expand import resolve_size


def _params(scene, **kw):
    p = defaults(scene)
    p.update(kw)
    return resolve_size(p)


def test_linear_scene_matches_the_strain_scene_per_boundary():
    p = _params("linear", lattice="random", N=128, E=50e6, seed=3)
    out = scenes.SCENES["linear"].run(p)
    coef = dict(zip(out["coords"]["boundary"], out["outputs"]["strain_coefficient"]))
    assert tuple(out["coords"]["boundary"]) == BOUNDARIES
    for b in ("tinfoil", "vacuum-box"):
        q = _params("strain", lattice="random", N=128, E=50e6, seed=3, boundary=b,
                    method="linear")
        one = scenes.SCENES["strain"].run(q)["outputs"]
        assert_allclose(coef[b], one["strain"] / 50e6 ** 2, rtol=1e-9)
        assert_allclose(one["strain_frozen"] + one["strain_relaxation"], one["strain"],
                        rtol=1e-12)
    parts = out["outputs"]
    assert_allclose(parts["strain_coefficient_frozen"] + parts["strain_coefficient_relaxation"],
                    parts["strain_coefficient"], rtol=1e-12)


def test_linear_scene_refuses_induction():
    with pytest.raises(ValueError, match="induction"):
        scenes.SCENES["linear"].run(_params("linear", lattice="random", N=64, induction=True))


def test_the_task_budget_reaches_the_solver():
    p = _params("strain", lattice="random", N=128, E=100e6, boundary="tinfoil",
                max_force_evals=2)
    out = scenes.SCENES["strain"].run(p)
    assert out["status"] == "not-converged" and "max_force_evals" in out["message"]
    assert math.isnan(out["outputs"]["strain"])


def test_no_dipoles_when_the_particles_match_the_matrix():
    p = _params("energy", lattice="sc", n_cells=3, eps_p=2.0, eps_m=2.0)
    out = scenes.SCENES["energy"].run(p)
    assert out["outputs"]["U_el"] == 0.0 and out["status"] == "converged"
    assert "eps_p = eps_m" in out["message"]
    q = _params("strain", lattice="sc", n_cells=3, eps_p=2.0, eps_m=2.0)
    res = scenes.SCENES["strain"].run(q)
    assert res["outputs"]["strain"] == 0.0 and "eps_p = eps_m" in res["message"]


def test_theory_at_zero_field_and_zero_temperature():
    out = scenes.SCENES["theory"].run(_params("theory", E=0.0))
    assert out["outputs"]["A"] == math.inf and out["outputs"]["Gamma"] == 0.0
    assert "A is infinite" in out["message"]
    cold = scenes.SCENES["theory"].run(_params("theory", temperature=0.0))
    assert cold["outputs"]["Gamma"] == math.inf and "T = 0" in cold["message"]
    assert np.isfinite(cold["outputs"]["A"])


def test_the_spring_law_reaches_the_model():
    # paper-scale softness: ~8 % strain, where a chain of 1.5 rest lengths stiffens visibly
    common = dict(lattice="bcc", n_cells=3, Y=300.0, E=200e6, boundary="vacuum-box-center")
    hooke = scenes.SCENES["strain"].run(_params("strain", **common))["outputs"]["strain"]
    fene = scenes.SCENES["strain"].run(_params("strain", springs="fene", max_extension=1.5,
                                               **common))["outputs"]["strain"]
    assert 0.03 < hooke < 0.3
    assert 0 < fene < hooke * (1 - 1e-3)     # stiffer in extension: less elongation


def test_orthorhombic_relaxation_reaches_the_solver_and_stores_the_box():
    common = dict(lattice="bcc", n_cells=3, E=100e6)
    tet = scenes.SCENES["strain"].run(_params("strain", **common))["outputs"]
    ortho = scenes.SCENES["strain"].run(_params("strain", relax="orthorhombic", **common))
    out = ortho["outputs"]
    assert "lateral_ratio" not in tet           # the default adds nothing to existing cubes
    # a perfect cubic lattice at ell = 1 stays tetragonal (symmetry), with the same strain
    assert abs(out["lateral_ratio"]) <= max(out["lateral_ratio_err"], 1e-9)
    assert abs(out["strain"] - tet["strain"]) <= out["strain_err"] + tet["strain_err"]
    l0 = out["L_z"] / (1 + out["strain"])       # the cubic start's edge
    assert_allclose(out["L_x"] * out["L_y"] * out["L_z"], l0 ** 3, rtol=1e-9)   # constant volume


def test_strain_tasks_store_the_contact_structure_where_the_solve_ended():
    """The structure variables are those of kernel.structure at the result's positions (the
    solver's own n_contacts beside them): none at E = 0; the linear method has no final
    configuration (NaN)."""
    from kernel import lattice
    from kernel.structure import contact_structure
    from pipeline.scenes.strain import STRUCTURE_OUTPUTS
    cold = scenes.SCENES["strain"].run(_params("strain", lattice="random", N=64, E=0.0))
    out = cold["outputs"]
    assert out["n_contacts"] == 0 and out["n_clusters"] == 0 and out["cluster_fraction"] == 0
    assert out["spans_z"] == 0 and math.isnan(out["contact_cos2"])
    p = _params("strain", lattice="random", N=64, E=0.0, seed=1)
    s = lattice.make_structure("random", n_particles=64, eta=p["eta"], sigma=p["sigma"],
                               seed=1)
    ref = contact_structure(s.positions, s.box, sigma=p["sigma"], skin=0.01)
    assert scenes.SCENES["strain"].run(p)["outputs"]["n_clusters"] == ref.n_clusters == 0
    lin = scenes.SCENES["strain"].run(_params("strain", lattice="random", N=64, E=1e8,
                                              method="linear"))["outputs"]
    assert all(math.isnan(lin.get(n, math.nan)) for n in STRUCTURE_OUTPUTS)
