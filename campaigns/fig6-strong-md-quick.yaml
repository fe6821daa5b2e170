# CI variant of fig6-strong-md.yaml (tests/test_strong_md.py runs it through the pipeline).
# What it cuts: N 1024 -> 64 (BCC 54), seeds 4 -> 2, fields 3 -> 1 (150 MV/m, one of the full
# file's), lattices SC/BCC/FCC -> BCC, cycles 380 + 38 ns -> 38 + 19 ns with refine_s (s halved
# at each sign change down to s_min = 1e-4) and at most 40 cycles. Same matrix (Y = 300 Pa),
# boundary, eta, eps_p, eps_m, sigma, temperature, dt. The cycles are far shorter than the
# network's slowest period at Y = 300 Pa (~2.5 us): a balance found here is the balance of the
# state the run reached, not the end of the coarsening (docs/clamping.md); a task that does not
# balance within 40 cycles ends not-converged with max_cycles named.
#   python -m pipeline campaign fig6-strong-md-quick.yaml
name: fig6-strong-md-quick
scene: trajectory
description: CI cut of the md cross-check of fig6-strong (Y = 300 Pa, N = 64)
grid:
  lattice: [bcc, random]
  Y: [300.0]        # Pa (a grid axis, as in the full file)
  E: [150.0e6]      # V/m
params:
  eta: 0.0083
  eps_p: 100.0
  eps_m: 2.0
  N: 64
  boundary: vacuum-box-center
  method: md
  temperature: 300.0   # K
  dt: 380.0e-12        # s
  t_equil: 38.0e-9     # s
  t_gather: 19.0e-9    # s
  s: 1.0e-3
  refine_s: true
  s_min: 1.0e-4
  max_cycles: 40
seeds: 2
