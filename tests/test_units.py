"""One unit table (pipeline.store.units): every entry read alike by plain pint and by
cf_xarray's UDUNITS registry, every units string of the parameters and variables one of them,
and every units attribute of a cube of every shipped campaign parsed by both."""
from __future__ import annotations

from pathlib import Path

import pint
import pytest
import xarray as xr

from pipeline.campaign import PARAMS, expand, load_campaign
from pipeline.scenes import SCENES
from pipeline.store import Store
from pipeline.store.records import build_record
from pipeline.store.units import UNITS
from pipeline.store.variables import VARIABLES, add_variables

cf = pytest.importorskip("cf_xarray.units")
PLAIN = pint.UnitRegistry()
CAMPAIGNS = sorted((Path(__file__).resolve().parent.parent / "campaigns").glob("*.yaml"))

# each unit of the table spelled independently, in pint's long names
MEANT = {"1": "dimensionless", "m": "meter", "1/m": "1/meter", "s": "second", "K": "kelvin",
         "kg/m^3": "kilogram/meter**3", "N": "newton", "N/m": "newton/meter",
         "Pa": "pascal", "J": "joule", "V/m": "volt/meter", "coulomb m": "ampere*second*meter",
         "m^2/V^2": "meter**2/volt**2"}


def _read(units: str):
    """(plain pint, cf_xarray) quantities of 1 ``units`` (raises if either refuses it)."""
    return PLAIN.Quantity(1, units), cf.units.Quantity(1, units)


@pytest.mark.parametrize("units", sorted(UNITS))
def test_every_unit_of_the_table_reads_alike_in_plain_pint_and_cf_xarray(units):
    plain, udunits = _read(units)
    assert plain.to(MEANT[units]).magnitude == pytest.approx(1.0, rel=1e-15)
    assert udunits.to(MEANT[units]).magnitude == pytest.approx(1.0, rel=1e-15)


def test_one_spelling_per_unit():
    assert set(MEANT) == set(UNITS)
    dims = [PLAIN.Quantity(1, u).dimensionality for u in UNITS]
    assert len({str(d) for d in dims}) == len(dims)   # no unit spelled twice


def test_parameters_and_variables_use_the_table():
    for name, spec in PARAMS.items():
        assert spec.units in UNITS, name
    for name, (units, _) in VARIABLES.items():
        assert units is None or units in UNITS, name
    for scene in SCENES.values():
        for name, (units, _) in scene.variables.items():
            assert units is None or units in UNITS, (scene.name, name)
    with pytest.raises(ValueError, match="units 'V m-1' are not in pipeline.store.units"):
        add_variables({"my_field": ("V m-1", "a field")})
    assert "my_field" not in VARIABLES


def _synthetic_cube(campaign, store):
    """The cube of ``campaign`` assembled by the store from one synthetic record (the
    scene's declared outputs, cost and worker) standing for each of its tasks, as written."""
    tasks = expand(campaign)
    scene = SCENES[campaign.scene]
    t = tasks[0]
    ds = build_record(key=t.key, scene=t.scene, params=t.params, result={
        "outputs": {v: 1.0 for v in scene.outputs}, "status": "converged", "message": "",
        "wall_time": 1.0, "cpu_time": 1.0})
    cube = store.assemble(campaign, tasks, scene_outputs=scene.outputs,
                          records={k.key: ("done", ds, "") for k in tasks})
    path = store.write_cube(campaign.name, cube)
    return xr.open_dataset(path)


@pytest.mark.parametrize("path", CAMPAIGNS, ids=[p.stem for p in CAMPAIGNS])
def test_every_units_attribute_of_every_shipped_campaign_cube_parses(path, tmp_path):
    with _synthetic_cube(load_campaign(path), Store(tmp_path)) as cube:
        seen = 0
        for name, var in cube.variables.items():
            units = var.attrs.get("units")
            if units is None:
                assert var.dtype.kind in "OUS" or name in ("status_flag",), name
                continue
            assert units in UNITS, (name, units)
            plain, udunits = _read(units)
            assert plain.dimensionality == udunits.dimensionality, (name, units)
            seen += 1
        assert seen >= 10
        assert cube["E"].attrs["units"] == "V/m"
