# The random composite of fig6-strong.yaml at the smaller sizes N = 128 and 512 (4 seeds each:
# the finite-size check of the N = 1024 curve, which has 16), the same fields, both matrices
# (Y = 300 Pa and 0.1 MPa), the paper's boundary vacuum-box-center, quasistatic through contacts.
# Tasks: 2 N x 2 Y x 8 fields x 4 seeds = 128 with a field.
#   python -m pipeline campaign fig6-strong-sizes.yaml
name: fig6-strong-sizes
scene: strain
description: Random composites at N = 128 and 512 through contacts (finite-size check of fig6-strong)
grid:
  N: [128, 512]
  Y: [300.0, 1.0e5]                      # Pa
  E: [0.0, 25.0e6, 50.0e6, 75.0e6, 100.0e6, 150.0e6, 200.0e6, 250.0e6]   # V/m
params:
  lattice: random
  eta: 0.0083
  eps_p: 100.0
  eps_m: 2.0
  boundary: vacuum-box-center
  method: quasistatic
seeds: 4
