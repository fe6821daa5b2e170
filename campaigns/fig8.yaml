# Paper Fig. 8: strain vs randomness delta (eqn 54, units of sigma) for SC, BCC and FCC at
# E = 250 MV/m, N = 1024 (SC 1000, FCC 864), 16 seeds per point (error bars: standard error
# over the seeds; seeds whose equilibrium holds pairs in contact are drawn apart, never mixed
# into the mean). The delta axis goes beyond the paper's (it reports a reversal to contraction
# near delta = 0.8) to 4.2, about the nearest-neighbour distance (4-4.5 sigma), where the
# lattices have become as disordered as the random composite. The kernel redraws a
# displacement that would bring a pair closer than 1.05 sigma; the validator accepts delta
# up to about 5.5 here (pipeline.campaign_checks.displacement_blocked_fraction).
# The random composite's line comes from fig6's random tasks at the same E, boundary and N
# (run fig6 first): random sites displaced by delta stay random, and 16 x 8 random tasks at
# 250 MV/m would cost more than the whole figure.
# Tasks: 339 unique (3 perfect lattices, 336 displaced). Measured: 6.3 min wall from an empty
# store (2 workers, nothing else running, 2026-12-16); the contact equilibria at delta >= 2.1
# take most of it.
#   python -m pipeline campaign fig8.yaml && python -m pipeline figure fig8
name: fig8
scene: strain
description: Strain vs lattice randomness delta for SC/BCC/FCC (paper Fig. 8)
grid:
  lattice: [sc, bcc, fcc]
  delta: [0.0, 0.35, 0.7, 1.05, 1.4, 2.1, 2.8, 4.2]   # sigma
params:
  E: 250.0e6        # V/m
  eta: 0.0083
  Y: 1.0e5          # Pa
  eps_p: 100.0
  eps_m: 2.0
  N: 1024           # SC 1000, BCC 1024, FCC 864
  boundary: vacuum-box   # named: kept as computed so far (docs/boundaries.md); fig6 has it too
  method: quasistatic
seeds: 16
