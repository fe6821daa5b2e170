"""Dipolar electrostatics of z-aligned point dipoles in an orthorhombic periodic box (Ewald sums).

Gaussian form times ``prefactor`` (SI: prefactor = 1/(4 pi EPS0 eps_m) [m/F], so energies are in J
when mu is in C m and lengths in m):

    U = U_real + U_recip + U_self + U_surface

The entry points, used by the force field, mutual induction and every scene:

- ``dipolar(positions, mu, box, *, params, boundary, prefactor)``: total energy [J], forces [N]
  and virial [J] (``kernel.efv`` convention);
- ``field_z(positions, mu, box, *, params, boundary)``: the Gaussian z-field at each dipole,
  -dU/dmu_i / prefactor;
- ``tune(box, n, mu_rms, *, accuracy, prefactor, method="auto", spread=1.0)``: parameters of
  least estimated cost at a relative RMS force accuracy (``spread = moment_spread(mu)`` for
  unequal moments); ``choose_method(n)``: the faster method for n dipoles.

The type of ``params`` selects the reciprocal part: ``EwaldParams`` the plain structure-factor
sum (``kspace``), ``PMEParams`` smooth PME (``spme``). One module per part:

- ``pair``: B, C, D of one pair (the real-space pair function, table or exact erfc);
- ``real``: the real-space engine (cell-list half list over z-rows; energy, forces, virial and
  the field; exact-erfc mode for tight references); ``cells``: its cell list (layout, sort by
  cell, stencil, per-chunk buffer sizes); SPME reuses its cell-sorted particles;
- ``kspace``: the plain-Ewald reciprocal sum; ``spme``: smooth PME (one complex mesh, FFTs in
  place); ``bspline``: its B-splines, spreading and gathering;
- ``surface``: the self and surface terms with the depolarisation factors of the boundaries;
- ``estimates``: error estimates (one real-space safety factor), cutoff biases;
- ``tuning``: the tuners, the cost models, the method choice; ``schedule``: the 2-thread
  scheduler (the way to use two threads chosen by measurement);
- ``params``: the parameter types; ``common``: input checks and work arrays.

The slow trusted references (image-block sums, all-pairs NumPy real space) are in ``kernel.direct``.
"""
from __future__ import annotations

import numba
import numpy as np

from ..efv import EFV
from . import kspace, spme, surface
from .common import as_system, check_alpha, check_boundary, check_k_max, check_mesh_order, check_r_cut
from .estimates import force_scale, moment_spread
from .params import EwaldParams, PMEParams
from .real import RowsPlan
from .schedule import CHOOSER, run_terms, timed
from .surface import depolarisation_factor, self_energy, self_field, surface_field
from .tuning import choose_method, tune

__all__ = ["dipolar", "field_z", "tune", "choose_method", "EwaldParams", "PMEParams",
           "force_scale", "moment_spread", "depolarisation_factor"]


def _check_params(params, box):
    if not isinstance(params, (EwaldParams, PMEParams)):
        raise ValueError("params must be dipolar.EwaldParams or dipolar.PMEParams (see "
                         f"dipolar.tune), got {type(params).__name__}")
    check_alpha(params.alpha)
    check_r_cut(params.r_cut, box)
    if isinstance(params, EwaldParams):
        check_k_max(params.k_max)
    else:
        check_mesh_order(params.mesh, params.order)


class _Whole:
    """A reciprocal part computed in one piece (plain Ewald: the k-sum kernels hold the GIL), in
    the two-phase form ``schedule.run_terms`` takes."""

    n_tasks = 0

    def __init__(self, fn):
        self.fn, self.out = fn, None

    def prepare(self):
        self.out = self.fn()

    def finish(self, prefactor):
        return self.out


