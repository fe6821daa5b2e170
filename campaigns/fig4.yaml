# Paper Fig. 4: the BCC bead-spring model with N = 1024 particles at E = 250 MV/m, start and
# final (strained) configurations. One quasistatic strain task; the figure needs the scene to
# keep positions (positions_start / positions_final with dims atom, xyz, and box_start /
# box_final). The SI strain is ~1e-4 (docs/physics.md, Magnitudes): the figure exaggerates the
# displacements by a factor it states in the panel title.
#   python -m pipeline campaign fig4.yaml && python -m pipeline figure fig4
# Measured: 1 task(s) in 7 s wall (fresh store, 2 local workers, 2026-12-16).
name: fig4
scene: strain
description: BCC bead-spring model, start and final configurations at 250 MV/m (paper Fig. 4)
params:
  lattice: bcc
  N: 1024           # BCC n_cells = 8, as in the paper
  E: 250.0e6        # V/m
  eta: 0.0083
  Y: 1.0e5          # Pa
  eps_p: 100.0
  eps_m: 2.0
  boundary: vacuum-box   # named: a box-shaped free sample, the paper's BCC elongation (docs/boundaries.md)
  method: quasistatic
  keep_positions: true   # the figure draws the start and final configurations
