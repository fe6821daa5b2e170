"""Strain solvers: the paper's MD protocol (Appendix B) and a temperature-zero quasistatic solver.

Both find the box L_z = lam L_z0, L_x = L_y = L_0 / sqrt(lam) (constant volume) at which the
pressure components balance, P_z = P_xy (eqn 46), and report the strain Sigma_z = lam - 1 in a
``StrainResult``. The pressure is (kinetic +) spring + dipolar + core virial over V (eqns 43-45).

Modules, one concern each:

- ``md``: ``solve_md``, the Appendix B cycle, blow-up classification, bounce convergence;
- ``quasistatic``: ``solve_quasistatic``, bracketing, Brent's root, equilibrium and saddle
  checks, contact equilibria;
- ``relaxed``: the relaxed states along the path with their cache and the warm start;
- ``newton``, ``hessian``: the relaxation (Newton in the metric of a sparse approximate
  Hessian), which holds pairs in the stiff core;
- ``contact``: the field of the first contact;
- ``path``: the constant-volume tetragonal path (stretch, start, contact limits);
- ``stability``: the fastest mode (time step) and the lowest curvature at a balance point
  (Bloch blocks on perfect lattices, Lanczos otherwise);
- ``budget``: the per-solve budget and the smallest meaningful precisions;
- ``result``: ``StrainResult`` and the ``Recorder`` every solver builds it with (strain NaN
  unless the status is an equilibrium).

A new solver (an orthorhombic relaxation, ``linear``) is a module with a
``solve_<name>(model, **options) -> StrainResult`` that uses ``Recorder`` (counted,
budget-checked force functions; the result), the shared pieces, and one entry in ``SOLVERS``.

Never a silent NaN or overlap: every outcome has a status from ``STATUSES``
(``kernel.constants.SOLVER_STATUSES``) and a message that says what happened; exceptions from the
kernel become status ``failed`` with the error text.
"""
from kernel.constants import SOLVER_STATUSES as STATUSES

from .md import DEFAULT_DT, DEFAULT_S, solve_md
from .quasistatic import solve_quasistatic
from .result import StrainResult
from .stability import SAFE_OMEGA_DT, safe_time_step, stiffest_frequency

__all__ = ["StrainResult", "STATUSES", "SOLVERS", "solve_md", "solve_quasistatic",
           "solve_strain", "stiffest_frequency", "safe_time_step", "DEFAULT_DT", "DEFAULT_S",
           "SAFE_OMEGA_DT"]

SOLVERS = {"quasistatic": solve_quasistatic, "md": solve_md}
"""Strain methods by name: each ``solve(model, **options) -> StrainResult``."""


def solve_strain(model, *, method="quasistatic", **options) -> StrainResult:
    """Strain of ``model`` with ``method`` "quasistatic" (default: the fast path, T = 0) or "md"
    (the paper's protocol); options go to the solver (``solve_quasistatic`` / ``solve_md``)."""
    try:
        solve = SOLVERS[method]
    except (KeyError, TypeError):
        raise ValueError(f"unknown method {method!r}: allowed are "
                         f"{', '.join(repr(k) for k in SOLVERS)}") from None
    return solve(model, **options)
