"""The real-space pair functions B, C, D of the dipolar Ewald sum, for one pair.

For z-aligned dipoles (REFERENCES.md, Gaussian form) the real-space pair energy is
u_ij = mu_i mu_j (B - z^2 C) and the force on i is F_i = mu_i mu_j [(C - z^2 D) r + 2 C z e_z],
r = r_i - r_j, with dB/dr = -r C, dC/dr = -r D and

    B = b(x) / r^3,  C = c(x) / r^5,  D = d(x) / r^7,  x = alpha r,
    b = erfc x + g,  c = 3 erfc x + g (3 + 2 x^2),  d = 15 erfc x + g (15 + 10 x^2 + 4 x^4),
    g = (2 / sqrt(pi)) x exp(-x^2).

b, c, d are smooth bounded functions of x; ``bcd`` takes them from a cubic-Hermite table
(h = 1/256 on [0, 8]: absolute error below 1e-11 of their values at 0, tests/test_dipolar_real.py),
so a pair costs one sqrt and one division instead of exp + erfc, or, in the exact mode (tight
references, or alpha r_cut beyond the table), from math.erfc and math.exp.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

SQRT_PI = math.sqrt(math.pi)
TABLE_STEP = 1.0 / 256.0
"""Spacing h of the b, c, d table in x = alpha r (``bcd`` multiplies by 256 = 1/h)."""


def _bcd_table():
    """Cubic-Hermite coefficients of b, c, d on x = 0, h, 2h, ..., 8 + h: row k holds
    (f_0, h f'_0, 3 (f_1 - f_0) - 2 h f'_0 - h f'_1, 2 (f_0 - f_1) + h f'_0 + h f'_1) for
    b, c and d in turn, so f(x) = c0 + t (c1 + t (c2 + t c3)) with t = x/h - k."""
    from scipy.special import erfc

    h = TABLE_STEP
    x = np.arange(0.0, 8.0 + 2 * h, h)
    ex = np.exp(-x * x)
    g = 2.0 / SQRT_PI * x * ex
    e = erfc(x)
    de = -2.0 / SQRT_PI * ex
    dg = 2.0 / SQRT_PI * ex * (1.0 - 2.0 * x * x)
    f = [e + g, 3 * e + g * (3 + 2 * x * x), 15 * e + g * (15 + x * x * (10 + 4 * x * x))]
    df = [de + dg, 3 * de + dg * (3 + 2 * x * x) + g * 4 * x,
          15 * de + dg * (15 + x * x * (10 + 4 * x * x)) + g * (20 * x + 16 * x**3)]
    cols = []
    for fi, dfi in zip(f, df):
        f0, f1, d0, d1 = fi[:-1], fi[1:], dfi[:-1] * h, dfi[1:] * h
        cols += [f0, d0, 3 * (f1 - f0) - 2 * d0 - d1, 2 * (f0 - f1) + d0 + d1]
    return np.ascontiguousarray(np.stack(cols, axis=1))


BCD_TABLE = _bcd_table()
TABLE_X_MAX = (BCD_TABLE.shape[0] - 2) * TABLE_STEP
"""The table serves x = alpha r below this (alpha r_cut at or above it takes the exact mode)."""


@njit(cache=True, inline="always")
def bcd(r2, ir, alpha, tab, exact):
    """B [1/m^3], C [1/m^5], D [1/m^7] of a pair at squared distance r2 [m^2], ir = 1/r [1/m].

    alpha [1/m]; tab: ``BCD_TABLE``; exact: math.erfc and math.exp instead of the table (which
    needs alpha r < TABLE_X_MAX)."""
    inv2 = ir * ir
    ir3 = inv2 * ir
    if exact:
        x = alpha * (r2 * ir)
        x2 = x * x
        g = (2.0 / SQRT_PI) * x * math.exp(-x2)
        e = math.erfc(x)
        b = e + g
        c = 3.0 * e + g * (3.0 + 2.0 * x2)
        d = 15.0 * e + g * (15.0 + x2 * (10.0 + 4.0 * x2))
    else:
        u = r2 * ir * (alpha * 256.0)
        k = int(u)
        t = u - k
        b = tab[k, 0] + t * (tab[k, 1] + t * (tab[k, 2] + t * tab[k, 3]))
        c = tab[k, 4] + t * (tab[k, 5] + t * (tab[k, 6] + t * tab[k, 7]))
        d = tab[k, 8] + t * (tab[k, 9] + t * (tab[k, 10] + t * tab[k, 11]))
    return b * ir3, c * ir3 * inv2, d * ir3 * inv2 * inv2
