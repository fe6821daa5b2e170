# The lattice part of fig6-strong-md.yaml (read its header): SC 1000, BCC 1024, FCC 864 at
# 50/150/250 MV/m, one velocity seed each (9 tasks).
#   python -m pipeline campaign fig6-strong-md-lattices.yaml --results /work/strong-md-results
name: fig6-strong-md-lattices
scene: trajectory
description: md (Appendix B) cross-check of fig6-strong at Y = 300 Pa, the lattices
grid:
  lattice: [sc, bcc, fcc]
  E: [50.0e6, 150.0e6, 250.0e6]   # V/m, three of fig6-strong's fields
params:
  Y: 300.0          # Pa
  eta: 0.0083
  eps_p: 100.0
  eps_m: 2.0
  N: 1024
  boundary: vacuum-box-center
  method: md
  temperature: 300.0   # K
  dt: 380.0e-12        # s (paper section 5)
  t_equil: 380.0e-9    # s
  t_gather: 38.0e-9    # s
  s: 1.0e-3
seeds: 1
