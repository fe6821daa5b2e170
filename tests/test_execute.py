"""Execution on dask: worker-count independence, failures, resume after SIGKILL and Ctrl-C,
an existing cluster, a client the user has, clean refusals (wrong address, unguarded script,
mixed kernels), and the local cluster's TLS.

Real (small) energy tasks throughout: no fake physics. Timings are not asserted except as
generous upper bounds on how long a refusal or an interrupt may take.
"""
from __future__ import annotations

import contextlib
import logging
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
from pipeline.campaign.expand import expand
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
# ~1 s per task: the convergence scene's tight plain-Ewald reference (the energy scene's SPME
# finishes a whole campaign before a signal can arrive)
SLOW = """\
scene: convergence
name: slow
grid:
  E: [1.0e8, 1.25e8, 1.5e8, 1.75e8, 2.0e8, 2.25e8, 2.5e8, 2.75e8, 3.0e8, 3.25e8]
params:
  lattice: bcc
  N: 1024
  accuracy: 1.0e-5
  boundary: vacuum-box
"""


def _science(cube: xr.Dataset) -> xr.Dataset:
    """The cube without run times, workers, timestamps and provenance attrs."""
    out = cube.drop_vars(["wall_time", "cpu_time", "worker", "time_per_eval"], errors="ignore")
    out.attrs = {}
    return out


def _subprocess_env(results):
    env = dict(os.environ, ELECTROSTRICTION_RESULTS=str(results), NUMBA_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return env


def _wait_for_records(proc, store, n, timeout=180):
    """Wait until the running campaign ``proc`` has stored ``n`` records (and still runs)."""
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        if len(list(store.tasks_dir.glob("*.nc"))) >= n:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be interrupted"


def test_one_and_two_workers_give_identical_cubes(write_campaign, tmp_path):
    path = write_campaign(SMALL, name="small")
    one = api.run_campaign(path, workers=1, results=tmp_path / "r1", progress=False)
    two = api.run_campaign(path, workers=2, results=tmp_path / "r2", progress=False)
    assert one.sizes == {"lattice": 4, "E": 1, "seed": 2}
    assert (one["status"] == "converged").all()
    xr.testing.assert_identical(_science(one), _science(two))
    # the seed matters for the displaced structures (delta = 0.5), the cube keeps them apart
    assert not np.array_equal(one["U_el"].sel(seed=0).values, one["U_el"].sel(seed=1).values)
    # who computed each task and at what cost: a worker process, never this one
    assert (one["cpu_time"] > 0).all() and one["cpu_time"].attrs["units"] == "s"
    hosts_pids = [w.rsplit(":", 1) for w in one["worker"].values.ravel()]
    assert {h for h, _ in hosts_pids} == {socket.gethostname()}
    assert os.getpid() not in {int(p) for _, p in hosts_pids}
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
    assert api.status(path) == {"done": 1, "failed": 1, "missing": 0, "corrupt": 0,
                                 "unverified": 0, "total": 2, "stale": 0,
                                 "running": 0}
    log = Store().runs()
    assert log[-1]["n_failed"] == 1 and log[-1]["event"] == "end"


def test_sigkill_mid_run_then_resume(write_campaign, results, tmp_path, caplog):
    path = write_campaign(SLOW, name="slow")
    tasks = expand(load_campaign(path))
    store = Store(results)
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "campaign", str(path),
                             "--workers", "1", "--quiet"], env=_subprocess_env(results),
                            cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for_records(proc, store, 2)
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
    import netCDF4
    tampered = sorted(done)[0]
    with netCDF4.Dataset(store.record_path(tampered), "r+") as nc:
        nc["U_el"][...] = nc["U_el"][...] * 1000   # a value changed in place
    done.discard(tampered)

    with caplog.at_level(logging.WARNING, logger="pipeline"):
        cube = api.run_campaign(path, workers=2, progress=False)
    # the run says so, and the run log counts them
    assert any("corrupt record(s) are recomputed" in r.getMessage() for r in caplog.records)
    assert store.runs()[-2]["n_corrupt_before"] >= 3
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


