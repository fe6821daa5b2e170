"""Execution on dask: worker-count independence, failures, resume after SIGKILL, existing cluster.

Real (small) energy tasks throughout: no fake physics. Timings are not asserted.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline import api
from pipeline.campaign import load_campaign
from pipeline.execute import run_task
from pipeline.expand import expand
from pipeline.store import Store

ROOT = Path(__file__).resolve().parent.parent

SMALL = """\
scene: energy
name: small
grid:
  lattice: [sc, bcc, fcc, random]
  E: [2.5e8]
params:
  N: 32
  delta: 0.5
  boundary: tinfoil
seeds: 2
"""

# ~0.3-0.6 s per task (N = 1024-2000, tight accuracy): slow enough to kill a run mid-way
SLOW = """\
scene: energy
name: slow
grid:
  E: [1.0e8, 1.25e8, 1.5e8, 1.75e8, 2.0e8, 2.25e8]
params:
  lattice: bcc
  N: 1024
  accuracy: 1.0e-7
"""


def _science(cube: xr.Dataset) -> xr.Dataset:
    """The cube without run times, timestamps and provenance attrs."""
    out = cube.drop_vars(["wall_time"], errors="ignore")
    out.attrs = {}
    return out


def _subprocess_env(results):
    env = dict(os.environ, ELECTROSTRICTION_RESULTS=str(results))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return env


def test_one_and_two_workers_give_identical_cubes(write_campaign, tmp_path):
    path = write_campaign(SMALL, name="small")
    one = api.run_campaign(path, workers=1, results=tmp_path / "r1", progress=False)
    two = api.run_campaign(path, workers=2, results=tmp_path / "r2", progress=False)
    assert one.sizes == {"lattice": 4, "E": 1, "seed": 2}
    assert (one["status"] == "converged").all()
    xr.testing.assert_identical(_science(one), _science(two))
    # the seed matters for the displaced structures (delta = 0.5), the cube keeps them apart
    assert not np.array_equal(one["U_el"].sel(seed=0).values, one["U_el"].sel(seed=1).values)
    # a rerun computes nothing (no cluster is even started) and gives the same cube
    again = api.run_campaign(path, workers=2, results=tmp_path / "r1", progress=False)
    assert Store(tmp_path / "r1").runs()[-1]["n_computed"] == 0
    xr.testing.assert_identical(_science(one), _science(again))
    # --force recomputes every task, to the same values
    forced = api.run_campaign(path, workers=2, results=tmp_path / "r1", progress=False,
                              force=True)
    assert Store(tmp_path / "r1").runs()[-1]["n_computed"] == 8
    xr.testing.assert_identical(_science(one), _science(forced))


def test_failed_task_is_recorded_and_the_rest_go_on(write_campaign, results):
    # the convergence scene needs dipoles: its E = 0 task raises, the other completes
    path = write_campaign("scene: convergence\nname: conv\ngrid:\n  E: [0, 2.5e8]\n"
                          "  accuracy: [1.0e-3]\nparams:\n  lattice: random\n  N: 32\n",
                          name="conv")
    cube = api.run_campaign(path, workers=1, progress=False)
    assert cube["status"].values.ravel().tolist() == ["failed", "converged"]
    assert "needs E > 0" in cube["message"].values.ravel()[0]
    assert np.isnan(cube["force_rms_error"].values[0, 0])
    assert cube["force_rms_error"].values[1, 0] > 0
    assert api.status(path) == {"done": 1, "failed": 1, "missing": 0, "corrupt": 0, "total": 2,
                                 "stale": 0}
    log = Store().runs()
    assert log[-1]["n_failed"] == 1 and log[-1]["event"] == "end"


def test_sigkill_mid_run_then_resume(write_campaign, results, tmp_path):
    path = write_campaign(SLOW, name="slow")
    tasks = expand(load_campaign(path))
    store = Store(results)
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "campaign", str(path),
                             "--workers", "1", "--quiet"], env=_subprocess_env(results),
                            cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None:
            if len(list(store.tasks_dir.glob("*.nc"))) >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run finished before it could be interrupted"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the run, its nanny and worker: no clean-up code
        proc.wait()
    done = {t.key for t in tasks if store.state(t.key) == "done"}
    assert 2 <= len(done) < len(tasks)
    assert not any(r.get("event") == "end" for r in store.runs())  # the run never finished
    assert api.last_run(path)["state"] == "unfinished"

    # damage: a garbage file, a truncated record, and a valid record under the wrong key
    missing = [t.key for t in tasks if t.key not in done]
    good = store.record_path(sorted(done)[0]).read_bytes()
    store.record_path(missing[0]).write_bytes(b"\x89HDF garbage")
    victim = sorted(done)[1]
    store.record_path(victim).write_bytes(good[: len(good) // 3])
    if len(missing) > 1:
        store.record_path(missing[1]).write_bytes(good)
    done.discard(victim)

    cube = api.run_campaign(path, workers=2, progress=False)
    end = store.runs()[-1]
    assert end["event"] == "end" and api.last_run(path)["state"] == "finished"
    assert set(end["computed"]) == {t.key for t in tasks} - done  # exactly the missing ones
    assert (cube["status"] == "converged").all()

    # the same cube as an uninterrupted run
    fresh = api.run_campaign(path, workers=2, progress=False, results=tmp_path / "fresh")
    xr.testing.assert_identical(_science(cube), _science(fresh))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_campaign_on_an_existing_cluster(write_campaign, results, tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = _subprocess_env(results)
    env["NUMBA_NUM_THREADS"] = "1"
    procs = []
    try:
        procs.append(subprocess.Popen(
            ["dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--no-dashboard"], env=env, cwd=ROOT, start_new_session=True,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        procs.append(subprocess.Popen(
            ["dask", "worker", address, "--nworkers", "1", "--nthreads", "1",
             "--host", "127.0.0.1", "--no-dashboard"], env=env, cwd=ROOT,
            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(1, timeout=60)
        path = write_campaign(SMALL, name="small")
        cube = api.run_campaign(path, scheduler=address, progress=False)
        assert (cube["status"] == "converged").all()
        assert Store().runs()[-1]["scheduler"] == address
        # the same numbers as the scene run right here, in this process
        for t in expand(load_campaign(path))[:2]:
            here = run_task(t.scene, t.params, t.key)["outputs"]["U_el"]
            assert float(cube["U_el"].values[t.index]) == here
    finally:
        for p in reversed(procs):
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def test_theory_scene_gives_the_papers_maxwell_coefficient():
    # paper eqn 47: Sigma_M = 4.42e-17 (m/V)^2 E^2 for the paper's parameters (printed to 3
    # digits; eps~ = 2.06 and Y~ = 0.103 MPa rounded), a contraction
    (t,) = expand(load_campaign_text("scene: theory\nname: th\nparams:\n  E: 1.0e8\n"))
    out = run_task(t.scene, t.params, t.key)
    assert out["status"] == "converged", out["message"]
    np.testing.assert_allclose(-out["outputs"]["strain_maxwell"] / 1e8**2, 4.42e-17, rtol=0.01)
    np.testing.assert_allclose(out["outputs"]["Y_eff"], 0.103e6, rtol=0.01)


def test_strain_scene_at_zero_field_is_zero_and_converged():
    (t,) = expand(load_campaign_text("scene: strain\nname: z\nparams:\n  E: 0\n  lattice: sc\n"
                                     "  n_cells: 3\n  keep_positions: true\n"))
    out = run_task(t.scene, t.params, t.key)
    assert out["status"] == "converged", out["message"]
    assert out["outputs"]["strain"] == 0.0 and out["outputs"]["U_el"] == 0.0
    # zero field: the final configuration is the start, untouched
    np.testing.assert_array_equal(out["outputs"]["positions_final"],
                                  out["outputs"]["positions_start"])
    assert out["outputs"]["positions_final"].shape == (27, 3)


def test_strain_scene_leaves_positions_out_unless_asked():
    (t,) = expand(load_campaign_text("scene: strain\nname: z\nparams:\n  E: 0\n  lattice: sc\n"
                                     "  n_cells: 3\n"))
    out = run_task(t.scene, t.params, t.key)
    assert not {"positions_start", "positions_final", "box_start", "box_final"} & set(out["outputs"])


def load_campaign_text(text):
    from pipeline.campaign import parse_campaign
    return parse_campaign(text)
