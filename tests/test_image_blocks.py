"""Direct image-block sums of perfect cubic lattices at ell = 1 (paper Fig. 9, section 4).

The paper's Fig. 9 shows small, lattice-dependent negative energies at ell = 1 and its check
was a direct sum over image cells. The hypothesis that an unconverged direct sum leaves such
remainders is tested here with ``kernel.direct`` and refuted:

- every truncation invariant under permutations of x, y, z (a cubic block of (2K+1)^3 image
  cells, the total of a finite cubic block, a spherical cut-off) gives exactly 0 for SC, BCC
  and FCC at every K: the pair vectors come in permutation triples, and
  sum over a triple of (r^2 - 3 z^2) / r^5 is (3 r^2 - 3 r^2) / r^5 = 0;
- an asymmetric block of (2Kx+1)(2Ky+1)(2Kz+1) image cells gives the central cell the shape
  term 2 pi rho mu^2 (D_c - 1/3) per particle (Gaussian form; D_c the field factor at the centre
  of the block, ``demag.prism_center_depol_z``), the same for every lattice at equal density;
  a finite block's total energy tends to 2 pi rho mu^2 (D - 1/3) with the volume-averaged
  (Aharoni) factor D, its lattice-dependent part a surface term that falls as 1/size.

Units: rho = 1 per unit volume, mu = 1, Gaussian pair energy (1 - 3 z^2 / r^2) / r^3.
"""
import itertools

import numpy as np
import pytest

from kernel import demag, direct

BASIS = {"sc": [(0, 0, 0)], "bcc": [(0, 0, 0), (0.5, 0.5, 0.5)],
         "fcc": [(0, 0, 0), (0.5, 0.5, 0), (0.5, 0, 0.5), (0, 0.5, 0.5)]}
LATTICES = tuple(BASIS)


def _lattice(kind, cells):
    """Sites of a block of cells (nx, ny, nz) of a cubic lattice at density 1, and its edges."""
    a = len(BASIS[kind]) ** (1 / 3)          # gamma sites per cubic cell of volume a^3 = gamma
    g = np.array(list(itertools.product(*[range(n) for n in cells])), float)
    pos = np.concatenate([g + np.array(b) for b in BASIS[kind]]) * a
    return pos, np.array(cells, float) * a


def _central_energy_per_particle(pos, box, ks):
    """1/2 sum_{i in cell} sum_{j in block, j != i} phi_ij / N over the block of
    (2Kx+1)(2Ky+1)(2Kz+1) image cells (the per-axis generalisation of
    ``direct.central_cell_energy``, checked against it for Kx = Ky = Kz)."""
    dr = pos[:, None, :] - pos[None, :, :]
    e = 0.0
    for n in itertools.product(*[range(-k, k + 1) for k in ks]):
        d = dr + np.array(n) * box
        r2 = np.sum(d * d, axis=-1)
        ok = r2 > 0
        safe = np.where(ok, r2, 1.0)
        e += float(np.sum(np.where(ok, (1.0 - 3.0 * d[..., 2] ** 2 / safe) / safe ** 1.5, 0.0)))
    return 0.5 * e / len(pos)


@pytest.mark.parametrize("kind", LATTICES)
def test_symmetric_truncations_of_a_perfect_lattice_give_exactly_zero(kind):
    for n in (1, 2):
        pos, box = _lattice(kind, (n, n, n))
        mu = np.ones(len(pos))
        for K in range(4):
            # rounding only: each sum has up to 10^5 terms of order 1
            assert abs(direct.central_cell_energy(pos, mu, box, K=K)) / len(pos) < 1e-10
        for K in range(3):
            assert abs(direct.block_energy_per_particle(pos, mu, box, K=K)) < 1e-10
    # a spherical cut-off around every site (permutation-invariant too)
    pos, box = _lattice(kind, (6, 6, 6))
    d = pos - pos[0]
    r = np.linalg.norm(d, axis=1)
    for rc in (1.5, 2.5, 3.7):
        sel = (r > 0) & (r < rc)
        assert abs(np.sum((1 - 3 * d[sel, 2] ** 2 / r[sel] ** 2) / r[sel] ** 3)) < 1e-12


def test_asymmetric_image_blocks_give_the_lattice_independent_shape_term():
    # the per-axis helper is direct.central_cell_energy where the block is cubic
    pos, box = _lattice("bcc", (1, 1, 1))
    for K in (1, 2):
        ref = direct.central_cell_energy(pos, np.ones(len(pos)), box, K=K) / len(pos)
        assert _central_energy_per_particle(pos, box, (K, K, K)) == pytest.approx(ref, abs=1e-13)
    # the remainder beyond the shape term falls as 1/K^2: 4e-4 relative at K = 1, 1e-5 at 3
    for ks, rtol in (((1, 1, 2), 1e-3), ((3, 3, 6), 3e-5), ((4, 4, 2), 5e-5)):
        shape = [2 * k + 1 for k in ks]
        expected = 2 * np.pi * (demag.prism_center_depol_z(*shape) - 1 / 3)
        values = [_central_energy_per_particle(*_lattice(kind, (2, 2, 2)), ks)
                  for kind in LATTICES]
        assert abs(expected) > 1.0                    # not a small remainder: O(rho mu^2)
        # the same for every lattice, and the continuum value
        assert np.ptp(values) < rtol * abs(expected), (ks, values)
        assert np.allclose(values, expected, rtol=rtol), (ks, values, expected)


def test_finite_block_totals_tend_to_the_shape_term_with_a_surface_remainder():
    # isolated blocks of m x m x 2m cells (direct.central_cell_energy with K = 0 in a box far
    # larger than the block: no images); the continuum value with the Aharoni factor
    expected = 2 * np.pi * (demag.prism_demag_z(1, 1, 2) - 1 / 3)
    spread, dev = [], []
    for m in (2, 4):
        vals = []
        for kind in LATTICES:
            pos, edges = _lattice(kind, (m, m, 2 * m))
            vals.append(direct.central_cell_energy(pos, np.ones(len(pos)), 100 * edges, K=0)
                        / len(pos))
        spread.append(np.ptp(vals))
        dev.append(np.max(np.abs(np.array(vals) - expected)))
    # lattice-dependent surface remainder ~ 1/m: halves when the block doubles
    assert 0.4 < spread[1] / spread[0] < 0.6 and 0.4 < dev[1] / dev[0] < 0.6, (spread, dev)
