"""The pipeline's operations as Python functions (for notebooks and scripts); the CLI calls these.

    from pipeline import api
    cube = api.run_campaign("quickstart.yaml", workers=2)   # -> xarray.Dataset
    cube = api.run_campaign({"name": "t", "scene": "energy", "grid": {"E": [1e8, 2e8]}})
    cube = api.run_campaign("fig10", client=my_dask_client) # a Client you already have
    cube = api.load("quickstart")                            # the stored cube, verified
    both = api.open_cubes(["fig10", "my-fig10-extension"])  # cubes of one scene combined
    api.status("quickstart.yaml")                            # {'done': .., 'missing': .., ...}
    api.figure("fig10")

A campaign is a file path (bare names resolve in ``campaigns/``), YAML text, a dict of the same
keys, or a :class:`pipeline.campaign.validation.Campaign`. Results go to ``results=`` if given, else
``$ELECTROSTRICTION_RESULTS``, else ``results/`` in the current directory.

In a script (not a notebook) call these under ``if __name__ == "__main__":``: the local dask
workers are spawned processes that import the main script again (refused with one message
otherwise). Messages go through the ``logging`` module (logger ``pipeline``):
``pipeline.execute.configure_logging("INFO")`` shows them; the progress bar is tqdm's.

The runner is ``expand -> drop done -> dask map -> write atomically -> assemble``
(STYLE.md point 10): a task is done when its record exists, verifies (key and checksum) and is
not failed. Failed, corrupt and unverified records are recomputed by the next run (corrupt
ones are reported); ``force=True`` recomputes all. Records computed by other kernel code are
reused but counted as ``stale`` (status, cube attrs). Runs sharing a store (at once, on one
machine or on hosts of a shared file system) claim each task before computing it and leave a
task claimed by a live run to that run, waiting for its record (pipeline.store.claims); every
reader verifies the cube's checksum and rebuilds a failing cube from its verified records
(pipeline.store.rebuild).
"""
from __future__ import annotations

import logging
import os
import time
from collections.abc import Mapping

import xarray as xr

from pipeline.campaign import Campaign, Task, expand, load_campaign, parse_campaign, validate
from pipeline.errors import CampaignInterrupted, ExecutionError, StoreError, TaskFailed
from pipeline.scenes import SCENES
from pipeline.store import Store
from pipeline.store.claims import CLAIM_TIMEOUT, LOCK_TIMEOUT
from pipeline.store.rebuild import assemble_and_write
from pipeline.store.sharing import claim_tasks, note_in_progress, wait_for_others
from pipeline.store.runlog import RunLog
from pipeline.readers import (figure, figure_all, load, open_cubes,  # noqa: F401 - the API
                              verify_cubes)

log = logging.getLogger(__name__)



def as_campaign(campaign) -> Campaign:
    """The validated campaign of ``campaign``.

    Parameters
    ----------
    campaign : Campaign, dict, str or path
        A Campaign; a dict of campaign keys; YAML text (a string with a line break); or a
        campaign file path (bare names resolve in ``campaigns/``).

    Returns
    -------
    Campaign

    Raises
    ------
    CampaignError
        The campaign is invalid (the message names the file, the key and the reason).
    """
    if isinstance(campaign, Campaign):
        return campaign
    if isinstance(campaign, Mapping):
        return validate(dict(campaign), source="<dict>")
    if isinstance(campaign, str) and "\n" in campaign:
        return parse_campaign(campaign, source="<string>")
    return load_campaign(campaign)


def plan(campaign: Campaign, store: Store, *, force: bool = False, verify: bool = False):
    """The tasks of a campaign and which of them a run computes.

    Parameters
    ----------
    campaign : Campaign
        A validated campaign (:func:`as_campaign`).
    store : Store
        The results store the run reads and writes.
    force : bool
        Compute every task again, stored or not.
    verify : bool
        Open and verify every record (its checksum) and return what was read, for the cube;
        otherwise states come from the record index (one stat per task) and no record is
        returned.

    Returns
    -------
    tasks : list of Task
        Every grid point, in grid order (replicas of one task included).
    todo : list of Task
        The unique tasks to compute.
    states : dict
        Task key -> record state (``pipeline.store.RECORD_STATES``).
    records : dict
        Task key -> (state, dataset, reason) when ``verify``; empty otherwise.
    """
    tasks = expand(campaign)
    unique: dict[str, Task] = {}
    for t in tasks:
        unique.setdefault(t.key, t)
    records = {k: store.load_record(k) for k in unique} if verify else {}
    states = ({k: r[0] for k, r in records.items()} if verify
              else {k: store.state(k) for k in unique})
    todo = [t for k, t in unique.items() if force or states[k] != "done"]
    return tasks, todo, states, records


def _warn_bad_records(campaign: Campaign, states: dict, records: dict) -> dict:
    """Warn about the corrupt and unverified records a run recomputes; returns their counts."""
    bad = {s: sum(v == s for v in states.values()) for s in ("corrupt", "unverified")}
    if bad["corrupt"]:
        reasons = sorted({records[k][2] for k, s in states.items() if s == "corrupt"})
        log.warning("%s: %d corrupt record(s) are recomputed (%s)", campaign.name,
                    bad["corrupt"], "; ".join(reasons[:3]))
    if bad["unverified"]:
        log.warning("%s: %d record(s) without a checksum (written by an older version) are "
                    "recomputed", campaign.name, bad["unverified"])
    return bad


