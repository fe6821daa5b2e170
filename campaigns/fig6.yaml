# Paper Fig. 6: strain vs field for SC, BCC, FCC and random composites (Y = 0.1 MPa,
# eps_p = 100, eps_m = 2, eta = 0.0083), one panel per boundary convention (which decides the
# BCC/FCC sign, docs/boundaries.md). The figure overlays the Maxwell strain (eqn 47).
# SI strains are ~1e-4..1e-3 here (far below the paper's 10-50 %): see paper-scale.yaml.
# E = 0 tasks are free (strain 0). Random: 2 seeds (mean and standard error in the figure);
# the perfect lattices do not depend on the seed or on N (every particle equivalent), so N is
# sized for the random composite. 144 tasks: 120 with a field; a perfect-lattice quasistatic
# task takes ~1.7 s (measured, N <= 250), the random ones dominate.
#   python -m pipeline campaign fig6.yaml && python -m pipeline figure fig6
# Measured: 144 task(s) in 67 s wall (fresh store, 2 local workers, 2026-12-13).
name: fig6
scene: strain
description: Strain vs applied field for SC/BCC/FCC/random composites (paper Fig. 6)
grid:
  lattice: [sc, bcc, fcc, random]
  boundary: [tinfoil, vacuum-box, vacuum-box-center]
  E: [0.0, 50.0e6, 100.0e6, 150.0e6, 200.0e6, 250.0e6]   # V/m
params:
  eta: 0.0083
  Y: 1.0e5          # Pa
  eps_p: 100.0
  eps_m: 2.0
  N: 128            # SC 125, BCC 128, FCC 108, random 128
  method: quasistatic
seeds: 2