def _start_cluster(env, port):
    """A scheduler and one single-threaded worker of this interpreter on loopback."""
    address = f"tcp://127.0.0.1:{port}"
    sched = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
         "--port", str(port), "--no-dashboard"], env=env, cwd=ROOT, start_new_session=True,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "1",
         "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"], env=env, cwd=ROOT,
        start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return address, [sched, worker]


def _stop(procs):
    for p in reversed(procs):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait()


def test_campaign_on_an_existing_cluster(write_campaign, results, tmp_path):
    # the scheduler and worker of this interpreter, however it was started (no PATH needed)
    address, procs = _start_cluster(_subprocess_env(results), _free_port())
    try:
        from distributed import Client
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(1, timeout=60)
        path = write_campaign(SMALL, name="small")
        cube = api.run_campaign(path, scheduler=address, progress=False)
        assert (cube["status"] == "converged").all()
        assert Store().runs()[-1]["scheduler"] == address
        worker_pids = {int(w.rsplit(":", 1)[1]) for w in cube["worker"].values.ravel()}
        assert len(worker_pids) == 1 and os.getpid() not in worker_pids
        # the same numbers as the scene run right here, in this process
        for t in expand(load_campaign(path))[:2]:
            here = run_task(t.scene, t.params, t.key)["outputs"]["U_el"]
            assert float(cube["U_el"].values[t.index]) == here
    finally:
        _stop(procs)


def test_a_lost_scheduler_stops_the_run_with_one_error(write_campaign, results):
    import threading
    from distributed import Client
    from pipeline.errors import ExecutionError
    env = _subprocess_env(results)
    address, procs = _start_cluster(env, _free_port())
    try:
        with Client(address, timeout="60s") as c:
            c.wait_for_workers(1, timeout=60)
        path = write_campaign(SLOW, name="slow")
        store = Store(results)

        def kill_scheduler_after_first_record():
            deadline = time.time() + 180
            while time.time() < deadline and not list(store.tasks_dir.glob("*.nc")):
                time.sleep(0.05)
            os.killpg(procs[0].pid, signal.SIGKILL)
        threading.Thread(target=kill_scheduler_after_first_record, daemon=True).start()
        with pytest.raises(ExecutionError, match="lost the connection to the dask scheduler"):
            api.run_campaign(path, scheduler=address, progress=False)
        assert 1 <= sum(store.state(t.key) == "done"
                        for t in expand(load_campaign(path))) < 6
        assert api.last_run(path)["state"] == "error"
    finally:
        _stop(procs)


# ~1-3 s per task (N = 3456): time to interrupt even on a loaded machine
SLOWER = SLOW.replace("N: 1024", "N: 3456")


