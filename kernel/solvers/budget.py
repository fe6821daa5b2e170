"""Bounded work per solve, and the precisions below which a setting means nothing.

A ``Budget`` caps the force evaluations and the wall time of one solve; every force call of a
solver goes through ``Recorder.force_function``, which checks it first, so no setting (a
tolerance of 1e-15, dt = 1e-20 s, 10^9 cycles) can run unbounded once a budget is given. A
solve that runs out ends with status ``not-converged``, strain NaN and a message naming the
budget and how to raise it.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["Budget", "BudgetExceeded", "MIN_STRAIN_TOL", "MIN_OMEGA_DT", "check_strain_step",
           "check_count"]

MIN_STRAIN_TOL = 1e-14
"""Smallest strain tolerance or box step accepted [1]: about 50 spacings of doubles at lam = 1
(2.2e-16). Brent's bracket on lam cannot close below a few spacings, and the pressures at
neighbouring representable boxes differ by rounding only."""

MIN_OMEGA_DT = 1e-5
"""Smallest omega_max dt accepted for md: below it, the rounding accumulated over one period of
the fastest mode (2 pi eps / (omega dt) relative) exceeds velocity Verlet's own error
(omega dt)^2, so a smaller step makes the trajectory less accurate, not more."""

_RAISE = {"max_force_evals": "max_force_evals", "max_seconds": "max_task_seconds"}


class BudgetExceeded(Exception):
    """The solve ran out of its budget; the message says which and how to raise it."""


def check_count(name, value, *, minimum=1, allow_none=False):
    """``value`` must be an integer >= minimum (or None if allowed); returns it as int."""
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}"
                         f"{' or None (no limit)' if allow_none else ''}, got {value!r}")
    return int(value)


def check_strain_step(name, value):
    """A strain tolerance or box step [1]: finite, at least MIN_STRAIN_TOL."""
    if not (isinstance(value, (int, float, np.integer, np.floating)) and math.isfinite(value)
            and value > 0):
        raise ValueError(f"{name} must be a finite number > 0 [1], got {value!r}")
    if value < MIN_STRAIN_TOL:
        raise ValueError(f"{name} = {value:g} is below what double precision resolves on the box "
                         f"length (lam = L_z / L_z0 is stored to 2.2e-16; smallest accepted "
                         f"{MIN_STRAIN_TOL:g})")
    return float(value)


class Budget:
    """Limits of one solve: ``max_force_evals`` (int or None) and ``max_seconds`` [s] (float or
    None; None: no limit). ``check(n_evals, elapsed)`` raises BudgetExceeded once a limit is
    reached (before the call that would exceed it)."""

    def __init__(self, *, max_force_evals=None, max_seconds=None):
        self.max_force_evals = check_count("max_force_evals", max_force_evals, allow_none=True)
        if max_seconds is not None and not (
                isinstance(max_seconds, (int, float, np.integer, np.floating))
                and not isinstance(max_seconds, bool) and max_seconds > 0
                and math.isfinite(max_seconds)):
            raise ValueError(f"max_seconds must be a finite number of seconds > 0 or None (no "
                             f"limit), got {max_seconds!r}")
        self.max_seconds = None if max_seconds is None else float(max_seconds)

    @property
    def unlimited(self) -> bool:
        return self.max_force_evals is None and self.max_seconds is None

    def check(self, n_evals, elapsed):
        if self.max_force_evals is not None and n_evals >= self.max_force_evals:
            raise BudgetExceeded(
                f"budget exhausted: {n_evals} force evaluations reached max_force_evals = "
                f"{self.max_force_evals} (raise the campaign parameter "
                f"{_RAISE['max_force_evals']}, or pass max_force_evals=None for no limit)")
        if self.max_seconds is not None and elapsed >= self.max_seconds:
            raise BudgetExceeded(
                f"budget exhausted: {elapsed:.1f} s reached max_seconds = {self.max_seconds:g} s "
                f"after {n_evals} force evaluations (raise the campaign parameter "
                f"{_RAISE['max_seconds']}, or pass max_seconds=None for no limit)")
