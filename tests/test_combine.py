"""Cubes that combine the way xarray users combine files: every parameter a coordinate in
every cube of a scene, xr.open_mfdataset on real cubes of different campaigns whose grids do not
overlap, expand_fixed, api.open_cubes with every cube's provenance."""
from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

from pipeline import api
from pipeline.campaign import PARAMS, expand, parse_campaign
from pipeline.execute.tasks import run_task
from pipeline.scenes import SCENES
from pipeline.store import Store
from pipeline.store.combine import combine_provenance, expand_fixed
from pipeline.store.rebuild import assemble_and_write

LATTICES = "scene: theory\nname: by-lattice\ngrid:\n  lattice: [bcc, fcc]\n  E: [1.0e8, 2.0e8]\n" \
           "params:\n  n_cells: 3\n"                  # N resolved per lattice: 54, 108
ONE_LATTICE = "scene: theory\nname: sc-only\ngrid:\n  E: [1.0e8, 2.0e8]\nparams:\n" \
              "  lattice: sc\n  n_cells: 3\n"          # N fixed: 27
HIGHER_FIELD = "scene: theory\nname: higher-field\ngrid:\n  lattice: [bcc, fcc]\n  E: [3.0e8]\n" \
               "params:\n  n_cells: 3\n"


def _real_cube(results, text):
    """A campaign's cube as a run makes it: each task by the scene's own code (in this
    process), its record written and verified, the cube assembled and written with its
    checksum."""
    c = parse_campaign(text)
    tasks = expand(c)
    store = Store(results)
    for t in {t.key: t for t in tasks}.values():
        store.write_record(key=t.key, scene=t.scene, params=t.params,
                           result=run_task(t.scene, t.params, t.key))
    assemble_and_write(store, c, tasks, scene_outputs=SCENES[c.scene].outputs)
    return store.cube_path(c.name)


@pytest.fixture(scope="module")
def cubes(tmp_path_factory):
    results = tmp_path_factory.mktemp("results")
    return results, {t.split("name: ")[1].split("\n")[0]: _real_cube(results, t)
                     for t in (LATTICES, ONE_LATTICE, HIGHER_FIELD)}


def test_every_parameter_is_a_coordinate_with_units_in_every_cube(cubes):
    _, paths = cubes
    for path in paths.values():
        with xr.open_dataset(path) as ds:
            params = [n for n in ds.variables if n in PARAMS]
            assert {"N", "n_cells", "lattice", "E", "eta"} <= set(params)
            for n in params:
                assert n in ds.coords, (path.name, n)          # never a data variable
                if ds[n].dtype.kind in "fiu":
                    assert ds[n].attrs["units"] == PARAMS[n].units
    with xr.open_dataset(paths["by-lattice"]) as a, xr.open_dataset(paths["sc-only"]) as b:
        assert a["N"].dims == ("lattice", "E") and b["N"].dims == ()   # resolved / fixed


def _value(path, var, **sel):
    with xr.open_dataset(path) as ds:
        return float(ds[var].sel(sel))


def test_open_mfdataset_by_coords_on_cubes_whose_grids_do_not_overlap(cubes):
    _, paths = cubes
    with xr.open_mfdataset([paths["by-lattice"], paths["higher-field"]], combine="by_coords",
                           combine_attrs=combine_provenance) as ds:
        assert ds["E"].values.tolist() == [1e8, 2e8, 3e8] and ds.sizes["lattice"] == 2
        assert ds["N"].sel(lattice="fcc").values.tolist() == [108] * 3
        for E, name in ((2e8, "by-lattice"), (3e8, "higher-field")):
            assert float(ds["mu"].sel(lattice="bcc", E=E)) == \
                _value(paths[name], "mu", lattice="bcc", E=E)
        sources = json.loads(ds.attrs["provenance"])
        assert [s["campaign"] for s in sources] == ["by-lattice", "higher-field"]
        assert all(s["checksum"].startswith("sha256:") for s in sources)
        assert "checksum" not in ds.attrs and ds.attrs["n_cubes"] == 2


