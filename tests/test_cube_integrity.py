"""Cube integrity: the checksum every reader verifies, bytes flipped across a cube, rebuilding
a failing cube from its verified records."""
from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from pipeline import api, cli
from pipeline.campaign import expand, parse_campaign
from pipeline.errors import CubeUnreadable
from pipeline.scenes import SCENES
from pipeline.store import Store
from pipeline.store.runlog import RunLog

TEXT = """\
scene: energy
name: flip
grid:
  lattice: [sc, bcc]
  E: [1.0e8, 2.5e8]
  ell: [0.8, 1.0]
params:
  N: 250
"""


def _stored_cube(results):
    """A cube assembled and written by the store from 7 of its 8 records (one missing, some
    failed), and a run-log entry carrying its campaign, as a campaign run leaves them."""
    c = parse_campaign(TEXT)
    tasks = expand(c)
    store = Store(results)
    for i, t in enumerate(tasks[:-1]):
        store.write_record(key=t.key, scene="energy", params=t.params,
                           result={"outputs": {"U_el": -1.0 - i, "P_z": 2.0 * i},
                                   "status": "failed" if i % 3 == 0 else "converged",
                                   "message": f"task {i}", "wall_time": 0.5, "cpu_time": 0.25})
    outputs = SCENES["energy"].outputs
    path = store.write_cube("flip", store.assemble(c, tasks, scene_outputs=outputs))
    return store, c, path


def test_every_byte_flip_is_caught_or_changes_nothing_a_reader_decodes(results):
    store, c, path = _stored_cube(results)
    data = path.read_bytes()
    original = xr.open_dataset(path).load()
    assert store.check_cube("flip")[0] == "verified"
    outcome = {"refused": 0, "harmless": 0}
    positions = range(3, len(data), max(1, len(data) // 150))  # ~150 flips across the file
    for pos in positions:
        flipped = bytearray(data)
        flipped[pos] ^= 0xFF
        path.write_bytes(bytes(flipped))
        state, ds, reason = Store(results).check_cube("flip", decode=True)
        if state == "corrupt":
            assert reason, pos
            outcome["refused"] += 1
            continue
        # not refused: the bytes changed are bytes no reader decodes (HDF5 free space); the
        # index still notices the file is not the one written, and the cube is unchanged
        assert state == "verified" and "not those indexed" in reason, (pos, state, reason)
        xr.testing.assert_identical(ds, original)
        outcome["harmless"] += 1
    assert outcome["refused"] + outcome["harmless"] == len(positions)
    assert outcome["refused"] > len(positions) // 2, outcome


def _flip_value(path, value: float) -> None:
    import struct
    data = bytearray(path.read_bytes())
    at = data.find(struct.pack("<d", value))
    assert at > 0
    data[at:at + 8] = struct.pack("<d", value / 2)   # one value halved, as in issue 18
    path.write_bytes(bytes(data))


def test_a_changed_value_is_refused_by_every_reader_without_a_campaign(results, capsys):
    store, c, path = _stored_cube(results)
    _flip_value(path, -2.0)
    for call in (lambda: api.load("flip", results=results),
                 lambda: api.verify_cubes(results=results),
                 lambda: api.figure("flip", results=results)):
        with pytest.raises(CubeUnreadable, match="checksum mismatch.*rerun `python -m "
                                                 "pipeline campaign flip.yaml`"):
            call()
    (results / "fig10.nc").write_bytes(path.read_bytes())     # a cube compare reads
    for argv in (["report", "flip"], ["figure", "flip"], ["compare"], ["figure", "fig10"]):
        assert cli.main(argv + ["--results", str(results)]) == 1
        assert "checksum mismatch" in capsys.readouterr().err
    assert not (results / "figures" / "flip.png").exists()
    assert not (results / "comparison.md").exists()


def test_a_failing_cube_is_rebuilt_from_its_verified_records(results, caplog):
    store, c, path = _stored_cube(results)
    good = xr.open_dataset(path).load()
    runlog = RunLog(store, c, workers=1, scheduler=None, client=None, force=False)
    runlog.start(n_tasks=8, states={}, n_todo=0, bad={"corrupt": 0, "unverified": 0})
    _flip_value(path, -2.0)
    with caplog.at_level("WARNING", logger="pipeline"):
        cube = api.load("flip", results=results)
    assert "checksum mismatch: its contents changed after it was written; rebuilt from its " \
           "verified task records (8 tasks, the campaign text of run" in caplog.text
    assert float(cube["U_el"].sel(lattice="sc", E=1e8, ell=1.0)) == -2.0
    xr.testing.assert_identical(cube.drop_attrs(), good.drop_attrs())
    assert store.check_cube("flip")[0] == "verified"
    # a record altered too is not taken into the rebuilt cube: it is corrupt there
    key = str(good["task_key"].sel(lattice="sc", E=1e8, ell=1.0).item())
    _flip_value(store.record_path(key), -2.0)
    _flip_value(path, -3.0)
    cube = api.load("flip", results=results)
    point = cube.sel(lattice="sc", E=1e8, ell=1.0)
    assert point["status"].item() == "corrupt" and np.isnan(float(point["U_el"]))
