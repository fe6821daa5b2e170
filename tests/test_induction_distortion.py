"""Mutual induction (eqn 14) on perfect, distorted lattices: exactly no change of mu with
``vacuum-box`` only in a cubic box (ell = 1, the Lorentz field cancels the box's
depolarisation), a percent-sized change at ell = 2 (docs/decisions.md, induction entry).

Independent check: on a Bravais lattice every dipole is equivalent, so the induced field is
G = g mu with g = -2 U / (N mu^2) from the Ewald energy U (Gaussian form) of the uniform
dipoles, and eqn 14 gives mu = mu0 / (1 - c g), c = alpha_p / (4 pi eps0). The energy and the
field (``kernel.induction`` iterates dipolar.field_z) are different code paths."""
import numpy as np
import pytest

from kernel import dipolar, dipoles, induction, lattice
from kernel.constants import EPS0

SIGMA = 200e-9
ETA = 0.0083
# measured (this test): relative change of mu at ell = 2, eps_p 100, eps_m 2, eta 0.0083
AT_ELL_2 = {"vacuum-box": {"sc": -1.470e-2, "bcc": 0.096e-2, "fcc": -0.513e-2},
            "tinfoil": {"sc": -1.016e-2, "bcc": 0.565e-2, "fcc": -0.050e-2}}


def _induced(kind, ell, boundary):
    s = lattice.make_structure(kind, eta=ETA, sigma=SIGMA, n_cells=3, ell=ell)
    alpha = dipoles.polarisability(sigma=SIGMA, eps_p=100.0, eps_m=2.0)
    mu0 = np.full(len(s.positions), alpha * 250e6)
    p = dipolar.tune(s.box, len(mu0), mu0[0], accuracy=1e-9, prefactor=1.0, method="ewald")
    mu, _ = induction.induce(s.positions, s.box, mu0=mu0, alpha_p=alpha, eps_m=2.0, params=p,
                             boundary=boundary, tol=1e-13)
    U = dipolar.dipolar(s.positions, mu0, s.box, params=p, boundary=boundary,
                        prefactor=1.0).energy
    g = -2 * U / (len(mu0) * mu0[0] ** 2)
    c = alpha / (4 * np.pi * EPS0)
    return mu / mu0 - 1, 1 / (1 - c * g) - 1


@pytest.mark.parametrize("kind", ["sc", "bcc", "fcc"])
def test_vacuum_box_changes_mu_by_zero_only_in_a_cubic_box(kind):
    rel, _ = _induced(kind, 1.0, "vacuum-box")
    assert np.max(np.abs(rel)) < 1e-9
    for boundary, expected in AT_ELL_2.items():
        rel, from_energy = _induced(kind, 2.0, boundary)
        assert np.ptp(rel) < 1e-9                      # every dipole equivalent
        assert rel[0] == pytest.approx(from_energy, rel=1e-6)
        assert rel[0] == pytest.approx(expected[kind], abs=5e-5)