def run_campaign(campaign, *, workers: int = 2, scheduler: str | None = None, client=None,
                 force: bool = False, results: str | os.PathLike | None = None,
                 progress: bool = True, strict: bool = False, wait: bool = True,
                 claim_timeout: float = CLAIM_TIMEOUT,
                 lock_timeout: float = LOCK_TIMEOUT) -> xr.Dataset:
    """Run a campaign (its missing tasks only unless ``force``) and return its cube.

    Parameters
    ----------
    campaign : Campaign, dict, str or path
        A file path (bare names resolve in ``campaigns/``), YAML text, a dict of campaign keys,
        or a Campaign (:func:`as_campaign`).
    workers : int
        Local worker processes (a LocalCluster, one thread each); ignored with ``scheduler``
        or ``client``.
    scheduler : str, optional
        Address of an existing dask scheduler, e.g. ``"tcp://127.0.0.1:8786"``.
    client : distributed.Client, optional
        A Client you already have (used, never closed).
    force : bool
        Recompute tasks already stored.
    results : path, optional
        Results directory (default: $ELECTROSTRICTION_RESULTS, else ./results).
    progress : bool
        Show a progress bar (tqdm).
    strict : bool
        Raise TaskFailed (after the cube is written) if any task failed.
    wait : bool
        Wait for the tasks another live run is computing (their records go into this cube);
        False: leave them missing in the cube, with a message naming that run.
    claim_timeout : float
        Seconds without a heartbeat after which another machine's claim of a task is stale and
        taken over [s] (a claim of a dead process of this machine is stale at once).
    lock_timeout : float
        Seconds to wait for the store or cube lock before a StoreError [s].

    Returns
    -------
    xarray.Dataset
        The campaign's cube, also written to ``results/<name>.nc`` with its checksum.

    Raises
    ------
    CampaignError
        Before anything is written, if the campaign is invalid.
    StoreError
        The results directory cannot be written.
    ExecutionError
        dask cannot run the tasks.
    CampaignInterrupted
        After Ctrl-C (a KeyboardInterrupt). Every finished task is stored whatever happens,
        and a rerun computes only the rest.
    """
    _refuse_in_worker()
    if scheduler is not None and client is not None:
        raise ValueError("give scheduler= or client=, not both")
    campaign = as_campaign(campaign)
    store = Store(results, lock_timeout=lock_timeout)
    try:
        tasks, todo, states, records = plan(campaign, store, force=force, verify=True)
    except KeyboardInterrupt:
        raise CampaignInterrupted(None, campaign.size, campaign.name) from None
    store.prepare([t.key for t in todo])
    bad = _warn_bad_records(campaign, states, records)
    runlog = RunLog(store, campaign, workers=workers, scheduler=scheduler, client=client,
                    force=force)
    runlog.start(n_tasks=len(tasks), states=states, n_todo=len(todo), bad=bad)
    claims = store.claims(run_id=runlog.base["run_id"], campaign=campaign.name,
                          timeout=claim_timeout)
    try:
        with claims.heartbeat():
            cube = _run_and_assemble(campaign, store, runlog, tasks, todo, states, records,
                                     claims=claims, wait=wait, force=force,
                                     n_corrupt=bad["corrupt"], workers=workers,
                                     scheduler=scheduler, client=client, progress=progress)
    finally:
        claims.release_all()
    if strict and runlog.failed:
        _raise_failed(store, runlog)
    return cube


def _refuse_in_worker() -> None:
    from pipeline.execute import in_worker_bootstrap
    if in_worker_bootstrap():
        from pipeline.execute import GUARD_ADVICE
        # a spawned worker importing an unguarded script: one line, no second campaign
        raise SystemExit(f"pipeline: not starting a campaign inside a dask worker; "
                         f"{GUARD_ADVICE}")


def _raise_failed(store, runlog):
    failed = runlog.failed
    ds = store.read_record(failed[0])
    raise TaskFailed(failed[0], f"{ds.attrs.get('message', '')} ({len(failed)} of "
                                f"{len(runlog.computed)} tasks failed; cube written)")


