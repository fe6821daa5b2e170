# Paper Fig. 9: electrostatic energy per particle U_el of the frozen, distorted starting
# structures (c/a = ell at constant volume) at E = 1 MV/m, for every boundary convention that
# decides the sign of the BCC/FCC curves (docs/boundaries.md). An energy scene: one Ewald
# evaluation per task, no springs, no dynamics (~0.1 s per task at N = 250). With seeds: 3 it
# took 8.8 min on a loaded machine, mostly because the seed axis also triplicates the
# seed-independent lattices.
# Perfect lattices: every particle is equivalent and the boundary term is intensive, so U_el
# per particle does not depend on N; N only matters for the random composite (one seed here:
# its curve is a reference; fig6/fig8 carry the random seed spread).
# Measured (N = 250, accuracy 1e-5, vacuum-box-center): BCC ell_max = 0.777, ell_min = 1.673;
# FCC 0.558, 1.247 (the paper: 0.7664, 1.6565 and 0.5637, 1.241).
#   python -m pipeline campaign fig9.yaml && python -m pipeline figure fig9
# Measured: 516 task(s) in 86 s wall (fresh store, 2 local workers, 2026-12-13).
name: fig9
scene: energy
description: Electrostatic energy per particle vs initial distortion ell (paper Fig. 9)
grid:
  lattice: [sc, bcc, fcc, random]
  boundary: [tinfoil, vacuum-box, vacuum-box-center]
  ell: {start: 0.4, stop: 2.5, num: 43}
params:
  E: 1.0e6          # V/m (paper Fig. 9)
  eta: 0.0083
  eps_p: 100.0
  eps_m: 2.0
  sigma: 200.0e-9   # m
  N: 250            # SC 216, BCC 250, FCC 256, random 250
  accuracy: 1.0e-5
seeds: 1
