"""The store: record round trip, re-check on load, atomic writes, the assembled cube."""
from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

from pipeline.campaign import parse_campaign
from pipeline.errors import StoreCorrupted
from pipeline.expand import expand
from pipeline.store import Store, results_dir

TEXT = """\
scene: energy
name: cube
grid:
  lattice: [sc, bcc]
  E: [1.0e8, 2.5e8]
params:
  N: 16
"""


def _result(u, status="converged", message=""):
    return {"outputs": {"U_el": u, "P_z": 2 * u, "wall_time": 0.5}, "status": status,
            "message": message, "wall_time": 0.5}


@pytest.fixture
def filled(results):
    """A store with 3 of the 4 tasks of TEXT written (one failed), and the campaign."""
    c = parse_campaign(TEXT)
    tasks = expand(c)
    store = Store()
    store.write_record(key=tasks[0].key, scene="energy", params=tasks[0].params,
                       result=_result(-1.0))
    store.write_record(key=tasks[1].key, scene="energy", params=tasks[1].params,
                       result=_result(-2.0))
    store.write_record(key=tasks[3].key, scene="energy", params=tasks[3].params,
                       result={"outputs": {}, "status": "failed", "message": "ValueError: boom"})
    return store, c, tasks


def test_results_dir_resolution(tmp_path, monkeypatch):
    monkeypatch.setenv("ELECTROSTRICTION_RESULTS", str(tmp_path / "r"))
    assert results_dir() == tmp_path / "r"
    assert results_dir(tmp_path / "x") == tmp_path / "x"
    monkeypatch.delenv("ELECTROSTRICTION_RESULTS")
    monkeypatch.chdir(tmp_path)  # no project here: falls back to the checkout's results/
    assert results_dir().name == "results"


def test_record_round_trip(filled):
    store, c, tasks = filled
    ds = store.read_record(tasks[0].key)
    assert ds.attrs["key"] == tasks[0].key and ds.attrs["status"] == "converged"
    assert json.loads(ds.attrs["task_json"])["params"]["lattice"] == "sc"
    assert float(ds["U_el"]) == -1.0 and ds["U_el"].attrs["units"] == "J"
    assert store.state(tasks[0].key) == "done"
    assert store.state(tasks[2].key) == "missing"
    assert store.state(tasks[3].key) == "failed"
    assert not list(store.tasks_dir.glob(".*"))  # no temporary files left behind


def test_record_key_must_match_params(results):
    (t,) = expand(parse_campaign("scene: energy\nname: k\n"))
    with pytest.raises(ValueError, match="does not match its parameters"):
        Store().write_record(key="0" * 64, scene="energy", params=t.params, result=_result(1.0))


def test_garbage_truncated_and_mismatched_records_are_corrupt(filled):
    store, c, tasks = filled
    a, b, _, d = (t.key for t in tasks)
    good = store.record_path(a).read_bytes()
    store.record_path(b).write_bytes(good)                      # a valid file under another key
    store.record_path(d).write_bytes(good[: len(good) // 2])    # truncated
    for key in (b, d):
        with pytest.raises(StoreCorrupted, match=key[:12]):
            store.read_record(key)
        assert store.state(key) == "corrupt"
    store.record_path(d).write_bytes(b"not a netcdf file")      # garbage
    assert store.state(d) == "corrupt"
    assert store.state(a) == "done"


def test_tampered_parameters_are_corrupt(filled):
    store, c, tasks = filled
    ds = store.read_record(tasks[0].key)
    ds.attrs["task_json"] = ds.attrs["task_json"].replace('"sc"', '"fcc"')
    ds.to_netcdf(store.record_path(tasks[0].key))
    assert store.state(tasks[0].key) == "corrupt"


def test_failed_write_leaves_nothing(results, monkeypatch):
    (t,) = expand(parse_campaign("scene: energy\nname: w\n"))
    store = Store()

    def boom(self, *a, **k):
        raise OSError("disk full")
    monkeypatch.setattr(xr.Dataset, "to_netcdf", boom)
    with pytest.raises(OSError, match="disk full"):
        store.write_record(key=t.key, scene="energy", params=t.params, result=_result(1.0))
    assert list(store.tasks_dir.iterdir()) == []


def test_cube_full_grid_with_missing_and_failed(filled):
    store, c, tasks = filled
    cube = store.assemble(c, tasks, scene_outputs=("U_el", "P_z", "mu"))
    assert cube["U_el"].dims == ("lattice", "E")
    np.testing.assert_array_equal(cube["U_el"].values, [[-1.0, -2.0], [np.nan, np.nan]])
    np.testing.assert_array_equal(cube["P_z"].values, [[-2.0, -4.0], [np.nan, np.nan]])
    assert np.isnan(cube["mu"].values).all()  # declared by the scene, absent from records
    assert cube["status"].values.tolist() == [["converged", "converged"], ["missing", "failed"]]
    assert cube["message"].values[1, 1] == "ValueError: boom"
    assert cube["task_key"].values[0, 1] == tasks[1].key


def test_cube_file_opens_and_selects(filled):
    store, c, tasks = filled
    path = store.write_cube(c.name, store.assemble(c, tasks, scene_outputs=("U_el",)))
    with xr.open_dataset(path) as ds:
        assert float(ds.sel(lattice="sc", E=2.5e8)["U_el"]) == -2.0
        assert ds.sel(lattice="bcc", E=2.5e8)["status"].item() == "failed"
        for name, var in ds.variables.items():
            assert "units" in var.attrs and "long_name" in var.attrs, name
        assert ds["E"].attrs["units"] == "V m-1"
        assert ds.attrs["campaign_text"] == TEXT and ds.attrs["eta"] == 0.0083
        assert ds.attrs["induction"] == 0 and ds.attrs["n_cells"] == "null"
        for key in ("code_revision", "code_dirty", "package_versions", "created",
                    "schema_version"):
            assert key in ds.attrs
        assert json.loads(ds.attrs["status_counts"]) == {"converged": 2, "failed": 1,
                                                         "missing": 1}


def test_time_series_records_share_a_time_dim(results):
    c = parse_campaign("scene: energy\nname: ts\ngrid:\n  E: [1.0e8, 2.0e8]\n")
    tasks = expand(c)
    store = Store()
    for t, n in zip(tasks, (3, 4)):
        store.write_record(key=t.key, scene="energy", params=t.params, result={
            "outputs": {"strain": np.arange(n) * 0.1}, "coords": {"time": np.arange(n) * 1e-9},
            "dims": {"strain": ("time",)}, "status": "converged"})
    cube = store.assemble(c, tasks)
    assert cube["strain"].dims == ("E", "time") and cube.sizes["time"] == 4
    np.testing.assert_allclose(cube["strain"].values[0], [0.0, 0.1, 0.2, np.nan])
    assert cube["time"].attrs["units"] == "s"


def test_run_log_is_append_only(results):
    store = Store()
    store.append_run({"event": "start", "n": 1})
    store.append_run({"event": "end", "n": 2})
    with open(store.run_log, "a") as fh:
        fh.write('{"event": "trunc')  # a line cut by a kill is skipped, not fatal
    assert [r["n"] for r in store.runs()] == [1, 2]


def test_records_of_other_kernel_code_are_reported_stale(filled, monkeypatch):
    store, c, tasks = filled
    assert store.inspect(tasks[0].key) == ("done", False)
    monkeypatch.setattr("pipeline.store.kernel_hash", lambda: "another-kernel")
    assert store.inspect(tasks[0].key) == ("done", True)  # still usable, but flagged
    cube = store.assemble(c, tasks)
    assert cube.attrs["n_stale_records"] == 3
