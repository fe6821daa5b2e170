"""The run log ``results/runs.jsonl``: one JSON line when a campaign run starts and one when it
ends (``end``, ``interrupted`` or ``error``), with who ran what on which code (signac's
append-only provenance log)."""
from __future__ import annotations

import os
import socket

from pipeline.errors import StoreError
from pipeline.store.provenance import code_revision, package_versions, utc_now
from pipeline.store.rebuild import text_digest

__all__ = ["RunLog"]


class RunLog:
    """The run-log entries of one campaign run on ``store``; ``computed`` and ``failed`` are
    the keys computed so far (appended by the caller as results arrive)."""

    def __init__(self, store, campaign, *, workers, scheduler, client, force):
        self.store = store
        self.computed: list[str] = []
        self.failed: list[str] = []
        rev = code_revision()
        address = scheduler or (getattr(client, "scheduler", None) and client.scheduler.address)
        self.base = {"run_id": f"{utc_now()}-{os.getpid()}", "campaign": campaign.name,
                     "source": str(campaign.source), "scene": campaign.scene,
                     "host": socket.gethostname(), "pid": os.getpid(),
                     "code_revision": rev["revision"], "code_commit": rev["commit"],
                     "code_dirty": rev["dirty"], "electrostriction_version": rev["version"],
                     "workers": None if (scheduler or client) else workers,
                     "scheduler": address, "force": force}
        # the campaign as it ran, so a cube that fails its checksum can be rebuilt from it
        self.text = campaign.text or ""

    def start(self, *, n_tasks: int, states: dict, n_todo: int, bad: dict) -> None:
        self.store.append_run({**self.base, "event": "start", "time": utc_now(),
                               "n_tasks": n_tasks, "n_unique": len(states), "n_todo": n_todo,
                               "n_done_before": sum(s == "done" for s in states.values()),
                               "n_corrupt_before": bad["corrupt"],
                               "n_unverified_before": bad["unverified"],
                               "package_versions": package_versions(),
                               "campaign_text": self.text,
                               "campaign_sha256": text_digest(self.text)})

    def _entry(self, event: str, **extra) -> dict:
        return {**self.base, "event": event, "time": utc_now(), "computed": self.computed,
                "failed": self.failed, "n_computed": len(self.computed),
                "n_failed": len(self.failed), **extra}

    def stopped(self, event: str, states: dict, **extra) -> int:
        """Log an interrupted or failed run (never raising: the error being raised says what
        is wrong with the store); returns how many unique tasks are stored."""
        done = {k for k, s in states.items() if s == "done"} | set(self.computed)
        try:
            self.store.append_run(self._entry(event, **extra))
        except StoreError:
            pass
        return len(done - set(self.failed))

    def end(self, **extra) -> None:
        self.store.append_run(self._entry("end", **extra))
