"""Parameters of one dipolar evaluation; their type selects the reciprocal method.

``EwaldParams`` -> plain Ewald (structure-factor k-sum, ``kspace``); ``PMEParams`` -> smooth PME
(``spme``). Both share the real-space engine (``real``) and the self and surface terms.
``tuning.tune`` makes them from a target accuracy; tests and references may build them by hand.
"""
from __future__ import annotations

from dataclasses import KW_ONLY, dataclass


@dataclass(frozen=True)
class _SplitParams:
    """What both methods share: alpha [1/m] and r_cut [m]; keyword-only: est_force_error [N]
    (estimated absolute RMS force error, |dF| per particle, rms over particles), est_time_ms [ms]
    (cost-model time of one evaluation, this machine), exact (real space with erfc and exp per
    pair instead of the table: tight references)."""

    alpha: float
    r_cut: float
    _: KW_ONLY
    est_force_error: float = float("nan")
    est_time_ms: float = float("nan")
    exact: bool = False


@dataclass(frozen=True)
class EwaldParams(_SplitParams):
    """Plain-Ewald parameters (and those of ``_SplitParams``).

    k_max : integer reciprocal cutoffs (n_x, n_y, n_z) of the ellipsoidal cut;
    est_energy_error : estimated systematic energy error per particle [J] (mean-field cutoff tails);
    est_real_force_error, est_recip_force_error : the two parts of est_force_error [N];
    accuracy : the relative target the parameters were tuned for (None if set by hand).
    """

    k_max: tuple
    est_energy_error: float = float("nan")
    est_real_force_error: float = float("nan")
    est_recip_force_error: float = float("nan")
    accuracy: float | None = None


@dataclass(frozen=True)
class PMEParams(_SplitParams):
    """Parameters of a dipolar SPME evaluation (and those of ``_SplitParams``).

    mesh (3 ints), order (B-spline order); accuracy [1] the relative target the parameters were
    tuned for. concurrent: how ``dipolar`` uses >= 2 Numba threads: True runs real space and
    reciprocal concurrently (one thread each), False runs each stage data-parallel, None (default)
    takes the way measured fastest on the first evaluations (``schedule.Chooser``; one thread is
    one of the ways). All give the bits of a 1-thread evaluation; ``tune(threads=2)`` picks True
    or False by the cost model.
    """

    mesh: tuple
    order: int
    accuracy: float = float("nan")
    concurrent: bool | None = None
