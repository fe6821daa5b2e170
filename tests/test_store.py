"""The store: record round trip, re-check on load, atomic writes, the assembled cube."""
from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline.store import safe_io
from pipeline.campaign import parse_campaign
from pipeline.errors import StoreCorrupted, StoreError
from pipeline.campaign.expand import expand
from pipeline.store import Store, record_checksum, results_dir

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
    monkeypatch.chdir(tmp_path)  # the current directory, never the package's checkout
    assert results_dir() == tmp_path / "results"


def test_record_round_trip(filled):
    store, c, tasks = filled
    ds = store.read_record(tasks[0].key)
    assert ds.attrs["key"] == tasks[0].key and ds.attrs["status"] == "converged"
    assert json.loads(ds.attrs["task_json"])["params"]["lattice"] == "sc"
    assert float(ds["U_el"]) == -1.0 and ds["U_el"].attrs["units"] == "J"
    assert ds.attrs["checksum"] == record_checksum(ds)  # what was read is what was written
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


@pytest.mark.parametrize("error", [OSError(28, "No space left on device"),
                                   RuntimeError("NetCDF: HDF error"),
                                   PermissionError(13, "Permission denied"),
                                   MemoryError()])
def test_failed_write_leaves_nothing(results, monkeypatch, error):
    (t,) = expand(parse_campaign("scene: energy\nname: w\n"))
    store = Store()

    def half_written(self, path, *a, **k):  # a writer that dies after writing part of a file
        with open(path, "wb") as fh:
            fh.write(b"\x89HDF\r\n\x1a\n half")
        raise error
    monkeypatch.setattr(xr.Dataset, "to_netcdf", half_written)
    if isinstance(error, MemoryError):
        with pytest.raises(MemoryError):
            store.write_record(key=t.key, scene="energy", params=t.params, result=_result(1.0))
    else:
        with pytest.raises(StoreError, match="cannot write") as exc:
            store.write_record(key=t.key, scene="energy", params=t.params, result=_result(1.0))
        # one message naming the file and what to do
        assert str(store.record_path(t.key)) in str(exc.value)
        assert "--results" in str(exc.value) and "free space" in str(exc.value)
    assert list(store.tasks_dir.iterdir()) == []
    assert store.state(t.key) == "missing"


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
            assert "long_name" in var.attrs, name
            # units on every quantity, none on text or flags (CF)
            quantity = var.dtype.kind not in "OUS" and "flag_meanings" not in var.attrs
            assert ("units" in var.attrs) == quantity, name
        assert ds["E"].attrs["units"] == "V/m"
        assert ds.attrs["campaign_text"] == TEXT
        # fixed parameters: scalar coordinates with units, not attributes
        assert ds["eta"].item() == 0.0083 and ds["eta"].attrs["units"] == "1"
        assert ds["sigma"].attrs["units"] == "m" and ds["induction"].item() == False  # noqa
        assert "eta" not in ds.attrs and "n_cells" not in ds.attrs
        # N was resolved per lattice (16 -> SC 3^3 = 27, BCC 2*2^3 = 16): a variable on the grid
        assert ds["N"].dims == ("lattice", "E")
        assert ds["N"].sel(lattice="sc").values.tolist() == [27, 27]
        assert ds["N"].sel(lattice="bcc").values.tolist() == [16, 16]
        assert ds["n_cells"].sel(lattice="sc").values.tolist() == [3, 3]
        for key in ("code_revision", "code_dirty", "package_versions", "created",
                    "schema_version", "history", "references", "source"):
            assert key in ds.attrs
        assert ds.attrs["Conventions"] == "CF-1.8"
        assert "10.1039/C5CP05518A" in ds.attrs["references"]
        # status as CF flags beside the text
        flag = ds["status_flag"]
        meanings = flag.attrs["flag_meanings"].split()
        assert flag.attrs["standard_name"] == "status_flag"
        assert list(flag.attrs["flag_values"]) == list(range(len(meanings)))
        decoded = np.array(meanings, dtype=object)[flag.values]
        np.testing.assert_array_equal(decoded, ds["status"].values)
        assert ds["U_el"].attrs["ancillary_variables"] == "status_flag"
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
    monkeypatch.setattr("pipeline.store.provenance.kernel_hash", lambda: "another-kernel")
    assert store.inspect(tasks[0].key) == ("done", True)  # still usable, but flagged
    cube = store.assemble(c, tasks)
    assert cube.attrs["n_stale_records"] == 3


# --- records that prove their values ---------------------------------------------------------

