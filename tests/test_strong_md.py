"""md through contacts end to end: the md limits as campaign parameters reaching the run, dt:
auto from a campaign, md against quasistatic on the same structure through first contact, and
the quick md cross-check campaign through the pipeline (statuses and the contact series in the
cube).

Independent checks: a limit set in a campaign must stop the run with the message naming that
parameter (and the default must not); dt: auto must give the step the stability bound implies
(SAFE_OMEGA_DT over the slow forces' frequency, capped at the paper's 380 ps), read from the
stored time axis; md from the stress-free start and quasistatic from md's final positions (the
T = 0 minimum of the basin md went to) balance at the same strain within their errors; the
stored series obey their definitions (dP_t = P_z_t - P_xy_t, pairs at the core a count).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline.campaign import PARAMS, parse_campaign
from pipeline.campaign.expand import expand
from pipeline.scenes.registry import SCENES

ROOT = Path(__file__).resolve().parent.parent
SOFT = ("  Y: 300.0\n  eta: 0.0083\n  eps_p: 100.0\n  eps_m: 2.0\n"
        "  boundary: vacuum-box-center\n  accuracy: 1.0e-4\n")


def _task(scene: str, extra: str, *, lattice="random", N=64, E=250e6) -> dict:
    text = (f"scene: {scene}\nname: t\nparams:\n  lattice: {lattice}\n  N: {N}\n  E: {E}\n"
            f"  method: md\n" + SOFT + extra)
    return expand(parse_campaign(text))[0].params


SHORT = "  t_equil: 1.9e-8\n  t_gather: 7.6e-9\n  max_cycles: 3\n"


@pytest.mark.parametrize("extra, status, named", [
    ("  strain_limit: 0.0005\n  s: 0.001\n", "clamped", "strain_limit = 0.0005"),
    ("  max_inner_steps: 2\n", "unstable", "max_inner_steps = 2"),
    ("  energy_tol: 1.0e-9\n", "unstable", "energy_tol = 1e-09"),
])
def test_md_limits_set_in_a_campaign_stop_the_run_and_are_named(extra, status, named):
    # random N = 64 at 250 MV/m, soft matrix: pairs fall into the core within nanoseconds, so
    # the core needs sub-steps and the released energy is large; at their defaults none of the
    # three stops a 3-cycle run
    out = SCENES["strain"].run(_task("strain", SHORT + extra))
    assert out["status"] == status and named in out["message"], out["message"]
    base = SCENES["strain"].run(_task("strain", SHORT))
    assert base["status"] not in ("clamped", "unstable"), base["message"]
    assert named.split(" =")[0] not in base["message"]


def test_md_parameter_defaults_are_the_kernels():
    import inspect
    from kernel.solvers import solve_md
    defaults = inspect.signature(solve_md).parameters
    for name in ("s_min", "n_window", "strain_limit", "max_inner_steps", "energy_tol",
                 "max_cycles", "refine_s", "t_equil", "t_gather", "s"):
        assert PARAMS[name].default == defaults[name].default, name
    from pipeline.scenes.strain import MD_PARAMS
    assert set(MD_PARAMS) >= {"strain_limit", "max_inner_steps", "energy_tol"}


def test_dt_auto_from_a_campaign_takes_the_stability_bound():
    # BCC n_cells = 3 at the soft matrix and 1 GV/m, where the dipoles at contact bound the
    # step below the paper's 380 ps (omega_max grows as E): dt: auto is min(380 ps,
    # SAFE_OMEGA_DT / omega_max) with omega_max the slow forces' bound at the start; the
    # trajectory's time axis (one point per step: the run is short) has that spacing
    from kernel import forcefield as ff
    from kernel.solvers import DEFAULT_DT, SAFE_OMEGA_DT
    from kernel.solvers.stability import slow_frequency
    from pipeline.scenes.common import model, structure
    extra = ("  dt: auto\n  t_equil: 1.0e-8\n  t_gather: 4.0e-9\n"
             "  max_cycles: 1\n")
    params = _task("trajectory", extra, lattice="bcc", N=54, E=1e9)
    assert params["dt"] == "auto"
    out = SCENES["trajectory"].run(params)
    m = model(params, structure(params))
    omega, _ = slow_frequency(m, m.positions0, m.box0)
    expected = min(DEFAULT_DT, SAFE_OMEGA_DT / omega)
    assert expected < 0.9 * DEFAULT_DT      # the test means something only below 380 ps
    steps = np.diff(out["coords"]["time"])
    np.testing.assert_allclose(steps, expected, rtol=1e-9)
    assert out["status"] == "not-converged" and "max_cycles = 1" in out["message"]


MD_STATUSES = {"converged", "contact", "not-converged", "unstable", "clamped"}
NAMED = {"not-converged": ("max_cycles", "max_force_evals", "max_task_seconds"),
         "unstable": ("energy_tol", "max_inner_steps", "lower s", "lower dt"),
         "clamped": ("strain_limit",)}


def test_quick_md_cross_check_through_the_pipeline(results):
    from pipeline import api
    cube = api.run_campaign(ROOT / "campaigns" / "fig6-strong-md-quick.yaml", workers=1,
                            progress=False)
    status = cube["status"].values.ravel().tolist()
    assert set(status) <= MD_STATUSES, status
    assert "contact" in status           # random N = 64 at 150 MV/m: pairs fall in within ns
    for i, st in enumerate(status):
        msg = cube["message"].values.ravel()[i]
        strain = cube["strain"].values.ravel()[i]
        if st in ("converged", "contact"):
            assert math.isfinite(strain), msg
        else:                             # no equilibrium: NaN and the criterion named
            assert math.isnan(strain) and any(n in msg for n in NAMED[st]), msg
    contact = cube.where(cube["status"] == "contact")
    # a contact balance holds pairs, reached from a contact-free start during this run
    assert (contact["n_contacts"] > 0).sum() >= 1
    e_first, field = xr.broadcast(contact["E_first_contact"], cube["E"])
    held = np.isfinite(e_first.values)
    assert held.any()
    np.testing.assert_array_equal(e_first.values[held], field.values[held])
    assert np.nanmin(contact["t_first_contact"].values) > 0
    assert np.nanmax(contact["cycle_n_contacts"].isel(cycle=0).values) < \
        np.nanmax(contact["n_contacts"].values)
    # the new series: units from the one table, dP_t its definition, counts never negative
    for name, units in (("dP_t", "Pa"), ("n_contacts_t", "1"), ("cycle_n_contacts", "1")):
        assert cube[name].attrs["units"] == units and cube[name].dims[-1] in ("time", "cycle")
    dP = cube["P_z_t"] - cube["P_xy_t"]
    np.testing.assert_allclose(cube["dP_t"].values, dP.values, rtol=1e-9,
                               atol=1e-12 * float(np.nanmax(np.abs(dP.values))))
    assert float(cube["n_contacts_t"].min()) >= 0


@pytest.mark.xfail(strict=True, reason="md holds the quasistatic state's 12 pairs and moves to "
                   "its strain (+1.15 % at cycle 13 against +1.18 %) but stops unstable on "
                   "energy_tol = 0.05. Measured cause (thermostat off, from the contact state): "
                   "impulse r-RESPA kicks the held pairs with the slow forces, mostly the "
                   "springs (1-3e-8 N a pair), at omega_core dt = 3.7 rad, which holds them "
                   "off balance by ((w dt/2) cot(w dt/2) - 1) F_slow / k: a swing of 34 x "
                   "3/2 N kT without box steps (1.7 x at dt/2, as the formula says); the "
                   "affine box step moves each gap by 0.2 nm against the core's 1.7e3 N/m and "
                   "rings the pairs (386 x). Springs as fast forces and a rigid-cluster box "
                   "step bring both to 0.65 x and pass this test, but the rigid step biases "
                   "the soft-matrix protocol test below (0.00307 against 0.00386): not merged "
                   "(open: README, md through contacts)")
def test_md_from_the_start_through_first_contact_balances_at_the_quasistatic_strain():
    # random N = 64, Y = 0.1 MPa, 1 GV/m: the network's slowest period (2 pi sqrt(m/chi),
    # 0.14 us) is shorter than a cycle (0.3 us), so each cycle equilibrates (at Y = 300 Pa it
    # is 2.5 us and a 57 ns-cycle run stops on a passing state: 3 pairs held where FIRE and
    # Newton from its end both find 12); dt auto (221 ps: the dipoles at contact), 30 K.
    # Quasistatic from the same stress-free start holds 12 pairs at +1.18 %.
    from kernel import forcefield as ff
    from kernel import lattice, linear
    from kernel.solvers import solve_md, solve_quasistatic
    s = lattice.make_structure("random", eta=0.0083, sigma=200e-9, n_particles=64, seed=0)
    m = ff.build_model(s, E=1e9, Y=1e5, eps_p=100.0, eps_m=2.0,
                       boundary="vacuum-box-center", accuracy=1e-4)
    qs = solve_quasistatic(m, initial_displacement=linear.warm_start(m), max_force_evals=20000)
    assert qs.status == "contact", qs.message
    r = solve_md(m, dt="auto", temperature=30.0, t_equil=3e-7, t_gather=7.5e-8, s=1e-3,
                 refine_s=True, s_min=2e-5, max_cycles=200, seed=1)
    assert r.details["cycle_n_contacts"][0] < r.n_contacts        # through first contact
    assert r.status == "contact", r.message
    assert r.n_contacts == qs.n_contacts
    assert abs(r.strain - qs.strain) <= 2 * (r.strain_err + qs.strain_err)
