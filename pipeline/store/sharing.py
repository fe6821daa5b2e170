"""Running beside other runs on one store: which tasks this run computes, waiting for the
ones another live run computes (taking over claims that go stale), and what the cube says of
tasks left to another run (pipeline.store.claims has the claims themselves)."""
from __future__ import annotations

import logging
import time

import numpy as np

__all__ = ["claim_tasks", "wait_for_others", "note_in_progress", "WAIT_POLL"]

log = logging.getLogger("pipeline.store")

WAIT_POLL = 2.0
"""Seconds between looks at the tasks another run computes (their records, their claims);
at most a tenth of the claim timeout."""


def claim_tasks(store, claims, keys, records, force: bool) -> tuple[list, dict]:
    """Claim ``keys``: (ours still to compute, {key: owner} of those a live run computes).
    A task whose record appeared since it was planned (another run finished it) is not
    computed again."""
    mine, others = claims.acquire(keys)
    fresh = [k for k in mine if force or store.state(k) != "done"]
    claims.release(set(mine) - set(fresh))
    for k in set(mine) - set(fresh):
        records.pop(k, None)  # read (verified) by the assembly
    return fresh, others


def wait_for_others(store, claims, others: dict, records: dict, label: str) -> list:
    """Wait until each task of ``others`` has a record (dropped from ``others``) or its claim
    is released or stale (then claimed by this run: returned, to be computed here)."""
    owners = sorted({f"{o.get('run_id')} ({o.get('host')}:{o.get('pid')})"
                     for o in others.values()})
    log.warning("%s: %d task(s) are being computed by another run (%s): waiting for their "
                "records", label, len(others), "; ".join(owners[:3]))
    while others:
        for k in [k for k in others if store.state(k) in ("done", "failed")]:
            others.pop(k)
            records.pop(k, None)
        if not others:
            break
        taken, still = claims.acquire(list(others))
        finished = [k for k in taken if store.state(k) in ("done", "failed")]
        claims.release(finished)
        for k in set(others) - set(still):
            others.pop(k)
            records.pop(k, None)
        taken = [k for k in taken if k not in finished]
        if taken:
            log.warning("%s: %d claim(s) released or stale (their run ended or died): "
                        "computing those tasks here", label, len(taken))
            return taken
        time.sleep(min(WAIT_POLL, claims.timeout * 0.1))
    return []


def note_in_progress(cube, others: dict) -> None:
    """In the returned cube (not the file): the message of each task left to another run."""
    if not others:
        return
    keys = cube["task_key"].values
    message = cube["message"].values
    for idx in zip(*np.nonzero(np.isin(keys, list(others)))):
        o = others[keys[idx]]
        message[idx] = (f"in progress in run {o.get('run_id')} ({o.get('host')}:"
                        f"{o.get('pid')}): in the cube once that run ends, or at the next run")
