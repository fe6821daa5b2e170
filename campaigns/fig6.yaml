# Paper Fig. 6: strain vs field for SC, BCC, FCC and random composites (Y = 0.1 MPa,
# eps_p = 100, eps_m = 2, eta = 0.0083), one panel per boundary convention (which decides the
# BCC/FCC sign, docs/boundaries.md). The figure overlays the Maxwell strain (eqn 47).
# SI strains are ~1e-4..1e-3 here (far below the paper's 10-50 %): see paper-scale.yaml.
# Random: N = 1024, 16 seeds (mean and standard error of the contact-free seeds; seeds whose
# equilibrium holds pairs in contact, status `contact`, are drawn apart with their own mean,
# never mixed in: from 150 MV/m on most random seeds have one, docs/clamping.md). The perfect
# lattices do not depend on the seed (one task per point, pipeline.campaign.seed_free) nor on
# N (every particle equivalent): SC 1000, BCC 1024, FCC 864 particles. E = 0 tasks are free.
# Tasks: 342 unique (288 random, 54 lattice), 270 with a field. Measured: 3.8 min wall from an
# empty store (2 workers, nothing else running, 2026-12-16).
#   python -m pipeline campaign fig6.yaml && python -m pipeline figure fig6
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
  N: 1024           # SC 1000, BCC 1024, FCC 864, random 1024
  method: quasistatic
seeds: 16