@pytest.mark.parametrize("target", ["group", "parent"])
def test_one_ctrl_c_stops_keeps_every_record_and_resumes(write_campaign, results, target):
    # "group": what a terminal does (the parent and its local workers get SIGINT); "parent":
    # the signal to the runner alone
    path = write_campaign(SLOWER, name="slow")
    tasks = expand(load_campaign(path))
    store = Store(results)
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "campaign", str(path),
                             "--workers", "2"], env=_subprocess_env(results), cwd=ROOT,
                            start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_records(proc, store, 2)
        t0 = time.monotonic()
        (os.killpg if target == "group" else os.kill)(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    done = {t.key for t in tasks if store.state(t.key) == "done"}
    assert 2 <= len(done) < len(tasks)
    # one line: how much is kept, what to do
    assert err.strip().splitlines()[-1] == (f"slow: interrupted: {len(done)} of {len(tasks)} "
                                            "tasks stored; rerun to resume")
    assert took < 30, f"took {took:.1f} s to stop"  # aim 5 s (README); bound for a loaded box
    assert not list(store.tasks_dir.glob(".*.tmp"))
    assert api.last_run(path)["state"] == "interrupted"
    if target == "group":
        cube = api.run_campaign(path, workers=2, progress=False)
        assert set(store.runs()[-1]["computed"]) == {t.key for t in tasks} - done
        assert (cube["status"] == "converged").all()


def test_wrong_scheduler_address_is_one_quick_message(write_campaign, results):
    from pipeline.errors import ExecutionError
    path = write_campaign(SMALL, name="small")
    port = _free_port()  # nothing listens there
    t0 = time.monotonic()
    with pytest.raises(ExecutionError, match=f"cannot reach the dask scheduler at "
                                             f"tcp://127.0.0.1:{port}: .*dask scheduler"):
        api.run_campaign(path, scheduler=f"tcp://127.0.0.1:{port}", progress=False)
    assert time.monotonic() - t0 < 10
    with pytest.raises(ExecutionError, match="not-an-address"):
        api.run_campaign(path, scheduler="tcp://not-an-address.invalid:8786", progress=False)
    assert not list(Store().tasks_dir.glob("*.nc"))  # refused before anything was computed
    assert Store().runs()[-1]["event"] == "error" and api.last_run(path)["state"] == "error"


SCRIPT = """from pipeline import api
campaign = {"name": "scripted", "scene": "energy", "grid": {"E": [1.0e8, 2.0e8]},
            "params": {"lattice": "sc", "N": 27}}
GUARD
    cube = api.run_campaign(campaign, workers=1, progress=False)
    print("statuses", sorted(set(cube["status"].values.ravel().tolist())))
"""


@pytest.mark.parametrize("guarded", [True, False])
def test_a_script_with_and_without_the_main_guard(tmp_path, guarded):
    script = tmp_path / "work" / "sweep.py"
    script.parent.mkdir()
    script.write_text(SCRIPT.replace("GUARD", 'if __name__ == "__main__":' if guarded
                                     else "if True:"))
    env = {k: v for k, v in os.environ.items() if k != "ELECTROSTRICTION_RESULTS"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    env["NUMBA_NUM_THREADS"] = "1"
    before = set((ROOT / "results").glob("*")) if (ROOT / "results").exists() else set()
    run = subprocess.run([sys.executable, str(script)], cwd=script.parent, env=env,
                         capture_output=True, text=True, timeout=300)
    if guarded:
        assert run.returncode == 0, run.stderr
        assert "statuses ['converged']" in run.stdout
        # a dict campaign, results in ./results of the directory the user works in
        assert (script.parent / "results" / "scripted.nc").exists()
    else:
        assert run.returncode == 1
        assert f'{script}:5: the campaign is started at the top level' in run.stderr
        assert 'if __name__ == "__main__":' in run.stderr
        assert "Nanny" not in run.stderr and run.stderr.count("Traceback") == 1
        assert len(run.stderr.splitlines()) < 15
        assert not (script.parent / "results" / "scripted.nc").exists()
    after = set((ROOT / "results").glob("*")) if (ROOT / "results").exists() else set()
    assert after == before  # never the package's checkout


def test_campaign_on_a_client_the_user_has(tmp_path):
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        text = ("scene: energy\nname: mine\ngrid:\n  E: [1.0e8, 2.0e8]\nparams:\n"
                "  lattice: sc\n  N: 27\n")
        cube = api.run_campaign(text, client=client, results=tmp_path / "r", progress=False)
        assert (cube["status"] == "converged").all()
        assert client.status == "running"  # used, not closed
        assert client.submit(lambda x: x + 1, 1).result() == 2
    assert (tmp_path / "r" / "mine.nc").exists()


def test_writes_never_take_the_distributed_lock(results, monkeypatch):
    # a default Client in this process made every netCDF write take a cluster-wide lock
    import distributed
    from distributed import Client, LocalCluster
    taken = []
    real = distributed.Lock.acquire

    def counting(self, *a, **k):
        taken.append(self.name)
        return real(self, *a, **k)
    monkeypatch.setattr(distributed.Lock, "acquire", counting)
    (t,) = expand(load_campaign_text("scene: energy\nname: lock\n"))
    with LocalCluster(n_workers=1, processes=False, dashboard_address=None) as cluster, \
            Client(cluster):
        xr.Dataset({"a": ((), 1.0)}).to_netcdf(results.parent / "plain.nc")
        assert taken  # the spy sees xarray's lock under a default client
        taken.clear()
        Store().write_record(key=t.key, scene="energy", params=t.params,
                             result={"outputs": {"U_el": 1.0}, "status": "converged"})
        assert taken == []


def test_local_cluster_refuses_clients_without_its_credentials():
    import asyncio
    import ssl
    from distributed.comm import CommClosedError, connect
    from distributed.security import Security
    from pipeline.execute import start_local_cluster

    async def knock(address, ctx):
        comm = await connect(address, timeout="5s", ssl_context=ctx)
        try:  # the scheduler hangs up on a client whose certificate its CA did not sign
            await asyncio.wait_for(comm.read(), 10)
        finally:
            await comm.close()

    def careless(security=None):  # trusts any server; presents a certificate if it has one
        ctx = (security.get_connection_args("client")["ssl_context"] if security
               else ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT))
        ctx.check_hostname, ctx.verify_mode = False, ssl.CERT_NONE
        return ctx
    cluster, client = start_local_cluster(1)
    try:
        address = cluster.scheduler_address
        assert address.startswith("tls://127.0.0.1:")
        assert client.submit(lambda x: 2 * x, 21).result() == 42  # the runner's own client
        for ctx in (careless(), careless(Security.temporary())):
            with pytest.raises(CommClosedError):
                asyncio.run(knock(address, ctx))
        with pytest.raises((CommClosedError, OSError)):  # plain TCP: no TLS, no entry
            asyncio.run(knock(address.replace("tls://", "tcp://"), None))
    finally:
        client.close()
        cluster.close()


def _worker_settings():
    import dask
    import os
    return dask.config.get("distributed.worker.profile.enabled"), os.environ["NUMBA_NUM_THREADS"]


def test_local_workers_get_their_settings():
    # one Numba thread each, and no sampling profiler taking CPU from the tasks
    from pipeline.execute import start_local_cluster
    cluster, client = start_local_cluster(2)
    try:
        assert set(client.run(_worker_settings).values()) == {(False, "1")}
    finally:
        client.close()
        cluster.close()


def test_workers_with_other_kernel_code_are_refused(write_campaign, results, monkeypatch):
    from pipeline.errors import ExecutionError
    # this process now "runs" other kernel code than the workers it spawns
    monkeypatch.setattr("pipeline.store.provenance.kernel_hash", lambda: "0000000000000000")
    path = write_campaign(SMALL, name="small")
    with pytest.raises(ExecutionError, match="run other kernel code than this process"):
        api.run_campaign(path, workers=1, progress=False)
    assert not list(Store().tasks_dir.glob("*.nc"))  # refused before any task ran
    assert api.last_run(path)["state"] == "error"


def test_a_task_that_runs_out_of_memory_leaves_one_complete_failed_record(results, monkeypatch):
    from pipeline.scenes.registry import SCENES, Scene

    def greedy(params):
        raise MemoryError("Unable to allocate 7.3 EiB")
    monkeypatch.setitem(SCENES, "energy", Scene("energy", greedy, outputs=("U_el",)))
    (t,) = expand(load_campaign_text("scene: energy\nname: oom\n"))
    result = run_task(t.scene, t.params, t.key)
    assert result["status"] == "failed" and "MemoryError" in result["message"]
    assert "more memory than this worker has" in result["message"]
    store = Store()
    store.write_record(key=t.key, scene=t.scene, params=t.params, result=result)
    assert store.load_record(t.key)[0] == "failed"  # complete: verifies
    assert [p.name for p in store.tasks_dir.iterdir()] == [f"{t.key}.nc"]


def test_configure_logging_levels(capsys):
    import logging as lg
    from pipeline.execute import configure_logging
    logger = lg.getLogger("pipeline")
    saved = (logger.level, logger.propagate, list(logger.handlers))
    try:
        configure_logging("WARNING")
        lg.getLogger("pipeline.execute").info("hidden")
        lg.getLogger("pipeline.api").warning("shown")
        configure_logging("debug")
        lg.getLogger("pipeline.store").debug("detail")
        err = capsys.readouterr().err
        assert "hidden" not in err and "shown\n" in err
        assert "DEBUG pipeline.store: detail" in err
        assert sum(getattr(h, "_pipeline_handler", False) for h in logger.handlers) == 1
        with pytest.raises(ValueError, match="unknown log level 'loud'"):
            configure_logging("loud")
    finally:
        logger.setLevel(saved[0])
        logger.propagate = saved[1]
        logger.handlers[:] = saved[2]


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
