"""The force-field benchmark (pipeline/bench/): it loads without side effects, builds the systems
its tables claim, caches LAMMPS scans by version, and the README table comes from the JSON."""
import argparse
import json
import os
import runpy
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pipeline.bench import calibration, forcefield, lammps, readme, systems

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_forcefield.py"


def test_loading_the_benchmark_changes_nothing(monkeypatch):
    """No process settings at import (thread wait policy, glibc heap): only when it runs."""
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    calls = []
    import ctypes
    monkeypatch.setattr(ctypes, "CDLL", lambda *a, **k: calls.append(a))
    runpy.run_path(str(SCRIPT))
    assert "OMP_WAIT_POLICY" not in os.environ and not calls


def test_bench_options_parse_on_a_caller_parser():
    args = forcefield.add_arguments(argparse.ArgumentParser()).parse_args(
        ["--quick", "--threads", "1", "--no-lammps", "--lammps-cache", "/tmp/x.json"])
    assert args.quick and args.threads == [1] and args.no_lammps and args.lammps_cache == "/tmp/x.json"
    assert args.systems == ["bcc1024", "bcc8192"] and args.targets == [1e-4, 1e-6]
    one = forcefield.add_arguments(argparse.ArgumentParser()).parse_args(["--targets", "1e-4"])
    assert one.targets == [1e-4]


def test_bench_systems_have_the_issue_geometry():
    """BCC with a^2 c = 1 (volume 1/2 per site), each site moved by 0.05."""
    for ca in (1.0, 2.0):
        pos, mu, box = systems.bcc_system(3, c_over_a=ca, seed=1)
        assert pos.shape == (54, 3) and np.all(mu == 1.0)
        assert_allclose(np.prod(box), 54 / 2, rtol=1e-12)
        assert_allclose(box[2] / box[0], ca, rtol=1e-12)
        a = ca ** (-1.0 / 3.0)
        g = np.arange(3)
        s = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3).astype(float)
        sites = np.concatenate([s, s + 0.5]) * np.array([a, a, a * ca])
        d = pos - sites
        d -= box * np.rint(d / box)
        assert_allclose(np.linalg.norm(d, axis=1), 0.05, rtol=1e-9)
    assert [systems.SYSTEMS[s][0] for s in systems.MAIN_SYSTEMS] == [8, 16]  # N = 1024, 8192


def test_safety_systems_have_unit_density_and_the_displacement():
    rng = np.random.default_rng(0)
    for kind, cells, disp in (("bcc", 3, 0.05), ("fcc", 2, 0.2), ("sc", 4, 0.01)):
        for shape in (1.0, 2.5):
            pos, box = calibration.safety_system(kind, cells, shape, disp, rng)
            assert_allclose(np.prod(box), len(pos), rtol=1e-12)
            assert_allclose(box[2] / box[0], shape, rtol=1e-12)
            assert np.all((pos >= 0) & (pos < box))
    pos, box = calibration.safety_system("random", 0, 1.0, 0.0, rng)
    d = pos[:, None] - pos[None]
    d -= box * np.round(d / box)
    r = np.sqrt(np.sum(d * d, axis=-1)) + 9 * np.eye(len(pos))
    assert len(pos) == 250 and r.min() >= 0.5


def test_lammps_scan_is_cached_per_version_system_and_target(tmp_path, monkeypatch):
    """The second scan of the same system and target reads the cache; another LAMMPS version,
    target or system scans again; rescan replaces the entry."""
    runs = []

    def fake_run(self, pos, box, ref, target, ranks, extra, timeout=3600):
        runs.append((self.version, target, extra[0]))
        return {"tried": [{"cutoff": 3.0, "accuracy": 5 * target, "error": target / 2,
                           "ms_short": 1.0}], "passing": [{"cutoff": 3.0, "accuracy": 5 * target,
                                                           "error": target / 2, "ms_short": 1.0}]}
    monkeypatch.setattr(lammps.LammpsSide, "_run", fake_run)
    monkeypatch.setattr(lammps, "SHIPPED", tmp_path / "none.json")
    pos, mu, box = systems.bcc_system(2)
    cache = tmp_path / "scans.json"
    a = lammps.LammpsSide("20250722", cache=cache)
    assert a.scan("bcc16", pos, box, pos, 1e-4)[1] == "run now"
    assert a.scan("bcc16", pos, box, pos, 1e-4)[1] == "cache"
    assert lammps.LammpsSide("20250722", cache=cache).scan("bcc16", pos, box, pos, 1e-4)[1] == "cache"
    assert lammps.LammpsSide("20240207", cache=cache).scan("bcc16", pos, box, pos, 1e-4)[1] == "run now"
    assert a.scan("bcc16", pos, box, pos, 1e-6)[1] == "run now"
    assert a.scan("bcc16", pos + 0.01, box, pos, 1e-4)[1] == "run now"       # another system
    assert lammps.LammpsSide("20250722", cache=cache, rescan=True).scan(
        "bcc16", pos, box, pos, 1e-4)[1] == "run now"
    assert len(runs) == 5 and all(r[2] == "--scan" for r in runs)
    assert len(json.loads(cache.read_text())) == 4