def _series_record(store, task):
    """A record whose data regions are easy to find: a scalar and a 64-value time series."""
    series = np.linspace(1.2345e-3, 9.876e-3, 64) * (1 + 1e-9 * np.arange(64))
    store.write_record(key=task.key, scene="energy", params=task.params, result={
        "outputs": {"U_el": -1.2345678912345e-19, "strain_t": series},
        "coords": {"time": np.arange(64) * 1e-9}, "dims": {"strain_t": ("time",)},
        "status": "converged", "wall_time": 0.5, "cpu_time": 0.4})
    return series


def test_every_byte_edit_of_a_data_variable_is_detected(results):
    (t,) = expand(parse_campaign("scene: energy\nname: b\n"))
    store = Store()
    series = _series_record(store, t)
    path = store.record_path(t.key)
    original = path.read_bytes()
    regions = []
    for value in (series, np.float64(-1.2345678912345e-19)):
        raw = np.asarray(value, dtype="<f8").tobytes()
        at = original.find(raw)
        assert at >= 0 and original.find(raw, at + 1) < 0  # the variable's data, found once
        regions.append(range(at, at + len(raw)))
    edits = 0
    for region in regions:
        for i in region:
            data = bytearray(original)
            data[i] ^= 0xFF
            path.write_bytes(bytes(data))
            state, ds, reason = store.load_record(t.key)
            assert state == "corrupt" and ds is None, i
            assert "checksum" in reason
            edits += 1
    assert edits == 64 * 8 + 8
    path.write_bytes(original)
    assert store.load_record(t.key)[0] == "done"


def test_values_and_status_changed_in_place_are_corrupt(filled):
    import netCDF4
    store, c, tasks = filled
    with netCDF4.Dataset(store.record_path(tasks[0].key), "r+") as nc:
        nc["U_el"][...] = nc["U_el"][...] * 1000       # the stored value x1000
    with netCDF4.Dataset(store.record_path(tasks[3].key), "r+") as nc:
        nc.setncattr("status", "converged")           # a failed task passed off as converged
    for k in (tasks[0].key, tasks[3].key):
        assert store.load_record(k)[0] == "corrupt"
        assert store.state(Store().record_path(k).stem) == "corrupt"  # a fresh store agrees
    cube = store.assemble(c, tasks)
    assert cube["status"].values[0, 0] == "corrupt" and np.isnan(cube["U_el"].values[0, 0])
    assert "recomputed by the next run" in cube["message"].values[0, 0]


def test_records_without_a_checksum_are_unverified(filled):
    import netCDF4
    store, c, tasks = filled
    with netCDF4.Dataset(store.record_path(tasks[1].key), "r+") as nc:
        nc.delncattr("checksum")                      # as records were written before
    state, ds, reason = store.load_record(tasks[1].key)
    assert state == "unverified" and float(ds["U_el"]) == -2.0 and "checksum" in reason
    from pipeline import api
    counts = api.status(c)
    assert counts["unverified"] == 1 and counts["done"] == 1 and counts["failed"] == 1


def test_record_stores_cpu_time_and_worker(results):
    (t,) = expand(parse_campaign("scene: energy\nname: p\n"))
    store = Store()
    prov = {"host": "node7", "pid": 4242, "kernel_hash": "0123abcd", "version": "9.9",
            "code_revision": "v9.9", "code_commit": "f" * 40, "code_dirty": False,
            "package_versions": {"numpy": "1"}}
    store.write_record(key=t.key, scene="energy", params=t.params,
                       result={**_result(1.0), "cpu_time": 0.25, "provenance": prov})
    ds = store.read_record(t.key)
    assert float(ds["cpu_time"]) == 0.25 and ds["cpu_time"].attrs["units"] == "s"
    assert ds["worker"].item() == "node7:4242" and "units" not in ds["worker"].attrs
    # the worker's code, not this process's
    assert ds.attrs["kernel_hash"] == "0123abcd" and ds.attrs["code_revision"] == "v9.9"
    assert store.inspect(t.key) == ("done", True)


# --- the record index ------------------------------------------------------------------------

@pytest.fixture
def count_verifications(monkeypatch):
    calls = []
    real = Store._verify

    def counting(key, path):
        calls.append(key)
        return real(key, path)
    monkeypatch.setattr(Store, "_verify", staticmethod(counting))
    return calls


