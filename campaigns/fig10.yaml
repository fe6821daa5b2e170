# Paper Fig. 10: strain vs initial distortion ell = c/a (constant volume) for BCC (a), FCC (b)
# and SC (c) at E = 250 MV/m, with the polarisation-driven strain of eqn 55 beside it (from
# the scene's stored strain_pd, or from its stored U_el with kernel.theory), elongation
# windows shaded and zero crossings marked. A boundary axis, as fig6 and fig9.
# Perfect (distorted) Bravais lattices: every particle equivalent, strain independent of N,
# so n_cells = 3 (SC 27, BCC 54, FCC 108 particles; the bond network needs >= 3) is exact
# and cheap (10 min when the machine was loaded by other runs).
#   python -m pipeline campaign fig10.yaml && python -m pipeline figure fig10
# Zero crossings measured (vacuum-box-center): BCC 0.780 and 1.672, FCC 0.564 and 1.247 (the
# paper's Fig. 9 extrema: 0.7664, 1.6565 and 0.5637, 1.241); tinfoil gives a much narrower
# BCC window (1.07-1.29).
# Measured: 198 task(s) in 15 s wall (fresh store, 2 local workers, warm Numba cache, 2026-12-16).
name: fig10
scene: strain
description: Strain vs initial distortion ratio ell for BCC/FCC/SC (paper Fig. 10)
grid:
  lattice: [bcc, fcc, sc]
  boundary: [tinfoil, vacuum-box, vacuum-box-center]
  ell: {start: 0.4, stop: 2.5, num: 22}
params:
  E: 250.0e6        # V/m
  eta: 0.0083
  Y: 1.0e5          # Pa
  eps_p: 100.0
  eps_m: 2.0
  n_cells: 3
  method: quasistatic
