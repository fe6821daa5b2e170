"""Strain solvers: the paper's MD protocol (Appendix B), a temperature-zero quasistatic solver,
and its orthorhombic relaxation.

The tetragonal solvers find the box L_z = lam L_z0, L_x = L_y = L_0 / sqrt(lam) (constant
volume) at which the pressure components balance, P_z = P_xy (eqn 46), and report the strain
Sigma_z = lam - 1 in a ``StrainResult``. The orthorhombic relaxation (the BCC -> BCO and
FCC -> FCO transitions of the paper's Section 7, "Fourth") frees L_x / L_y too and finds
P_xx = P_yy = P_zz, reporting also lateral_ratio = L_x / L_y - 1. The pressure is (kinetic +)
spring + dipolar + core virial over V (eqns 43-45).

Modules, one concern each:

- ``md``: ``solve_md``, the Appendix B protocol through contacts, bounce convergence, box
  steps; ``md_cycle``: one cycle (r-RESPA NVT with the core in sub-steps, the extended-energy
  check);
- ``quasistatic``: ``solve_quasistatic``, bracketing, Brent's root, equilibrium and saddle
  checks, contact equilibria;
- ``orthorhombic``: ``solve_orthorhombic``, the tetragonal balance, its lateral stability
  check, Newton steps in (L_z, L_x / L_y);
- ``lateral_search``: balances at fixed L_x / L_y and the 1-D search along it (soft or
  unstable tetragonal balances);
- ``lateral``: the constant-volume orthorhombic box (lam, r), its generalised forces;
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

Selection: ``solve_strain(model, method=..., relax=...)``. ``relax`` (which box lengths are
free: "tetragonal", the default, or "orthorhombic") is its own axis beside ``method`` (how the
balance is found: "quasistatic" or "md"), as in a campaign;
``SOLVERS_BY_RELAXATION[relax][method]`` is the solver, ``SOLVERS`` the tetragonal ones. md
has no orthorhombic variant (its Appendix B cycle moves the box along the tetragonal path only)
and is refused with relax="orthorhombic".

A new solver (``linear``, an md orthorhombic cycle) is a module with a
``solve_<name>(model, **options) -> StrainResult`` that uses ``Recorder`` (counted,
budget-checked force functions; the result), the shared pieces, and one entry in ``SOLVERS``
(or in ``SOLVERS_BY_RELAXATION``).

Never a silent NaN or overlap: every outcome has a status from ``STATUSES``
(``kernel.constants.SOLVER_STATUSES``) and a message that says what happened; exceptions from the
kernel become status ``failed`` with the error text.
"""
from kernel.constants import SOLVER_STATUSES as STATUSES

from .md import DEFAULT_DT, DEFAULT_S, solve_md
from .orthorhombic import solve_orthorhombic
from .quasistatic import solve_quasistatic
from .result import StrainResult
from .stability import SAFE_OMEGA_DT, safe_time_step, stiffest_frequency

__all__ = ["StrainResult", "STATUSES", "SOLVERS", "SOLVERS_BY_RELAXATION", "solve_md",
           "solve_quasistatic", "solve_orthorhombic", "solve_strain", "stiffest_frequency",
           "safe_time_step", "DEFAULT_DT", "DEFAULT_S", "SAFE_OMEGA_DT"]

SOLVERS = {"quasistatic": solve_quasistatic, "md": solve_md}
"""Strain methods by name (tetragonal path): each ``solve(model, **options) -> StrainResult``."""

SOLVERS_BY_RELAXATION = {"tetragonal": SOLVERS,
                         "orthorhombic": {"quasistatic": solve_orthorhombic}}
"""The solvers of each box relaxation (``kernel.constants.RELAXATIONS`` names them), by method."""


def solve_strain(model, *, method="quasistatic", relax="tetragonal", **options) -> StrainResult:
    """Strain of ``model`` with ``method`` "quasistatic" (default: the fast path, T = 0) or "md"
    (the paper's protocol) and ``relax`` "tetragonal" (default: L_x = L_y) or "orthorhombic"
    (L_x, L_y, L_z free at constant volume; quasistatic only); options go to the solver
    (``solve_quasistatic`` / ``solve_md`` / ``solve_orthorhombic``)."""
    try:
        solvers = SOLVERS_BY_RELAXATION[relax]
    except (KeyError, TypeError):
        raise ValueError(f"unknown relax {relax!r}: allowed are "
                         f"{', '.join(repr(k) for k in SOLVERS_BY_RELAXATION)}") from None
    try:
        solve = solvers[method]
    except (KeyError, TypeError):
        if method in SOLVERS:
            raise ValueError(f"method {method!r} cannot relax {relax!r}: the md protocol "
                             f"(Appendix B) moves the box along the tetragonal path only; use "
                             f"method 'quasistatic' with relax {relax!r}") from None
        raise ValueError(f"unknown method {method!r}: allowed are "
                         f"{', '.join(repr(k) for k in SOLVERS)}") from None
    return solve(model, **options)