def test_index_answers_without_opening_records(results, count_verifications):
    c = parse_campaign("scene: energy\nname: ix\ngrid:\n  E: {start: 1.0e6, stop: 3.0e6, "
                       "num: 30}\n")
    tasks = expand(c)
    writer = Store()
    for i, t in enumerate(tasks):
        writer.write_record(key=t.key, scene="energy", params=t.params, result=_result(-i))
    calls = count_verifications
    assert [Store().state(t.key) for t in tasks] == ["done"] * 30 and calls == []
    # a record changed after it was indexed is opened again (and found corrupt)
    import netCDF4
    with netCDF4.Dataset(writer.record_path(tasks[4].key), "r+") as nc:
        nc["U_el"][...] = 123.0
    assert Store().state(tasks[4].key) == "corrupt" and calls == [tasks[4].key]
    # no index: every record is verified once and the index rebuilt
    (results / "index.jsonl").unlink()
    calls.clear()
    assert sum(Store().state(t.key) == "done" for t in tasks) == 29 and len(calls) == 30
    calls.clear()
    # garbage lines (a kill, another program, not UTF-8) are skipped and cleaned away
    with open(results / "index.jsonl", "ab") as fh:
        fh.write(b'\xff\xfe\x00garbage\n{"key": 1}\n{"trunc')
    assert sum(Store().state(t.key) == "done" for t in tasks) == 29 and calls == []
    assert all(json.loads(line)["key"] for line in safe_io.read_lines(results / "index.jsonl"))


def test_status_of_10000_tasks_opens_no_record(results, count_verifications):
    from pipeline import api
    c = parse_campaign("scene: energy\nname: big\ngrid:\n  E: {start: 1.0e6, stop: 1.0e9, "
                       "num: 10000}\n")
    tasks = expand(c)
    store = Store()
    store.write_record(key=tasks[0].key, scene="energy", params=tasks[0].params,
                       result=_result(-1.0))
    template = store.record_path(tasks[0].key).read_bytes()
    from pipeline.store.provenance import kernel_hash
    # synthetic records: copies of one record, indexed as they would be when written
    for t in tasks[1:]:
        path = store.record_path(t.key)
        path.write_bytes(template)
        store.index.put(t.key, os.lstat(path), hashlib.sha256(template).hexdigest(),
                        state="done", kernel_hash=kernel_hash())
    calls = count_verifications
    assert api.status(c) == {"done": 10000, "failed": 0, "missing": 0, "corrupt": 0,
                             "unverified": 0, "running": 0, "total": 10000, "stale": 0}
    assert calls == []
    # files changed since they were indexed are verified: copies under other keys are corrupt
    later = time.time_ns() + 10**9
    for t in tasks[1:6]:
        os.utime(store.record_path(t.key), ns=(later, later))
    counts = api.status(c)
    assert counts["done"] == 9995 and counts["corrupt"] == 5 and len(calls) == 5


def _flip_in_place(path, value: float) -> None:
    """Overwrite the stored float ``value`` in ``path`` in place (same size, same inode) with
    another number, and put the file's timestamps back as they were."""
    import struct
    st = os.stat(path)
    data = path.read_bytes()
    at = data.find(struct.pack("<d", value))
    assert at > 0
    with open(path, "r+b") as fh:
        fh.seek(at)
        fh.write(struct.pack("<d", value * 2))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert os.stat(path).st_size == st.st_size and os.stat(path).st_ino == st.st_ino


def test_status_never_reports_done_for_a_record_a_campaign_would_recompute(filled):
    from pipeline import api
    store, c, tasks = filled
    assert api.status(c)["done"] == 2
    path = store.record_path(tasks[0].key)
    _flip_in_place(path, -1.0)
    assert os.stat(path).st_mtime_ns == Store().index._load()[tasks[0].key]["mtime_ns"]
    counts = api.status(c)
    assert counts["done"] == 1 and counts["corrupt"] == 1
    assert Store().load_record(tasks[0].key)[0] == "corrupt"   # what a campaign run sees
    # the bytes decide, not the metadata: an index entry naming this very stat (as on a file
    # system without ctime, or after bit rot) but other bytes is not believed either
    path2 = store.record_path(tasks[1].key)
    before = hashlib.sha256(path2.read_bytes()).hexdigest()
    _flip_in_place(path2, -2.0)
    Store().index.put(tasks[1].key, os.lstat(path2), before, state="done", kernel_hash="x")
    counts = api.status(c)
    assert counts["done"] == 0 and counts["corrupt"] == 2


# --- one symlink rule for every path under results/ (docs/campaigns.md) --------------------

