# The soft matrix of coupling.yaml with the boundary convention that reproduces the paper's
# Fig. 9 extrema (vacuum-box-center: the energy of the central cell of a box-shaped sample, not
# the stress of any real sample, docs/boundaries.md), to see how much of the strong regime's
# strain is the convention's shape term (docs/strong-regime.md). The coupling g does not depend
# on the convention; only the paper's fields at Y = 300 Pa, N = 128.
#   python -m pipeline campaign coupling-vbc.yaml && python -m pipeline figure coupling-vbc
name: coupling-vbc
scene: strain
description: Strain against the coupling g at Y = 300 Pa, vacuum-box-center convention
grid:
  lattice: [sc, bcc, fcc, random]
  E: [0.0, 25.0e6, 50.0e6, 100.0e6, 150.0e6, 200.0e6, 250.0e6]   # V/m
params:
  Y: 300.0          # Pa
  eta: 0.0083
  eps_p: 100.0
  eps_m: 2.0
  N: 128            # SC 125, BCC 128, FCC 108, random 128
  boundary: vacuum-box-center
  method: quasistatic
seeds: 3
