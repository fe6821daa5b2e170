"""Size limits of a campaign, checked before anything is expanded (docs/campaigns.md, "Limits").

Three limits, each a guard against a typo costing hours, not a statement about what the physics
allows; each can be raised for one run (``--max-tasks`` etc. on the command line, or the
environment variables below, e.g. for the Python API):

- ``tasks`` (default 100,000): tasks per campaign, the product of the axis lengths and seeds.
  Each task costs ~0.1 ms to expand and hash before anything runs, and a 10-30 kB record in
  results/tasks once it has; at a second per task 100,000 tasks are more than a day on 2 cores.
- ``particles`` (default 1,000,000): particles in one task (N, or gamma n_cells^3 on a lattice).
- ``memory_gb`` (default 8): the estimated peak memory of one task [GB] (:func:`task_memory`),
  with two workers and the parent on a 24 GB machine.

The memory estimate is measured, not derived: peak resident memory above the warmed-up process
(``ru_maxrss``) of single tasks at the default accuracy (1e-5), 1 thread, with the dipolar
package of kernel/dipolar (SPME from N = 50 on; plain Ewald with exact erfc for the convergence
scene's reference):

=========== ========= ========== ====================================
scene       structure N          peak above the process
=========== ========= ========== ====================================
energy      random    4,000      11 MB
energy      bcc       16,000     40 MB
energy      random    32,000     91 MB
energy      random    128,000    323 MB
convergence bcc       4,394      804 MB
convergence bcc       8,192      2.31 GB
strain      random    4,000      103 MB
strain      bcc       16,000     53 MB
strain      random    16,000     428 MB (status contact)
linear      random    8,192      39 MB
linear      random    65,536     362 MB
linear      random    131,072    633 MB
=========== ========= ========== ====================================

The energy scene grows linearly (about 3 kB per particle), the strain and trajectory scenes
too (at most about 27 kB per particle), the linear scene too (about 5 kB per particle), the
convergence scene as N^2 (about 42 bytes N^2: the
reference's real-space pairs within a cut-off that grows with the box). :func:`task_memory`
takes the upper envelope of these.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, fields, replace

ENV = {"tasks": "ELECTROSTRICTION_MAX_TASKS", "particles": "ELECTROSTRICTION_MAX_PARTICLES",
       "memory_gb": "ELECTROSTRICTION_MAX_MEMORY_GB"}
"""Environment variable of each limit."""

FLAGS = {"tasks": "--max-tasks", "particles": "--max-particles", "memory_gb": "--max-memory-gb"}
"""Command-line option of each limit (``campaign`` and ``status``)."""

PROCESS_BYTES = 0.3e9
"""Resident memory of a worker process before its task (Python, NumPy, Numba code) [bytes]."""



@dataclass(frozen=True)
class Limits:
    """Largest campaign accepted: ``tasks`` per campaign, ``particles`` per task, estimated
    ``memory_gb`` [GB] per task."""

    tasks: int = 100_000
    particles: int = 1_000_000
    memory_gb: float = 8.0

    @classmethod
    def from_env(cls, environ=None, **overrides) -> "Limits":
        """The defaults, replaced by the environment variables in :data:`ENV` and then by any
        ``overrides`` that are not None. ValueError for an unreadable value."""
        environ = os.environ if environ is None else environ
        out = cls()
        for f in fields(cls):
            text = environ.get(ENV[f.name])
            if text:
                out = replace(out, **{f.name: _parse(f.name, text, ENV[f.name])})
            if overrides.get(f.name) is not None:
                out = replace(out, **{f.name: _parse(f.name, overrides[f.name], FLAGS[f.name])})
        return out

    def how_to_raise(self, name: str) -> str:
        return (f"raise it for this run with {FLAGS[name]} VALUE (or the environment variable "
                f"{ENV[name]})")


def _parse(name, value, where):
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected a number, got {str(value)[:40]!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{where}: expected a positive number, got {str(value)[:40]!r}")
    return x if name == "memory_gb" else int(x)


def task_memory(scene: str, n_particles: int) -> float:
    """Estimated peak memory [bytes] of one task of ``scene`` with ``n_particles`` particles
    (module docstring: measured upper envelope, plus :data:`PROCESS_BYTES`)."""
    from pipeline.scenes import SCENES
    from pipeline.scenes.registry import DEFAULT_MEMORY
    # (bytes per particle^2, bytes per particle): each scene states the upper envelope of the
    # table above in its registration
    quadratic, linear = SCENES[scene].memory if scene in SCENES else DEFAULT_MEMORY
    n = float(n_particles)
    return PROCESS_BYTES + quadratic * n * n + linear * n