def test_no_link_under_results_is_followed_and_a_directory_link_is_refused(results, tmp_path):
    from pipeline import api
    c = parse_campaign(TEXT)
    tasks = expand(c)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    # the results directory itself may be a link: it is the place the user chose
    real = tmp_path / "real-results"
    real.mkdir()
    results.symlink_to(real)
    Store().write_record(key=tasks[0].key, scene="energy", params=tasks[0].params,
                         result=_result(-1.0))
    assert (real / "tasks" / f"{tasks[0].key}.nc").is_file()
    # a link where a directory belongs: refused for writing, and nothing read through it
    for name in ("tasks", "claims", "locks"):
        moved = real / f"{name}.bak"
        if (real / name).exists():
            (real / name).rename(moved)
        (real / name).symlink_to(elsewhere)
        before = sorted(elsewhere.iterdir())
        with pytest.raises(StoreError, match=f"{name}: a symbolic link where the directory "
                                             "of .* belongs: nothing under the results "
                                             "directory is followed"):
            api.run_campaign(c, workers=1, progress=False)
        assert sorted(elsewhere.iterdir()) == before
        (real / name).unlink()
        if moved.exists():
            moved.rename(real / name)
    (real / "tasks").rename(real / "tasks.bak")
    (real / "tasks").symlink_to(real / "tasks.bak")
    assert api.status(c)["done"] == 0            # the record behind the link is not read
    (real / "tasks").unlink()
    (real / "tasks.bak").rename(real / "tasks")
    assert api.status(c)["done"] == 1
    # a link where a file belongs: not read through (a cube there is corrupt), and replaced
    victim = tmp_path / "victim.nc"
    Store().write_cube("other", Store().assemble(c, tasks))
    (real / "other.nc").rename(victim)
    (real / "cube.nc").symlink_to(victim)
    assert Store().check_cube("cube")[:1] == ("corrupt",)
    assert "symbolic link where a cube belongs" in Store().check_cube("cube")[2]
    Store().write_cube("cube", Store().assemble(c, tasks))
    assert not (real / "cube.nc").is_symlink() and Store().check_cube("cube")[0] == "verified"


# --- housekeeping and hostile layouts ----------------------------------------------------------

def _dead_pid() -> int:
    import subprocess
    import sys
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_stale_temporary_files_are_swept_and_live_ones_kept(results):
    store = Store()
    store.prepare()
    now = time.time()
    dead, live = _dead_pid(), os.getpid()

    def tmp(name, pid, age):
        path = store.tasks_dir / f".{name}.nc.{pid}.0badf00d.tmp"
        path.write_bytes(b"half a record")
        os.utime(path, (now - age, now - age))
        return path
    killed = tmp("a", dead, 120)                  # a kill -9 two minutes ago
    just_now = tmp("b", dead, 1)                  # maybe a writer on another host: wait
    running = tmp("c", live, 3600)                # a live writer here: never touched
    abandoned = tmp("d", live, 3 * 86400)         # days old: stale whoever wrote it
    victim = store.root / "victim"
    victim.write_text("keep")
    link = store.tasks_dir / f".e.nc.{dead}.0badf00d.tmp"
    link.symlink_to(victim)
    os.utime(link, (now - 600, now - 600), follow_symlinks=False)
    cube_tmp = store.root / f".fig.nc.{dead}.12345678.tmp"
    cube_tmp.write_bytes(b"")
    os.utime(cube_tmp, (now - 600, now - 600))
    store.prepare()
    assert not killed.exists() and not abandoned.exists() and not cube_tmp.exists()
    assert just_now.exists() and running.exists()
    assert link.is_symlink() and victim.read_text() == "keep"


def test_a_temporary_file_of_a_writer_killed_a_moment_ago_is_swept_at_once(results):
    # a writer killed with SIGKILL halfway through a record (as kill -9 or the OOM killer do):
    # its pid is not running on this machine, so the next run removes the file at once
    import signal
    import subprocess
    import sys
    store = Store()
    store.prepare()
    script = ("import sys, time\nfrom pipeline.store import safe_io\n"
              "with safe_io.atomic_path(sys.argv[1]) as tmp:\n"
              "    open(tmp, 'wb').write(b'half a record')\n    print(tmp, flush=True)\n"
              "    time.sleep(60)\n")
    writer = subprocess.Popen([sys.executable, "-c", script, str(store.tasks_dir / "k.nc")],
                              stdout=subprocess.PIPE, text=True)
    tmp = Path(writer.stdout.readline().strip())
    other = store.tasks_dir / f".j.nc.0badf00d-{writer.pid}.12345678.tmp"  # another machine
    other.write_bytes(b"")
    assert tmp.exists()
    store.prepare()
    assert tmp.exists()            # the writer still runs: never touched
    writer.send_signal(signal.SIGKILL)
    writer.wait()
    writer.stdout.close()
    assert time.time() - tmp.stat().st_mtime < 30
    store.prepare()
    assert not tmp.exists() and other.exists()


