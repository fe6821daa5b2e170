# Stability with the largest randomness the lattices admit at eta = 0.0083: delta = 1.45 sigma
# (SC neighbours 3.98 sigma apart: 2 delta + 1 <= 3.98; the validator refuses 1.5), at the
# paper's field and above E_c.
#   python -m pipeline campaign stability-disorder.yaml
#   python -m pipeline figure stability-disorder
name: stability-disorder
scene: strain
description: Stability at the largest randomness delta = 1.45 with fields up to 1 GV/m
grid:
  lattice: [sc, bcc, fcc]
  delta: [0.0, 1.45]                # sigma
  E: [250.0e6, 1.0e9]               # V/m
params:
  eta: 0.0083
  N: 250
  boundary: vacuum-box
  method: quasistatic
