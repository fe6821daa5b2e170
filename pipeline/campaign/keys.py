"""Task keys: a stable hash of the full parameter set of a task (STYLE.md point 9).

The key is the SHA-256 of the canonical JSON of ``{"schema": SCHEMA_VERSION,
"physics": PHYSICS_VERSION, "scene": scene, "params": params}`` where ``params`` is the FULL
parameter set (defaults included, N/n_cells resolved). Canonical means: keys sorted, no
whitespace, NumPy scalars and arrays made Python, every non-bool real number made a float
(so ``250000000`` and ``2.5e8`` hash alike), ``-0.0`` made ``0.0``, tuples made lists.
Identical tasks in different campaigns therefore share one record in ``results/tasks/``.

The code revision is *not* part of the key (every commit would invalidate the store); it is
stored in each record instead. Bump ``PHYSICS_VERSION`` when a kernel change alters results,
and ``SCHEMA_VERSION`` when the record layout or the parameter set changes: that re-keys every
task so no stale record is ever reused silently.
"""
from __future__ import annotations

import hashlib
import json
import math
from numbers import Integral, Real

import numpy as np

from kernel.constants import GAMMA

from pipeline.campaign.params import PARAMS

SCHEMA_VERSION = "electrostriction-task-1"
PHYSICS_VERSION = "physics-2"
"""physics-2 (2026-12-22): the quasi-static solver through contacts (active set, f_tol from the
force field's error estimate, noise-aware saddle threshold) and md through contacts (r-RESPA)."""


def _number(value) -> float:
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"cannot hash a non-finite number: {value!r}")
    return 0.0 if x == 0.0 else x


def canonical(value):
    """``value`` with every number, sequence and mapping in canonical Python form."""
    # exact built-in types first: the abstract-class checks below cost most of the time of
    # hashing a large campaign's tasks
    t = type(value)
    if t is str or t is bool or value is None:
        return value
    if t is float or t is int:
        return _number(value)
    if isinstance(value, np.ndarray):
        return [canonical(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (Integral, Real)):
        return _number(value)
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"parameter names must be strings, got {k!r}")
            out[k] = canonical(v)
        return out
    if isinstance(value, (list, tuple)):
        return [canonical(v) for v in value]
    raise TypeError(f"cannot hash a value of type {type(value).__name__}: {value!r}")


def canonical_json(scene: str, params: dict) -> str:
    """The exact text that is hashed (also stored in every record)."""
    doc = {"schema": SCHEMA_VERSION, "physics": PHYSICS_VERSION, "scene": scene,
           "params": canonical(params)}
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False)


def task_key(scene: str, params: dict) -> str:
    """64-hex-digit SHA-256 key of a task (scene + full parameter set)."""
    return hashlib.sha256(canonical_json(scene, params).encode("ascii")).hexdigest()


def seed_free(params: dict) -> bool:
    """Whether the task's result cannot depend on its seed: a perfect lattice of equal spheres
    (the seed draws random structures, displacements and polydisperse radii) outside md (whose
    thermostat draws from it)."""
    return (params.get("lattice") in GAMMA and params.get("delta", 0.0) == 0.0
            and params.get("polydispersity", 0.0) == 0.0 and params.get("method") != "md")


def key_params(params: dict) -> dict:
    """The parameters that enter a task's key: ``params`` without those that are at their
    default and marked ``keyed_at_default=False``; the seed of a ``seed_free`` task counts as
    0, so the replicas of a perfect lattice on a seed axis are one task (seed 0's key, as
    before)."""
    out = {n: v for n, v in params.items()
           if not (n in PARAMS and not PARAMS[n].keyed_at_default and v == PARAMS[n].default)}
    if "seed" in out and seed_free(params):
        out["seed"] = PARAMS["seed"].default
    return out
