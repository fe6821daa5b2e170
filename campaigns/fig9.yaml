# Paper Fig. 9: electrostatic energy per particle U_el of the frozen, distorted starting
# structures (c/a = ell at constant volume) at E = 1 MV/m, for every boundary convention that
# decides the sign of the BCC/FCC curves (docs/boundaries.md). An energy scene: one Ewald
# evaluation per task, no springs, no dynamics.
# Perfect lattices: every particle is equivalent and the boundary term is intensive, so U_el
# per particle does not depend on N or on the seed (one task per point); N = 1024 (SC 1000,
# FCC 864) for the random composite, 16 seeds (the figure shows their mean and standard error).
# ell in steps of 0.1: the extrema from the cubic spline through the points are then good to
# about 1e-3 (pipeline.figure_tools.locate_extrema).
# Tasks: 1254 unique (198 lattice, 1056 random). Measured: 67 s wall from an empty store
# (2 workers, nothing else running, 2026-12-16).
#   python -m pipeline campaign fig9.yaml && python -m pipeline figure fig9
name: fig9
scene: energy
description: Electrostatic energy per particle vs initial distortion ell (paper Fig. 9)
grid:
  lattice: [sc, bcc, fcc, random]
  boundary: [tinfoil, vacuum-box, vacuum-box-center]
  ell: {start: 0.4, stop: 2.5, num: 22}
params:
  E: 1.0e6          # V/m (paper Fig. 9)
  eta: 0.0083
  eps_p: 100.0
  eps_m: 2.0
  sigma: 200.0e-9   # m
  N: 1024           # SC 1000, BCC 1024, FCC 864, random 1024
  accuracy: 1.0e-5
seeds: 16
