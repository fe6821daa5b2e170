"""The relaxation's force tolerance f_tol, tied to the strain it must deliver and to what the
force field resolves.

Strain: a residual force f left on the particles moves them by about f / chi (chi: the
spring constant, the softest stiffness of the network) and changes P_z - P_xy as a strain of about
f / (chi l) would (l: the median bond rest length). A strain tolerance strain_tol therefore
asks for f_strain = strain_tol chi l (the default before this module: at Y = 0.1 MPa and
strain_tol = 1e-6, f_strain = 5.4e-14 N).

Force field: the dipolar forces carry the Ewald/SPME error, whose RMS estimate est is the
tuned parameters' ``est_force_error``. Measured against a tight plain Ewald (accuracy 1e-10) on
the relaxed contact state of random N = 128, Y = 300 Pa, 250 MV/m, vacuum-box-center (SPME):

    accuracy   est [N]     measured RMS [N]   measured max over particles [N]
    1e-4       2.09e-15    9.7e-16            2.10e-15
    1e-5       2.29e-16    1.26e-16           2.57e-16
    1e-6       2.06e-17    8.8e-18            2.45e-17

so est is about the largest error of any particle. A state relaxed to f_tol < est has true
forces of order est anyway (there: f_tol 1.6e-16 N gave true residuals up to 2.7e-16 N); the
strain it delivers is resolved only to about est / (chi l). At the soft matrix f_strain
(1.6e-16 N) lies just below est (2.3e-16 N at accuracy 1e-5); at the paper's Y it lies 240
times above.

Default: f_tol = max(f_strain, est): the relaxation is never asked to resolve forces below the
force field's own error (noise must not decide a status: a relaxation that cannot get below the
noise is not "not-converged"), and where est decides, the strain error reports the resolution
``force_field_strain_resolution`` = est / (chi l). The f_tol that the previous default gave
(1.6e-16 N against a stall at 3e-14 N in random N = 128-512 at Y = 300 Pa) was not the cause
of that stall: the Newton relaxation of that time stalled 100 times above the force error;
``newton`` now reaches 1e-16 N there.
"""
from __future__ import annotations

import numpy as np

__all__ = ["strain_force", "default_f_tol", "force_field_strain_resolution"]


def _bond_scale(model) -> float:
    """chi l [N per unit strain]: the spring constant times the median rest length."""
    return model.chi * float(np.median(model.rest))


def strain_force(model, strain_tol) -> float:
    """f_strain = strain_tol chi l [N] (module docstring)."""
    return strain_tol * _bond_scale(model)


def default_f_tol(model, strain_tol, params) -> float:
    """max(f_strain, est_force_error of ``params``) [N] (module docstring)."""
    est = float(getattr(params, "est_force_error", 0.0) or 0.0)
    return max(strain_force(model, strain_tol), est)


def force_field_strain_resolution(model, params) -> float:
    """est / (chi l) [1]: the strain the force field's error leaves unresolved."""
    est = float(getattr(params, "est_force_error", 0.0) or 0.0)
    return est / _bond_scale(model)
