"""pipeline.analysis.compare derives the paper's quoted numbers from stored cubes (synthetic ones here)."""
import json
import os

import numpy as np
import xarray as xr

from pipeline.analysis import compare


def _cube(dims, coords, **vars_):
    shape = tuple(len(coords[d]) for d in dims)
    ds = xr.Dataset(coords=coords)
    for name, values in vars_.items():
        ds[name] = (dims, np.broadcast_to(values, shape).copy())
    ds["status"] = (dims, np.full(shape, "converged", dtype=object))
    return ds


def test_extrema_windows_and_signs_from_stored_cubes(tmp_path):
    ell = np.round(np.linspace(0.4, 2.5, 43), 10)
    # U(ell) with a maximum at 0.8 and a minimum at 1.6 (derivative (ell-0.8)(ell-1.6))
    u = 1e-21 * (ell ** 3 / 3 - 1.2 * ell ** 2 + 1.28 * ell)
    fig9 = _cube(("lattice", "boundary", "ell"),
                 {"lattice": ["bcc", "fcc"], "boundary": ["tinfoil"], "ell": ell}, U_el=u)
    fig9.to_netcdf(tmp_path / "fig9.nc")
    ell10 = np.round(np.linspace(0.4, 2.5, 22), 10)
    strain = -(ell10 - 0.75) * (ell10 - 1.65) * 1e-3  # positive between 0.75 and 1.65
    fig10 = _cube(("lattice", "boundary", "ell"),
                  {"lattice": ["bcc", "fcc", "sc"], "boundary": ["tinfoil"], "ell": ell10},
                  strain=strain)
    fig10.to_netcdf(tmp_path / "fig10.nc")
    E = np.array([0.0, 250e6])
    fig6 = _cube(("lattice", "boundary", "E"),
                 {"lattice": ["sc", "bcc"], "boundary": ["vacuum-box"], "E": E},
                 strain=np.array([[0.0, -1e-3], [0.0, 2e-4]])[:, None, :])
    fig6.to_netcdf(tmp_path / "fig6.nc")

    rc = compare.main(["--results", str(tmp_path)])
    assert rc == 1  # fig8, fig11 and paper-scale are missing: an incomplete comparison
    data = json.loads((tmp_path / "comparison.json").read_text())
    ext = data["fig9"]["bcc/tinfoil"]
    np.testing.assert_allclose(ext["ell_max"], [0.8], atol=1e-3)
    np.testing.assert_allclose(ext["ell_min"], [1.6], atol=1e-3)
    np.testing.assert_allclose(data["fig10"]["bcc/tinfoil"]["crossings"], [0.75, 1.65], atol=0.02)
    assert data["signs"]["strain"]["sc/vacuum-box"] < 0 < data["signs"]["strain"]["bcc/vacuum-box"]
    table = (tmp_path / "comparison.md").read_text()
    assert "0.7664, 1.6565" in table and "0.8000" in table


def test_comparison_never_writes_through_a_planted_link(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    for name in ("comparison.md", "comparison.json"):
        os.symlink(victim, tmp_path / name)
    compare.main(["--results", str(tmp_path)])  # no cubes: an (incomplete) table all the same
    assert victim.read_text() == "keep me"
    for name in ("comparison.md", "comparison.json"):
        assert not (tmp_path / name).is_symlink()
    assert "eqn 47 Maxwell coefficient" in (tmp_path / "comparison.md").read_text()


def test_a_task_stored_once_per_seed_counts_once():
    # a perfect lattice is one task whatever the seed: 16 replicas of one value with error e
    # are one measurement (standard error e), not 16 (e / 4)
    from pipeline.analysis.cubes import replicas
    keys = np.array(["a"] * 16)
    assert replicas(keys).sum() == 15 and not replicas(keys)[0]
    one = compare.status_stats(np.full(16, 2e-4), ["converged"] * 16, np.full(16, 1e-6), keys)
    assert one["converged"]["n"] == 1 and one["converged"]["sem"] == 1e-6
    # sixteen distinct seeds: the standard error over the seeds
    v = np.linspace(1e-4, 3e-4, 16)
    many = compare.status_stats(v, ["converged"] * 16, None, np.array(list("abcdefghijklmnop")))
    assert many["converged"]["n"] == 16
    assert np.isclose(many["converged"]["sem"], v.std(ddof=1) / 4)
    # replicas along the seed axis of a 2-D grid (seed last), one row seed-free
    k2 = np.array([["x"] * 4, ["p", "q", "r", "s"]])
    assert replicas(k2, axis=1).tolist() == [[False, True, True, True], [False] * 4]


def test_strong_regime_rows_keep_each_modulus_and_status_apart(tmp_path):
    # fig6-strong: a Y axis (soft matrix and printed modulus), random seeds with one contact and
    # one clamped task at 250 MV/m: the soft-matrix row averages only the equilibria, each
    # status apart, and counts the clamped one
    E = np.array([0.0, 250e6])
    coords = {"lattice": ["sc", "random"], "Y": [300.0, 1e5], "E": E, "seed": [0, 1, 2]}
    strain = np.zeros((2, 2, 2, 3))
    strain[1, 0, 1] = [-0.02, -0.04, np.nan]             # random, 300 Pa, 250 MV/m
    strain[0, :, 1] = [[-0.3] * 3, [-1e-4] * 3]            # sc, both moduli
    cube = _cube(("lattice", "Y", "E", "seed"), coords, strain=strain,
                 strain_err=np.full(strain.shape, 1e-6))
    cube["status"][1, 0, 1] = ["contact", "contact", "clamped"]
    cube["task_key"] = (("lattice", "Y", "E", "seed"),
                        np.array([f"k{i}" for i in range(strain.size)]).reshape(strain.shape))
    cube.attrs["boundary"] = "vacuum-box-center"
    cube.to_netcdf(tmp_path / "fig6-strong.nc")
    compare.main(["--results", str(tmp_path)])
    table = (tmp_path / "comparison.md").read_text()
    row = next(r for r in table.splitlines()
               if r.startswith("| Fig. 6 RANDOM strain at 250 MV/m, soft matrix, quasistatic"))
    # mean of -2 % and -4 %: -3 %, standard error 1 %; the clamped task is counted, not averaged
    assert "pairs in contact -3.00e+00 +- 1.0e+00 % (2 tasks)" in row, row
    assert "1 without equilibrium" in row and "Y = 300 Pa" in row, row
    assert "1/3 clamped" in row, row
    assert any(r.startswith("| Fig. 6 SC strain at 250 MV/m, quasistatic") and "Y = 100000 Pa"
               in r for r in table.splitlines()), table
