# Paper Fig. 8: strain vs randomness delta (eqn 54, units of sigma) for SC, BCC and FCC at
# E = 250 MV/m, 3 seeds per point (error bars: standard error over seeds). The random
# composite is on the lattice axis as the reference line (the figure averages it over all
# delta and seeds: displacing random sites keeps them random). delta <= 1.4 keeps SC
# neighbours (3.98 sigma apart) from overlapping (validator: delta <= 1.49). 60 tasks; a
# disordered N = 250 BCC task took ~10 s (189 force evaluations), N = 128 about half.
#   python -m pipeline campaign fig8.yaml && python -m pipeline figure fig8
# Measured: 60 task(s) in 100 s wall (fresh store, 2 local workers, 2026-12-13).
name: fig8
scene: strain
description: Strain vs lattice randomness delta for SC/BCC/FCC (paper Fig. 8)
grid:
  lattice: [sc, bcc, fcc, random]
  delta: [0.0, 0.35, 0.7, 1.05, 1.4]   # sigma
params:
  E: 250.0e6        # V/m
  eta: 0.0083
  Y: 1.0e5          # Pa
  eps_p: 100.0
  eps_m: 2.0
  N: 128            # SC 125, BCC 128, FCC 108, random 128
  boundary: vacuum-box   # named: kept as computed so far (docs/boundaries.md)
  method: quasistatic
seeds: 3
