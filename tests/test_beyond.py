"""The design scene (pipeline.scenes.registry.design_scene) through the real pipeline.

- Two routes to the strain coefficient: the design scene's Sigma/E^2 equals the linear scene's
  (one CG solve for every boundary at once) for the same lattice, ell and boundary, and the
  slope of the branch of balances from the Ewald lattice sums (kernel.onset, no CG at all).
- The onset field it stores is that of kernel.onset for the same composite: the case that
  tests/test_onset.py brackets against the quasi-static solver (BCC, tin-foil, ell = 1: a fold,
  converged 0.5 % below and clamped 0.5 % above), so the scene passes the material through.
- Every stored variable has its own entry in pipeline.store.VARIABLES (units and long_name).
- The validator refuses what the scene cannot compute, naming the file and the key.
"""
import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel import forcefield as ff, lattice, onset
from pipeline import api
from pipeline import store
from pipeline.campaign import PARAMS, load_campaign
from pipeline.errors import CampaignError

MATERIAL = {"eta": 0.0083, "Y": 300.0, "eps_p": 100.0, "eps_m": 2.0, "sigma": 200e-9,
            "E": 2.5e8, "accuracy": 1e-6, "n_cells": 3}
LATTICES = ["bcc", "fcc"]
ELLS = [1.0, 1.3]
BOUNDARIES = ["tinfoil", "vacuum-box"]


@pytest.fixture(scope="module")
def cubes(tmp_path_factory):
    results = tmp_path_factory.mktemp("results")
    design = api.run_campaign(
        {"name": "design-tiny", "scene": "design", "params": MATERIAL,
         "grid": {"lattice": LATTICES, "boundary": BOUNDARIES, "ell": ELLS}},
        workers=1, results=results, progress=False, strict=True)
    linear = api.run_campaign(
        {"name": "linear-tiny", "scene": "linear", "params": MATERIAL,
         "grid": {"lattice": LATTICES, "ell": ELLS}},
        workers=1, results=results, progress=False, strict=True)
    return design, linear


def _kernel_model(kind, ell, boundary):
    s = lattice.make_structure(kind, eta=MATERIAL["eta"], sigma=MATERIAL["sigma"],
                               n_cells=MATERIAL["n_cells"], ell=ell)
    return ff.build_model(s, E=MATERIAL["E"], Y=MATERIAL["Y"], eps_p=MATERIAL["eps_p"],
                          eps_m=MATERIAL["eps_m"], boundary=boundary,
                          accuracy=MATERIAL["accuracy"])


def test_every_task_converged_and_every_variable_is_described(cubes):
    design, _ = cubes
    assert (design.status == "converged").all()
    for name in design.data_vars:
        if name in PARAMS or name in ("status", "status_flag", "message", "task_key",
                                      "kernel_hash", "worker"):
            continue
        assert name in store.VARIABLES, f"{name} falls back to the generic description"
        attrs = design[name].attrs
        assert attrs.get("units") and attrs.get("long_name"), name


def test_strain_coefficient_agrees_with_the_linear_scene(cubes):
    design, linear = cubes
    for b in BOUNDARIES:
        d = design.sel(boundary=b)
        lin = linear.sel(boundary=b)
        tol = d.strain_coefficient_err + lin.strain_coefficient_err
        diff = abs(d.strain_coefficient - lin.strain_coefficient)
        assert (diff <= tol + 1e-9 * abs(lin.strain_coefficient)).all(), (b, diff.values)
    # the boundary matters (a check that the scene does not ignore it)
    assert not np.allclose(design.strain_coefficient.sel(boundary="tinfoil"),
                           design.strain_coefficient.sel(boundary="vacuum-box"), rtol=1e-3,
                           atol=0.0)


@pytest.mark.parametrize("kind,ell,boundary", [("bcc", 1.3, "vacuum-box"),
                                               ("fcc", 1.0, "tinfoil")])
def test_strain_coefficient_agrees_with_the_lattice_sum_slope(cubes, kind, ell, boundary):
    design, _ = cubes
    d = design.sel(lattice=kind, ell=ell, boundary=boundary)
    slope = onset._strain_coefficient(onset.lattice_network(_kernel_model(kind, ell, boundary)))
    assert abs(float(d.strain_coefficient) - slope) <= (float(d.strain_coefficient_err)
                                                        + 1e-5 * abs(slope))


def test_onset_is_the_one_checked_against_the_quasistatic_solver(cubes):
    design, _ = cubes
    d = design.sel(lattice="bcc", ell=1.0, boundary="tinfoil")
    res = onset.onset_field(onset.lattice_network(_kernel_model("bcc", 1.0, "tinfoil")))
    assert res.mode == "fold"
    assert onset.ONSET_MODES[int(d.onset_mode)] == "fold"
    assert_allclose(float(d.E_onset), res.E_onset, rtol=1e-9)
    assert_allclose(float(d.strain_onset), res.strain_onset, rtol=1e-9)
    assert_allclose(float(d.E_fold), float(d.E_onset), rtol=1e-9)


