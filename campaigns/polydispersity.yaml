# Polydisperse inclusions (issue 12 item 3): the exact small-field strain coefficient Sigma/E^2
# (scene linear: kernel.linear, one dipolar evaluation and one CG solve per structure, all five
# boundary conventions from it, dim boundary) and its frozen-structure and relaxation parts
# against the polydispersity p = std(R)/mean(R) (log-normal radii drawn per seed, mean R^3 =
# (sigma/2)^3 so eta and the box are kept; graded springs; docs/physics.md "Polydisperse
# inclusions"), for BCC, FCC and random composites at the paper's parameters. N = 1024: BCC 1024,
# FCC 864 (4 x 6^3), random 1024 particles. 16 seeds: a perfect lattice of equal spheres (p = 0)
# is seed-free (its 16 seeds are one task), at p > 0 each seed draws its own radii. E only scales
# the stored strain (the coefficient does not depend on it).
# Figure: pipeline/figures_poly.py; results: docs/physics.md "The polydispersity campaign".
#   python -m pipeline campaign polydispersity.yaml && python -m pipeline figure polydispersity
# Measured: 258 task(s) (288 grid points) in 28 s wall from an empty store (2 local workers,
# nothing else running, 2026-12-16); 43 s on a loaded machine.
name: polydispersity
scene: linear
description: Polydisperse BCC, FCC and random composites, Sigma/E^2 against polydispersity (linear response)
grid:
  lattice: [bcc, fcc, random]
  polydispersity: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
params:
  N: 1024
  E: 100.0e6        # V/m
  eta: 0.0083
  Y: 1.0e5          # Pa
  eps_p: 100.0
  eps_m: 2.0
seeds: 16
