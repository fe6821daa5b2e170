"""Grid expansion: a Campaign into Tasks (Cartesian product, axes in campaign order).

Each task carries the FULL parameter set (defaults included) with the system size resolved
(lattices: ``n_cells = round((N/gamma)^(1/3))`` unless given, then ``N = gamma n_cells^3``;
random: ``N`` as given and ``n_cells = None``), and its key (:func:`pipeline.campaign.keys.task_key` of
:func:`pipeline.campaign.keys.key_params`), so that two campaigns asking for the same physical task
share one record.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

from kernel.constants import GAMMA
from kernel.sizes import cells_per_edge

from pipeline.campaign.document import Campaign
from pipeline.campaign.keys import key_params, task_key


@dataclass(frozen=True)
class Task:
    """One point of a campaign grid.

    ``index``: position in the cube (one int per dim); ``params``: full parameter set;
    ``key``: hash of scene + params.
    """

    scene: str
    params: dict
    key: str
    index: tuple


def resolve_size(params: dict) -> dict:
    """``params`` with N and n_cells made consistent (see module docstring)."""
    p = dict(params)
    kind = p["lattice"]
    if kind in GAMMA:
        n = cells_per_edge(kind, p["N"], p.get("n_cells"))
        p["n_cells"] = n
        p["N"] = int(GAMMA[kind] * n**3)
    else:
        p["n_cells"] = None
        p["N"] = int(p["N"])
    return p


def expand(campaign: Campaign) -> list[Task]:
    """All tasks of the campaign in C order of its axes (the last axis varies fastest)."""
    names = list(campaign.axes)
    tasks = []
    ranges = [range(len(v)) for v in campaign.axes.values()]
    for index in itertools.product(*ranges):
        params = dict(campaign.fixed)
        for name, i in zip(names, index):
            params[name] = campaign.axes[name][i]
        params = resolve_size(params)
        tasks.append(Task(scene=campaign.scene, params=params,
                          key=task_key(campaign.scene, key_params(params)), index=tuple(index)))
    return tasks