def _terms(positions, mu, box, params, prefactor, field):
    """(real EFV, real field, reciprocal EFV, reciprocal field) of checked input; fields None
    unless ``field``. On >= 2 threads SPME uses them the way ``params.concurrent`` says or, when
    None, the way measured fastest for this size and parameters (``schedule``).
    SPME works on the real-space engine's cell-sorted particles (local mesh access) and writes
    its forces straight into the input order."""
    plan = RowsPlan(positions, mu, box, alpha=params.alpha, r_cut=params.r_cut,
                    exact=params.exact, field=field)
    if isinstance(params, PMEParams):
        rec = spme.Reciprocal(plan.xs, plan.ys, plan.zs, plan.ms, box, alpha=params.alpha,
                              mesh=params.mesh, order=params.order, field=field, out=plan.order)
        threads = numba.get_num_threads()
        if threads < 2 or params.concurrent is not None:
            mode = "concurrent" if threads >= 2 and params.concurrent else "stagewise"
            run_terms(plan, rec, mode=mode)
        else:  # measured choice (schedule.Chooser): same bits every way
            key = (positions.shape[0], tuple(params.mesh), int(params.order), params.r_cut,
                   params.alpha, threads, field)
            timed(CHOOSER, key, plan, rec)
        t_rec, g_rec = rec.finish(prefactor)
    else:
        rec = _Whole(lambda: kspace.reciprocal_terms(positions, mu, box,
                                                     k_max=check_k_max(params.k_max),
                                                     alpha=params.alpha, prefactor=prefactor,
                                                     field=field))
        # the k-sum kernels hold the GIL: stage-wise on every thread count
        run_terms(plan, rec, mode="stagewise")
        t_rec, g_rec = rec.finish(prefactor)
    t_real, g_real = plan.finish(prefactor)
    return t_real, g_real, t_rec, g_rec


def dipolar(positions, mu, box, *, params, boundary, prefactor) -> EFV:
    """Total dipolar energy, forces and virial: real + reciprocal + self + surface terms.

    Parameters
    ----------
    positions : (N, 3) array [m]
        Dipole positions; any real values (wrapped into the box internally).
    mu : (N,) array [C m]
        z-moments.
    box : (3,) array [m]
        Orthorhombic periodic box.
    params : EwaldParams or PMEParams
        Splitting and cutoffs (``tune`` makes them from an accuracy); the type selects plain
        Ewald or smooth PME for the reciprocal term.
    boundary : str
        One of ``kernel.constants.BOUNDARIES`` (``"tinfoil"``: no surface term).
    prefactor : float [m/F]
        1/(4 pi EPS0 eps_m) in SI (1 in reduced units).

    Returns
    -------
    EFV
        energy [J], forces (N, 3) [N] and virial (3, 3) [J] (``kernel.efv`` convention). The
        same bits on any number of Numba threads and with either 2-thread schedule.
    """
    positions, mu, box = as_system(positions, mu, box)
    check_boundary(boundary)
    _check_params(params, box)
    t_real, _, t_rec, _ = _terms(positions, mu, box, params, prefactor, field=False)
    # self term: energy only (no forces, no virial at fixed alpha)
    energy = t_real.energy + t_rec.energy + self_energy(mu, alpha=params.alpha, prefactor=prefactor)
    forces = t_real.forces + t_rec.forces
    virial = t_real.virial + t_rec.virial
    if boundary != "tinfoil":
        t_s = surface.surface(positions, mu, box, boundary=boundary, prefactor=prefactor)
        energy += t_s.energy
        forces += t_s.forces
        virial = virial + t_s.virial
    return EFV(energy, forces, virial)


def field_z(positions, mu, box, *, params, boundary) -> np.ndarray:
    """Gaussian-form z-field at each dipole from all the others and all periodic images.

    E_i = -dU/dmu_i / prefactor (U the total energy with the given boundary); the SI field in a
    matrix of permittivity eps_m is prefactor * E_i = E_i / (4 pi EPS0 eps_m) [V/m]. The self
    term removes the dipole's own field; the images of i itself are included.

    Parameters
    ----------
    positions, mu, box, params, boundary
        As ``dipolar`` (no prefactor: the field is returned in Gaussian form).

    Returns
    -------
    (N,) array [C/m^2]
        The z-field at each dipole, in the input order.
    """
    positions, mu, box = as_system(positions, mu, box)
    check_boundary(boundary)
    _check_params(params, box)
    _, g_real, _, g_rec = _terms(positions, mu, box, params, 1.0, field=True)
    return (g_real + g_rec + self_field(mu, alpha=params.alpha)
            + surface_field(mu, box, boundary=boundary))