def test_a_directory_where_a_record_belongs(filled):
    from pipeline import api
    store, c, tasks = filled
    store.record_path(tasks[2].key).mkdir()
    counts = api.status(c)  # no crash: counted, and the run says what to do
    assert counts["corrupt"] == 1 and counts["done"] == 2
    with pytest.raises(StoreError, match="a directory where the record of a task belongs"):
        store.prepare([tasks[2].key])


def test_a_file_where_tasks_belongs(results, write_campaign):
    from pipeline import api
    results.mkdir()
    (results / "tasks").write_text("not a directory")
    c = parse_campaign(TEXT)
    assert api.status(c)["missing"] == 4
    with pytest.raises(StoreError, match="a file where the directory of task records belongs"):
        api.run_campaign(c, workers=1, progress=False)
    assert (results / "tasks").read_text() == "not a directory"


def test_run_log_that_is_not_utf8(results):
    from pipeline import api
    store = Store()
    store.append_run({"event": "start", "campaign": "cube", "run_id": "r1", "time": "t"})
    with open(store.run_log, "ab") as fh:
        fh.write(b"\xff\xfe\xfa not text\n\x00\x01\n")
    store.append_run({"event": "end", "campaign": "cube", "run_id": "r1"})
    assert [r["event"] for r in store.runs()] == ["start", "end"]
    assert api.last_run(parse_campaign(TEXT), results=results)["state"] == "finished"


def test_read_only_results_is_one_clear_error(results, monkeypatch):
    store = Store()
    results.mkdir()
    if os.geteuid() == 0:  # root writes anyway: make the store's writes fail as they would
        def refused(*a, **k):
            raise PermissionError(13, "Permission denied")
        monkeypatch.setattr("tempfile.mkstemp", refused)
        (results / "tasks").mkdir()
    else:
        results.chmod(0o555)
    try:
        with pytest.raises(StoreError, match="(cannot write|cannot create).*Permission denied"):
            store.prepare()
    finally:
        results.chmod(0o755)


# --- planted links ---------------------------------------------------------------------------

def test_no_write_follows_a_planted_link(results, tmp_path):
    c = parse_campaign(TEXT)
    tasks = expand(c)
    store = Store()
    store.prepare()
    victims = {}
    for name in ("record", "cube", "runs", "index"):
        victims[name] = tmp_path / f"victim-{name}"
        victims[name].write_text("keep me")
    store.record_path(tasks[0].key).symlink_to(victims["record"])
    store.cube_path("cube").symlink_to(victims["cube"])
    store.run_log.symlink_to(victims["runs"])
    (results / "index.jsonl").symlink_to(victims["index"])
    assert store.state(tasks[0].key) == "corrupt"  # a link is never taken for a record
    store.write_record(key=tasks[0].key, scene="energy", params=tasks[0].params,
                       result=_result(-1.0))
    store.write_cube("cube", store.assemble(c, tasks))
    assert store.runs() == []                     # a link is never read through either
    store.append_run({"event": "start"})          # replaced, as every file link is
    assert [e["event"] for e in store.runs()] == ["start"] and not store.run_log.is_symlink()
    assert all(v.read_text() == "keep me" for v in victims.values())
    assert not store.record_path(tasks[0].key).is_symlink()
    assert not store.cube_path("cube").is_symlink()
    assert store.state(tasks[0].key) == "done"
    assert not (results / "index.jsonl").is_symlink()


def test_code_revision_names_the_commit_of_the_checkout():
    """In a git checkout the provenance carries its commit (the module moved to pipeline/store/
    once and then looked for .git in pipeline/: every record said commit 'unknown')."""
    import subprocess
    from pathlib import Path

    from pipeline.store import provenance
    root = Path(provenance.__file__).resolve().parents[2]
    if not (root / ".git").exists():
        pytest.skip("not a git checkout")
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pytest.skip("git not usable here")
    rev = provenance.code_revision()
    assert rev["commit"] == head and rev["revision"] != f"electrostriction {rev['version']}"
