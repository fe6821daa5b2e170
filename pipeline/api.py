"""The pipeline's operations as Python functions (for notebooks); the CLI calls these.

    from pipeline import api
    cube = api.run_campaign("quickstart.yaml", workers=2)   # -> xarray.Dataset
    cube = api.load("quickstart")                            # the stored cube
    api.status("quickstart.yaml")                            # {'done': .., 'missing': .., ...}
    api.figure("fig10")                                      # Engineer F's figures

In a script (not a notebook) call these under ``if __name__ == "__main__":``: the local dask
workers are spawned processes that re-import the main module.

The runner is ``expand -> drop done -> dask map -> write atomically -> assemble``
(STYLE.md point 10): a task is done when its record exists, re-checks and is not failed.
Failed and corrupt records are recomputed by the next run; ``force=True`` recomputes all.
Records computed by other kernel code are reused but counted as ``stale`` (status, cube attrs).
Two campaigns running at once on one store may both compute a shared missing task; both writes
are atomic and identical, so the store stays consistent.
"""
from __future__ import annotations

import os
import socket
import time

import xarray as xr

from .campaign import Campaign, load_campaign
from .errors import TaskFailed
from .expand import Task, expand
from .scenes import SCENES
from .store import Store, code_revision, package_versions, utc_now


def _campaign(path_or_campaign) -> Campaign:
    if isinstance(path_or_campaign, Campaign):
        return path_or_campaign
    return load_campaign(path_or_campaign)


def plan(campaign: Campaign, store: Store, *, force: bool = False):
    """(all tasks, unique tasks to compute, states by key) of a campaign against a store."""
    tasks = expand(campaign)
    unique: dict[str, Task] = {}
    for t in tasks:
        unique.setdefault(t.key, t)
    states = {k: store.state(k) for k in unique}
    todo = [t for k, t in unique.items() if force or states[k] != "done"]
    return tasks, todo, states


def stale_keys(campaign: Campaign, store: Store) -> list[str]:
    """Keys of the campaign's valid records computed by other kernel code (see
    pipeline.store.kernel_hash); ``force=True`` recomputes them."""
    keys = {t.key for t in expand(campaign)}
    return sorted(k for k in keys if store.inspect(k)[1])


def run_campaign(path, *, workers: int = 2, scheduler: str | None = None, force: bool = False,
                 results: str | os.PathLike | None = None, progress: bool = True,
                 strict: bool = False) -> xr.Dataset:
    """Run a campaign file (missing tasks only unless ``force``) and return its cube.

    path : a campaign file (bare names resolve in ``campaigns/``) or a Campaign.
    workers : LocalCluster worker processes (ignored with ``scheduler``).
    scheduler : address of an existing dask scheduler, e.g. ``"tcp://127.0.0.1:8786"``.
    results : results directory (default: see :func:`pipeline.store.results_dir`).
    strict : raise TaskFailed (after the cube is written) if any task failed.
    Raises CampaignError before anything is written if the campaign is invalid.
    """
    campaign = _campaign(path)
    store = Store(results)
    tasks, todo, states = plan(campaign, store, force=force)
    t_start = time.perf_counter()
    rev = code_revision()
    run_id = f"{utc_now()}-{os.getpid()}"
    base = {"run_id": run_id, "campaign": campaign.name, "source": str(campaign.source),
            "scene": campaign.scene, "host": socket.gethostname(), "pid": os.getpid(),
            "code_revision": rev["revision"], "code_commit": rev["commit"],
            "code_dirty": rev["dirty"], "workers": None if scheduler else workers,
            "scheduler": scheduler, "force": force}
    store.append_run({**base, "event": "start", "time": utc_now(), "n_tasks": len(tasks),
                      "n_unique": len(states), "n_todo": len(todo),
                      "n_done_before": sum(s == "done" for s in states.values()),
                      "n_corrupt_before": sum(s == "corrupt" for s in states.values()),
                      "package_versions": package_versions()})
    computed, failed = [], []

    def on_result(task, result):
        store.write_record(key=task.key, scene=task.scene, params=task.params, result=result)
        computed.append(task.key)
        if result.get("status") == "failed":
            failed.append(task.key)

    from .execute import run_tasks
    timings = run_tasks(todo, on_result=on_result, workers=workers, scheduler=scheduler,
                        progress=progress, label=campaign.name)
    cube = store.assemble(campaign, tasks, scene_outputs=SCENES[campaign.scene].outputs)
    path_cube = store.write_cube(campaign.name, cube)
    store.append_run({**base, "event": "end", "time": utc_now(), "computed": computed,
                      "failed": failed, "n_computed": len(computed), "n_failed": len(failed),
                      "cube": str(path_cube), "wall_time": time.perf_counter() - t_start,
                      **{f"time_{k}": v for k, v in timings.items()}})
    if strict and failed:
        ds = store.read_record(failed[0])
        raise TaskFailed(failed[0], f"{ds.attrs.get('message', '')} ({len(failed)} of "
                                    f"{len(computed)} tasks failed; cube written)")
    return cube


def status(path, *, results: str | os.PathLike | None = None) -> dict:
    """Counts of the campaign's unique tasks by state: done, failed, missing, corrupt, total,
    and stale (done or failed records computed by other kernel code than the current one)."""
    campaign = _campaign(path)
    store = Store(results)
    _, _, states = plan(campaign, store)
    counts = {"done": 0, "failed": 0, "missing": 0, "corrupt": 0}
    for s in states.values():
        counts[s] += 1
    counts["total"] = len(states)
    counts["stale"] = len(stale_keys(campaign, store))
    return counts


def last_run(path, *, results: str | os.PathLike | None = None) -> dict | None:
    """The run log's last run of this campaign: {'run_id', 'started', 'state'} with state
    'finished' or 'unfinished' (still running, or killed: signac's "aborted"), or None."""
    campaign = _campaign(path)
    runs = [r for r in Store(results).runs() if r.get("campaign") == campaign.name]
    starts = [r for r in runs if r.get("event") == "start"]
    if not starts:
        return None
    last = starts[-1]
    ended = any(r.get("event") == "end" and r.get("run_id") == last["run_id"] for r in runs)
    return {"run_id": last["run_id"], "started": last.get("time"),
            "state": "finished" if ended else "unfinished"}


def load(name: str, *, results: str | os.PathLike | None = None) -> xr.Dataset:
    """The stored cube ``results/<name>.nc`` (a name, or a campaign file's stem)."""
    name = os.path.basename(str(name))
    for suffix in (".yaml", ".yml", ".nc"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return Store(results).load_cube(name)


def report(name: str, *, results: str | os.PathLike | None = None,
           max_rows: int | None = None) -> str:
    """The stored cube ``name`` as a text table (pipeline.report.table)."""
    from .report import table
    return table(load(name, results=results), max_rows=max_rows)


def figure(name: str, *, results: str | os.PathLike | None = None):
    """Make figure ``name`` (or ``"all"``) from stored cubes with Engineer F's
    ``pipeline.figures.make_figure(name, results_dir)``."""
    try:
        from . import figures
    except ImportError as exc:
        raise RuntimeError("figures are not available yet: pipeline/figures.py "
                           f"(Engineer F) could not be imported ({exc})") from exc
    return figures.make_figure(name, Store(results).root)
