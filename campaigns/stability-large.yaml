# Stability at scale: N ~ 1e4 particles (BCC n_cells = 17: 9826; random 10000) at 250 MV/m.
# The slowest campaign of the set (minutes per task); not part of the figure budget.
#   python -m pipeline campaign stability-large.yaml && python -m pipeline figure stability-large
name: stability-large
scene: strain
description: Large systems (N ~ 1e4) at 250 MV/m
grid:
  lattice: [bcc, random]
params:
  N: 10000
  E: 250.0e6
  boundary: vacuum-box
  method: quasistatic