def _run_and_assemble(campaign, store, runlog, tasks, todo, states, records, *, claims, wait,
                      force, n_corrupt, workers, scheduler, client, progress) -> xr.Dataset:
    """Compute the tasks of ``todo`` this run claims (each record written as its result
    arrives, its claim released), wait for those other runs compute (or take over their stale
    claims), assemble and write the cube under its lock; the run log says how it ended."""
    from pipeline.execute import run_tasks
    t_start = time.perf_counter()
    by_key = {t.key: t for t in todo}

    def on_result(task, result):
        store.write_record(key=task.key, scene=task.scene, params=task.params, result=result)
        claims.release([task.key])
        records.pop(task.key, None)  # read back (and verified) by the assembly
        runlog.computed.append(task.key)
        if result.get("status") == "failed":
            runlog.failed.append(task.key)

    try:
        mine, others = claim_tasks(store, claims, list(by_key), records, force)
        timings: dict = {}
        while True:
            got = run_tasks([by_key[k] for k in mine], on_result=on_result, workers=workers,
                            scheduler=scheduler, client=client, progress=progress,
                            label=campaign.name)
            timings = {k: timings.get(k, 0.0) + v for k, v in got.items()}
            if not (wait and others):
                break
            mine = wait_for_others(store, claims, others, records, campaign.name)
        cube, path_cube = assemble_and_write(
            store, campaign, tasks, scene_outputs=SCENES[campaign.scene].outputs,
            records=records, attrs={"n_corrupt_recomputed": n_corrupt})
        note_in_progress(cube, others)
    except KeyboardInterrupt:
        raise CampaignInterrupted(runlog.stopped("interrupted", states), len(states),
                                  campaign.name) from None
    except (ExecutionError, StoreError) as exc:
        runlog.stopped("error", states, error=str(exc))
        raise
    runlog.end(cube=str(path_cube), cube_checksum=cube.attrs.get("checksum"),
               wall_time=time.perf_counter() - t_start, n_left_to_others=len(others),
               **{f"time_{k}": v for k, v in timings.items()})
    return cube


def status(campaign, *, results: str | os.PathLike | None = None) -> dict:
    """What the store holds of a campaign, without running anything.

    Parameters
    ----------
    campaign : Campaign, dict, str or path
        As in :func:`run_campaign`.
    results : path, optional
        Results directory.

    Returns
    -------
    dict
        Counts of the campaign's unique tasks by record state (done, failed, missing, corrupt,
        unverified: pipeline.store.RECORD_STATES), ``running`` (no done record yet, claimed by
        a live run: in progress), ``total``, and ``stale`` (done or failed records computed
        by other kernel code than the current one). Every record's bytes are hashed against
        the record index (a record is ``done`` only for bytes that verified); a record the
        index does not vouch for is verified.
    """
    campaign = as_campaign(campaign)
    store = Store(results)
    for problem in store.layout_problems(("tasks", "claims", "locks", "figures")):
        log.warning("%s", problem)
    counts = {"done": 0, "failed": 0, "missing": 0, "corrupt": 0, "unverified": 0,
              "running": 0}
    keys = {t.key for t in expand(campaign)}
    live = store.claims(run_id="status").live(keys)
    n_stale = 0
    for k in keys:
        state, stale = store.inspect(k)
        counts["running" if state != "done" and k in live else state] += 1
        n_stale += stale
    counts["total"] = len(keys)
    counts["stale"] = n_stale
    return counts


def in_progress(campaign, *, results: str | os.PathLike | None = None) -> dict:
    """The live runs computing tasks of a campaign now (from their claims).

    Parameters
    ----------
    campaign : Campaign, dict, str or path
        As in :func:`run_campaign`.
    results : path, optional
        Results directory.

    Returns
    -------
    dict
        Run id -> {"host", "pid", "n_tasks"} of every live run holding claims on the
        campaign's tasks (``pipeline.store.claims``); empty when none does.
    """
    campaign = as_campaign(campaign)
    store = Store(results)
    out: dict = {}
    for owner in store.claims(run_id="status").live({t.key for t in expand(campaign)}).values():
        run = out.setdefault(str(owner.get("run_id")), {"host": owner.get("host"),
                                                        "pid": owner.get("pid"), "n_tasks": 0})
        run["n_tasks"] += 1
    return out


def last_run(campaign, *, results: str | os.PathLike | None = None) -> dict | None:
    """The last run of a campaign in the run log.

    Parameters
    ----------
    campaign : Campaign, dict, str or path
        As in :func:`run_campaign`.
    results : path, optional
        Results directory.

    Returns
    -------
    dict or None
        ``{'run_id', 'started', 'state'}`` with state 'finished', 'interrupted', 'error' or
        'unfinished' (still running, or killed: signac's "aborted"); None if it never ran.
    """
    campaign = as_campaign(campaign)
    runs = [r for r in Store(results).runs() if r.get("campaign") == campaign.name]
    starts = [r for r in runs if r.get("event") == "start"]
    if not starts:
        return None
    last = starts[-1]
    ends = [r.get("event") for r in runs
            if r.get("run_id") == last["run_id"] and r.get("event") != "start"]
    state = {"end": "finished", "interrupted": "interrupted", "error": "error"}.get(
        ends[-1] if ends else None, "unfinished")
    return {"run_id": last["run_id"], "started": last.get("time"), "state": state}


def report(name: str, *, results: str | os.PathLike | None = None,
           max_rows: int | None = None) -> str:
    """The stored cube of a campaign as a text table (:func:`pipeline.analysis.report.table`).

    Parameters
    ----------
    name : str
        As in :func:`load`.
    results : path, optional
        Results directory.
    max_rows : int, optional
        Print at most this many rows.

    Returns
    -------
    str
    """
    from pipeline.analysis.report import table
    return table(load(name, results=results), max_rows=max_rows)