def test_maxwell_term_is_a_contraction_at_the_onset(cubes):
    design, _ = cubes
    assert (design.strain_coefficient_maxwell < 0).all()
    finite = np.isfinite(design.E_onset)
    assert_allclose(design.strain_maxwell_onset.where(finite),
                    (design.strain_coefficient_maxwell * design.E_onset ** 2).where(finite))


def test_design_map_figure_names_the_largest_elongation(cubes, tmp_path):
    from pipeline.figures.beyond import best_composite, fig_design_map
    design, _ = cubes
    fig = fig_design_map(design)
    assert len(fig.axes) == 9
    best = best_composite(design)
    converged = design.strain_coefficient.where(design.status == "converged")
    assert best["strain_coefficient"] == float(converged.max())
    at = design.sel(lattice=best["lattice"], boundary=best["boundary"], ell=best["ell"])
    assert best["E_onset"] == float(at.E_onset)


BASE = """\
    scene: design
    grid:
      lattice: [bcc, fcc]
    params:
      n_cells: 3
"""


@pytest.mark.parametrize("old,new,key,reason", [
    ("[bcc, fcc]", "[bcc, random]", "grid.lattice[1]", "perfect lattices"),
    ("n_cells: 3", "n_cells: 3\n      delta: 0.1", "params.delta", "delta must be 0"),
    ("n_cells: 3", "n_cells: 3\n      induction: true", "params.induction",
     "induction must be false"),
    ("n_cells: 3", "n_cells: 3\n      E: 0.0", "params.E", "E > 0"),
    ("n_cells: 3", "n_cells: 3\n      eps_p: 2.0\n      eps_m: 2.0", "params.eps_p", "contrast"),
    ("n_cells: 3", "n_cells: 2", "params.n_cells", "at least 3 cells per edge"),
    ("n_cells: 3", "N: 16", "params.N", "at least 3 cells per edge"),
])
def test_design_refuses_what_it_cannot_compute(write_campaign, old, new, key, reason):
    path = write_campaign(BASE.replace(old, new))
    with pytest.raises(CampaignError) as info:
        load_campaign(path)
    msg = str(info.value)
    assert str(path) in msg and key in msg and reason in msg, msg


# keys of the default task of every scene that existed before the design scene, recorded with
# the code before it (commit a9ff739) and on main under PHYSICS_VERSION physics-1: the design
# scene's additions to the specs of boundary, springs and max_extension (and every parameter
# added since, keyed_at_default=False) leave the parameter set of each default task as it was,
# so under the version tag of then its key is the same; the tag itself re-keys on purpose
GOLDEN_DEFAULT_KEYS = {
    "energy": "c006a9e2152d92015ba4c44321adf40935dc924a48e6bbaf0052c5f0d9010d5e",
    "strain": "d4d189e278116ac66be40d6815ed4a7c0e52de8e48c59e44a8f29a7524c6bbea",
    "trajectory": "5be110d0b7ab00e54047683debd780c58483ea629a95a22fe041270876125136",
    "theory": "292d4013b5b54d5bce352ead64ed5ac84de5c92c06ad376b93181c50596156cd",
    "convergence": "c53814566cc40fa486268c15c2cc07a44cbd03ab5baa8939e6b9f82d6649f45f",
    "linear": "59e742fd7f1c26d1546b31bda48e8fc6b9af7459b678cbfa5157acbe7d2d2cf1",
}


@pytest.mark.parametrize("scene", sorted(GOLDEN_DEFAULT_KEYS))
def test_existing_scenes_keep_their_default_keys(scene, monkeypatch):
    from pipeline.campaign import keys, parse_campaign
    from pipeline.campaign.expand import expand
    monkeypatch.setattr(keys, "PHYSICS_VERSION", "physics-1")
    (task,) = expand(parse_campaign(f"scene: {scene}\nname: g\n"))
    assert task.key == GOLDEN_DEFAULT_KEYS[scene]


def _design_task(**kw):
    from pipeline.campaign import defaults
    from pipeline.campaign.expand import resolve_size
    from pipeline.scenes import SCENES
    return SCENES["design"].run(resolve_size({**defaults("design"), **MATERIAL, **kw}))


def test_a_lattice_unstable_at_every_field_is_stored_unstable_without_a_coefficient():
    """SC at ell = 1 (tin-foil): the dipoles soften a floppy chain-sliding mode of its springs,
    so E_onset = 0 (kernel.onset): status unstable, Sigma/E^2 NaN, the message says why."""
    out = _design_task(lattice="sc", ell=1.0)
    assert out["status"] == "unstable" and "unstable" in out["message"]
    o = out["outputs"]
    assert o["E_onset"] == 0.0 and np.isnan(o["strain_coefficient"])
    assert np.isnan(o["strain_coefficient_err"])
    assert abs(o["spring_curvature"]) < 1e-6 * o["chi"] and o["dipolar_curvature"] < 0


def test_the_coefficient_error_is_a_per_point_estimate():
    """Not one floor for every point: the error of Sigma/E^2 follows each structure (two
    lattices and two distortions at one accuracy differ by more than a factor 1.2)."""
    errs = [_design_task(lattice=lat, ell=ell)["outputs"]["strain_coefficient_err"]
            for lat in LATTICES for ell in ELLS]
    assert all(np.isfinite(errs)) and max(errs) / min(errs) > 1.2