def test_shipped_scans_serve_a_fresh_machine_and_are_checked_when_timed(tmp_path, monkeypatch):
    """A fresh cache falls back on the shipped scans; when none of the shipped candidates meets
    the target in the timing run (another LAMMPS build), the scan is run here after all and the
    pick is a setting whose error measured here meets the target."""
    pos, mu, box = systems.bcc_system(2)
    side = lammps.LammpsSide("20250722", cache=tmp_path / "user.json")
    key = side.key("bcc16", pos, box, 1e-4)
    shipped_bad = {"cutoff": 3.0, "accuracy": 5e-4, "error": 5e-5, "ms_short": 1.0}
    (tmp_path / "shipped.json").write_text(json.dumps(
        {key: {"tried": [shipped_bad], "passing": [shipped_bad]}}))
    monkeypatch.setattr(lammps, "SHIPPED", tmp_path / "shipped.json")
    good = {"cutoff": 3.5, "accuracy": 3e-4, "error": 6e-5, "ms_short": 2.0}
    scans = []

    def fake_run(self, pos, box, ref, target, ranks, extra, timeout=3600):
        if extra[0] == "--scan":
            scans.append(target)
            return {"tried": [shipped_bad, good], "passing": [good]}
        todo = json.loads(Path(extra[1]).read_text())
        # here the shipped setting misses the target: error 2e-4 > 1e-4
        return [{**t, "error": 2e-4 if t["cutoff"] == 3.0 else 6e-5, "ms": [1.0, 1.0, 1.0],
                 "ranks": ranks} for t in todo]
    monkeypatch.setattr(lammps.LammpsSide, "_run", fake_run)
    assert side.scan("bcc16", pos, box, pos, 1e-4)[1] == "shipped"
    ref = argparse.Namespace(forces=pos)
    scan, source, setting, run, _ = forcefield._lammps_pick(side, "bcc16", pos, box, ref, 1e-4, 1)
    assert (source, setting["cutoff"], run["error"], scans) == ("run now", 3.5, 6e-5, [1e-4])
    assert side.scan("bcc16", pos, box, pos, 1e-4)[1] == "cache"  # the scan run here is kept


def _run_json():
    rec = {"system": "bcc1024", "n": 1024, "engine": "pme", "target": 1e-4, "threads": 1,
           "median_ms": 2.5, "error": 6.1e-5, "ratio": 7.25, "cpu_ratio": 7.5,
           "lammps": {"median_ms": 18.0, "error": 8.4e-5},
           "stages_ms": {"total": 2.5, "real-space pairs": 1.2, "spreading": 0.3, "FFTs": 0.5,
                         "influence": 0.1, "gathering": 0.3, "cell sort": 0.05, "other": 0.05}}
    rec["settings"] = {"cpu_ms": 2.6}
    two = {**rec, "threads": 2, "median_ms": 1.5, "ratio": 6.5, "stages_ms": None, "cpu_ratio": None,
           "thread_cpu": {"cpu_ms": [1.3, 1.2], "runqueue_wait_ms": 0.4, "way": "concurrent"}}
    meta = {"date": "2026-12-30T10:00:00+00:00", "machine": {"node": "vm", "processor": "x86_64",
            "cpus": 2}, "revision": {"revision": "abc1234"}, "lammps": "20250722",
            "load_end": [1.0, 1.1, 1.2], "seconds": 300}
    return {"meta": meta, "records": [rec, two, {"system": "scaling-bcc16", "engine": "pme"}]}


