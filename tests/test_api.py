"""pipeline.api as a notebook or script user calls it: campaigns as dicts, YAML text or files,
a Client the user has, results in the current directory, cubes that combine with xarray and
read right in CF tools.

The theory scene (closed forms, no particles) keeps the runs short; a threads-only cluster of
this process is shared by the module.
"""
from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from pipeline import api
from pipeline.campaign import PARAMS
from pipeline.errors import CampaignError, CubeUnreadable, StoreError
from pipeline.store import VARIABLES, Store


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster, Client(cluster) as c:
        yield c


def theory(name, *, grid, **params):
    return {"name": name, "scene": "theory", "grid": grid, "params": params}


def test_a_campaign_as_dict_yaml_text_or_file(tmp_path, client):
    doc = theory("forms", grid={"E": [1.0e8, 2.0e8]}, lattice="bcc")
    from_dict = api.run_campaign(doc, client=client, results=tmp_path / "a", progress=False)
    text = "name: forms\nscene: theory\ngrid:\n  E: [1.0e8, 2.0e8]\nparams:\n  lattice: bcc\n"
    (tmp_path / "forms.yaml").write_text(text)
    from_text = api.run_campaign(text, client=client, results=tmp_path / "b", progress=False)
    from_file = api.run_campaign(tmp_path / "forms.yaml", client=client,
                                 results=tmp_path / "c", progress=False)
    for cube in (from_text, from_file):
        xr.testing.assert_allclose(cube["strain_maxwell"], from_dict["strain_maxwell"])
    # the Maxwell strain is quadratic in the field (eqn 47)
    s = from_dict["strain_maxwell"].values
    np.testing.assert_allclose(s[1] / s[0], 4.0, rtol=1e-12)
    with pytest.raises(CampaignError, match="<dict>: name: missing"):
        api.run_campaign({"scene": "theory"}, client=client, results=tmp_path / "d")


def test_results_go_to_the_current_directory(tmp_path, monkeypatch, client):
    monkeypatch.delenv("ELECTROSTRICTION_RESULTS", raising=False)
    monkeypatch.chdir(tmp_path)
    api.run_campaign(theory("here", grid={"E": [1.0e8]}), client=client, progress=False)
    assert (tmp_path / "results" / "here.nc").exists()
    assert api.status(theory("here", grid={"E": [1.0e8]}))["done"] == 1
    assert float(api.load("here")["E"][0]) == 1.0e8


def test_two_cubes_of_one_scene_combine_without_preprocess(tmp_path, client):
    res = tmp_path / "r"
    for i, eta in enumerate((0.0083, 0.02)):
        api.run_campaign(theory(f"eta{i}", grid={"E": [1.0e8, 2.0e8]}, eta=eta),
                         client=client, results=res, progress=False)
    api.run_campaign(theory("more-E", grid={"E": [3.0e8, 4.0e8]}, eta=0.0083),
                     client=client, results=res, progress=False)
    # cubes that differ in a fixed parameter stack along it; it keeps its units
    with xr.open_mfdataset([res / "eta0.nc", res / "eta1.nc"], combine="nested",
                           concat_dim="eta") as both:
        assert both.sizes["eta"] == 2 and both["eta"].attrs["units"] == "1"
        np.testing.assert_array_equal(both["eta"].values, [0.0083, 0.02])
        # r_p = (gamma V_p / eta)^(1/3) (BCC gamma = 2): the ratio follows from eta alone
        r_p = both["r_p"].isel(E=0).values
        np.testing.assert_allclose(r_p[0] / r_p[1], (0.02 / 0.0083) ** (1 / 3), rtol=1e-12)
    # cubes that split a grid axis join along it
    with xr.open_mfdataset([res / "eta0.nc", res / "more-E.nc"], combine="by_coords") as e:
        np.testing.assert_array_equal(e["E"].values, [1e8, 2e8, 3e8, 4e8])
        assert float(e["eta"]) == 0.0083 and e["E"].attrs["units"] == "V/m"
    a, b = (xr.open_dataset(res / f"eta{i}.nc") for i in range(2))
    with a, b:
        assert xr.concat([a, b], dim="eta").sizes["eta"] == 2


def test_per_task_sizes_are_variables_not_a_wrong_attribute(tmp_path, client):
    cube = api.run_campaign(theory("sizes", grid={"lattice": ["sc", "bcc", "fcc"]},
                                   n_cells=3), client=client, results=tmp_path, progress=False)
    # n_cells = 3 per edge: SC 27, BCC 54, FCC 108 particles (gamma n_cells^3)
    assert cube["N"].dims == ("lattice",) and cube["N"].values.tolist() == [27, 54, 108]
    assert int(cube["n_cells"]) == 3 and "N" not in cube.attrs
    with xr.open_dataset(tmp_path / "sizes.nc") as ds:
        assert ds["N"].values.tolist() == [27, 54, 108]


def test_units_read_as_meant_by_cf_xarray_and_pint():
    from cf_xarray.units import units as ureg     # the test extra installs cf-xarray and pint
    strings = {u for u, _ in VARIABLES.values() if u} | {s.units for s in PARAMS.values()}
    for units in sorted(strings):
        q = ureg.Quantity(1, units)
        dims = q.dimensionality
        # "C" read as degree Celsius and "sigma" as Stefan-Boltzmann were the old mistakes
        assert ("[temperature]" in dims) == (units == "K"), units
    assert ureg.Quantity(1, VARIABLES["mu"][0]).dimensionality == \
        ureg.Quantity(1, "A s m").dimensionality  # a dipole moment: charge times length
    assert ureg.Quantity(1, VARIABLES["chi"][0]).to("N/m").magnitude == 1.0
    assert PARAMS["delta"].units == "1"


def test_status_last_run_and_a_corrupt_cube(tmp_path, client, caplog):
    doc = theory("st", grid={"E": [1.0e8, 2.0e8]})
    assert api.status(doc, results=tmp_path)["missing"] == 2
    assert api.last_run(doc, results=tmp_path) is None
    api.run_campaign(doc, client=client, results=tmp_path, progress=False)
    assert api.status(doc, results=tmp_path) == {"done": 2, "failed": 0, "missing": 0,
                                                  "corrupt": 0, "unverified": 0, "running": 0,
                                                  "total": 2, "stale": 0}
    assert api.last_run(doc, results=tmp_path)["state"] == "finished"
    good = api.load("st", results=tmp_path)
    (tmp_path / "st.nc").write_bytes(b"\x89HDF\r\n\x1a\n cut short")
    with pytest.raises(CubeUnreadable, match="st.nc: cannot read the cube .*not a readable "
                                             "netCDF file.*rerun `python -m pipeline campaign"):
        api.load("st", results=tmp_path, rebuild=False)
    # rebuilt from the verified records (the campaign text is in the run log), with a warning
    with caplog.at_level("WARNING", logger="pipeline"):
        again = api.load("st", results=tmp_path)
    assert "not a readable netCDF file (OSError); rebuilt from its verified task records (2 " \
           "tasks, the campaign text of run" in caplog.text
    xr.testing.assert_identical(again.drop_attrs(), good.drop_attrs())
    with pytest.raises(FileNotFoundError, match="no cube"):
        Store(tmp_path).load_cube("absent")
