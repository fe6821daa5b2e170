# Paper Fig. 7: BCC strain vs field at two volume fractions, eta = 0.0083 and 0.064.
# Perfect BCC: every particle is equivalent (strain independent of N), so a small box is exact.
#   python -m pipeline campaign fig7.yaml && python -m pipeline figure fig7
# Measured: 12 task(s) in 7 s wall (fresh store, 2 local workers, 2026-12-16).
name: fig7
scene: strain
description: BCC strain vs applied field at eta = 0.0083 and 0.064 (paper Fig. 7)
grid:
  eta: [0.0083, 0.064]
  E: [0.0, 50.0e6, 100.0e6, 150.0e6, 200.0e6, 250.0e6]   # V/m
params:
  lattice: bcc
  Y: 1.0e5          # Pa
  eps_p: 100.0
  eps_m: 2.0
  n_cells: 4        # N = 128
  boundary: vacuum-box   # named: the paper's BCC elongation of a box-shaped sample (docs/boundaries.md)
  method: quasistatic