def test_readme_table_is_the_json_of_one_run():
    text = readme.table(_run_json())
    assert "2026-12-30T10:00:00+00:00" in text and "abc1234" in text and "20250722" in text
    rows = [ln for ln in text.splitlines() if ln.startswith("| bcc1024 (N = 1024)")]
    assert rows == ["| bcc1024 (N = 1024) | 1e-04 | 1 | 2.50 | 6.10e-05 | 18.00 | 8.40e-05 | 7.25 | 7.50 |",
                    "| bcc1024 (N = 1024) | 1e-04 | 2 | 1.50 | 6.10e-05 | 18.00 | 8.40e-05 | 6.50 | n/a |"]
    assert "| bcc1024 | 1e-04 | 2.50 | 1.20 | 0.30 | 0.50 | 0.10 | 0.30 | 0.05 | 0.05 |" in text
    # per-thread CPU of the 2-thread row; 2.6 ms on 1 thread over the busiest thread's 1.3 ms
    assert "| bcc1024 | 1e-04 | 2 | concurrent | 1.30, 1.20 | 0.40 | 2.00 |" in text
    with pytest.raises(ValueError, match="no main-table records"):
        readme.table({"meta": {}, "records": []})


def test_run_meta_names_date_machine_revision_and_versions():
    args = forcefield.add_arguments(argparse.ArgumentParser()).parse_args(["--threads", "1"])
    meta = forcefield._meta(args, "20250722", 0.0)
    assert meta["date"].endswith("+00:00") and meta["machine"]["cpus"] >= 1
    assert {"revision", "commit"} <= set(meta["revision"]) and "numpy" in meta["versions"]
    assert meta["lammps"] == "20250722" and meta["threads"] == [1]


@pytest.mark.skipif(not os.path.exists("/proc/self/task"), reason="per-thread CPU needs Linux /proc")
def test_thread_cpu_sees_each_thread_and_agrees_with_the_thread_clock():
    """timing's schedstat snapshots against time.thread_time read inside each of two threads
    doing the same busy loop: each thread's CPU within 20 % (+ 2 ms) of its own clock, and
    thread_cpu lists at least the two. The threads are found by their ids: other threads of the
    process (a pool an earlier test left, OpenMP workers still spinning) may be busier."""
    import threading
    import time as _time
    from concurrent.futures import ThreadPoolExecutor

    from pipeline.bench import timing
    own = {}

    def busy():
        t0 = _time.thread_time()
        x = 0.0
        for i in range(300_000):
            x += i * 0.5
        tid = str(threading.get_native_id())
        own[tid] = own.get(tid, 0.0) + _time.thread_time() - t0

    with ThreadPoolExecutor(max_workers=1) as pool:  # a thread that lives across the snapshots
        pool.submit(lambda: None).result()

        def two_threads():
            fut = pool.submit(busy)
            busy()
            fut.result()
        s0 = timing._schedstat()
        for _ in range(3):
            two_threads()
        s1 = timing._schedstat()
        before = dict(own)
        cpu, wait = timing.thread_cpu(two_threads, repeats=1)
    assert len(before) == 2 and len(cpu) >= 2 and wait >= 0.0
    for tid, seconds in before.items():
        sched_ms = (s1[tid][0] - s0[tid][0]) / 3 / 1e6
        mine_ms = 1e3 * seconds / 3
        assert abs(sched_ms - mine_ms) < 0.2 * mine_ms + 2.0, (tid, sched_ms, mine_ms)


def test_timeit_settles_for_its_seconds_before_timing():
    import time
    from pipeline.bench.timing import timeit

    calls = []
    t0 = time.perf_counter()
    wall, _ = timeit(lambda: calls.append(time.perf_counter()), repeats=3, warmup=2, settle=0.2)
    assert len(wall) == 3
    # the untimed calls go on until settle seconds from the start; the timed ones come after
    assert calls[-3] - t0 >= 0.2
    assert len(calls) > 5
    calls.clear()
    timeit(lambda: calls.append(1), repeats=3, warmup=2)
    assert len(calls) == 5  # no settle: the warm-up calls only


def test_shipped_scans_are_the_bench_systems_at_the_bench_targets():
    """Each shipped scan is keyed by a main-table system's name and size and a target of the
    table, and every setting it lists as passing had a measured error within that target. (The
    key's positions hash is not compared: positions made on another machine may differ in the
    last bits, and a bench there then scans instead.)"""
    shipped = json.loads(lammps.SHIPPED.read_text())
    want = {(name, 2 * systems.SYSTEMS[name][0] ** 3, t)
            for name in systems.MAIN_SYSTEMS for t in systems.TARGETS}
    got = set()
    for key, scan in shipped.items():
        parts = key.split(" | ")
        target = float(parts[3].split("=")[1])
        got.add((parts[1], int(parts[2].split("=")[1]), target))
        assert scan["passing"] and all(s["error"] <= target for s in scan["passing"]), key
        assert len(scan["tried"]) == len(lammps.CUTOFFS) * len(lammps.ACCURACY_FACTORS)
    assert got == want