def test_expand_fixed_combines_cubes_that_differ_in_a_fixed_parameter(cubes):
    _, paths = cubes
    # sc-only has the lattice as a fixed parameter: a length-1 dimension after expand_fixed
    with xr.open_mfdataset([paths["by-lattice"], paths["sc-only"]], combine="by_coords",
                           preprocess=expand_fixed, combine_attrs=combine_provenance) as ds:
        assert ds["lattice"].values.tolist() == ["bcc", "fcc", "sc"]
        assert ds["N"].sel(E=1e8).values.ravel().tolist() == [54, 108, 27]
        assert float(ds["A"].sel(lattice="sc", E=2e8).squeeze()) == \
            _value(paths["sc-only"], "A", E=2e8)
        assert ds.sizes["eta"] == 1 and ds["eta"].attrs["units"] == "1"


def test_open_cubes_verifies_expands_what_varies_and_keeps_every_provenance(cubes):
    results, paths = cubes
    ds = api.open_cubes(["by-lattice", "sc-only", paths["higher-field"]], results=results)
    assert ds["lattice"].values.tolist() == ["bcc", "fcc", "sc"]
    assert ds["E"].values.tolist() == [1e8, 2e8, 3e8]
    assert "eta" not in ds.dims and float(ds["eta"]) == 0.0083   # equal in all: stays scalar
    assert ds["source_cube"].sel(lattice="fcc", E=3e8).item() == "higher-field"
    assert ds["source_cube"].sel(lattice="sc", E=1e8).item() == "sc-only"
    hole = ds.sel(lattice="sc", E=3e8)                             # in no cube
    assert hole["status"].item() == "missing" and np.isnan(float(hole["A"]))
    assert ds["status_flag"].dtype == np.int8
    assert ds.attrs["n_cubes"] == 3
    assert {s["campaign"] for s in json.loads(ds.attrs["provenance"])} == set(paths)
    for name, path in paths.items():
        with xr.open_dataset(path) as one:
            src = one.expand_dims("lattice") if "lattice" not in one.dims else one
            np.testing.assert_array_equal(ds["Y_eff"].sel(lattice=src["lattice"],
                                                          E=src["E"]).values,
                                          src["Y_eff"].values)
    with pytest.raises(ValueError, match="cubes of one scene"):
        other = Store(results)
        with xr.open_dataset(paths["sc-only"]) as one:
            cube = one.load()
        cube.attrs["scene"] = "energy"
        other.write_cube("other-scene", cube)
        api.open_cubes(["sc-only", "other-scene"], results=results)


SC_AXIS = "scene: theory\nname: sc-axis\ngrid:\n  lattice: [sc]\n  E: [1.5e8]\nparams:\n" \
          "  n_cells: 3\n"   # a one-value lattice axis: N stays a scalar coordinate (27)


def test_open_cubes_spreads_a_scalar_N_along_the_lattice_axis_of_the_other(cubes, tmp_path):
    # fig6-strong-md (lattice: [random], N scalar) beside fig6-strong-md-lattices (N per
    # lattice), on grids that do not tile (the outer merge): the scalar N is that lattice's
    # value in the combination, not a conflict
    results, _ = cubes
    path = _real_cube(results, SC_AXIS)
    with xr.open_dataset(path) as one:
        assert one["N"].ndim == 0 and int(one["N"]) == 27
    ds = api.open_cubes(["by-lattice", "sc-axis"], results=results)
    assert "lattice" in ds["N"].dims
    for lat, n in {"bcc": 54, "fcc": 108, "sc": 27}.items():
        v = ds["N"].sel(lattice=lat).values.astype(float)     # NaN where no cube has a task
        assert set(np.unique(v[np.isfinite(v)]).tolist()) == {n}
