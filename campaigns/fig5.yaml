# Paper Fig. 5: the Appendix B protocol in time: P_z and P_xy (top) and the strain (bottom)
# for the FCC composite at E = 200 MV/m. The only md campaign (trajectory scene, Nose-Hoover
# NVT at h = 380 ps, the paper's 380 ns equilibration + 38 ns statistics per cycle); N is kept
# small (FCC n_cells = 3, the smallest the bond network allows). At Y = 0.1 MPa the SI strain
# is ~1e-4, so the box increment s is 1e-5 (the default 1e-3 would overshoot in one cycle):
# the strain climbs over ~11 cycles, then bounces by +-s around the balance point until the
# bounce test stops it. Measured with s = 5e-6: 30 cycles (33,000 steps), 6.5 min, strain
# 1.125e-4 (converged).
# Measured: 1 task in 43 s wall with s = 1e-5 (fresh store, 2026-12-16).
#   python -m pipeline campaign fig5.yaml && python -m pipeline figure fig5
name: fig5
scene: trajectory
description: Pressures and strain vs time during the Appendix B protocol, FCC at 200 MV/m (paper Fig. 5)
params:
  lattice: fcc
  n_cells: 3        # N = 108
  E: 200.0e6        # V/m
  eta: 0.0083
  Y: 1.0e5          # Pa
  eps_p: 100.0
  eps_m: 2.0
  boundary: vacuum-box   # named: kept as computed so far (docs/boundaries.md)
  method: md
  temperature: 300.0  # K
  dt: 380.0e-12       # s (paper section 5)
  s: 1.0e-5           # relative box increment per cycle
  max_cycles: 40
