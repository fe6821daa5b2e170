# The md cross-check of fig6-strong.yaml for SC, BCC and FCC at the soft matrix (issue 17 item 4;
# the random composite's is fig6-strong-md.yaml): N = 1024 (SC 1000, BCC 1024, FCC 864), the
# same boundary (vacuum-box-center), eta, eps_p, eps_m and three fields (50, 150, 250 MV/m), NVT
# Nose-Hoover at 300 K with the paper's h = 380 ps and 380 + 38 ns cycles. One thermal replica
# per point (no seed axis): a perfect lattice has one structure, and md's statistical error is
# the task's own strain_err (the spread of the cycles' balance).
# What differs from Appendix B, and why: the box starts with steps of s = 1e-2 of L_z0 and
# halves s at each sign change of P_z - P_xy until s < s_min = 1e-4 (refine_s), instead of a
# fixed s = 1e-3. The quasi-static strains of these points reach -6.7 % (SC, 150 MV/m), -9.8 %
# (BCC, 250 MV/m) and -74 % (SC, 250 MV/m; touching columns): at s = 1e-3 that is 70-740 cycles
# of ~13 s CPU, hours per task (740 is beyond max_cycles 400); refinement gets there in
# |strain| / 1e-2 + ~2 log2(1e-2 / 1e-4) cycles. The end point is still a balance the bounce
# test accepts; the path differs (a cycle of 380 ns is shorter than the soft network's slowest
# period, 2.5 us, so md is not at rest at each step: docs/strong-regime.md).
# Measured (2026-12-22, 1 worker, machine loaded at 2-8): 9 tasks, 1081 s CPU (39-269 s each).
# FCC at all three fields and BCC at 50 and 150 MV/m `converged` within 0.008 % of the
# quasi-static strain; SC at 50 and 150 MV/m -0.570 % and -6.867 % against -0.109 % and
# -6.648 % (SC is a saddle there: docs/strong-regime.md); SC and BCC at 250 MV/m, where the
# quasi-static lattice collapses into contact, `unstable` on the energy check (SC at cycle 6:
# a 1 % box step drives the columns into their cores; BCC at cycle 22).
#   python -m pipeline campaign fig6-strong-md-lattices.yaml
name: fig6-strong-md-lattices
scene: trajectory
description: md cross-check of fig6-strong's lattices at Y = 300 Pa through contacts
grid:
  lattice: [sc, bcc, fcc]
  Y: [300.0]                      # Pa, the soft matrix
  E: [50.0e6, 150.0e6, 250.0e6]   # V/m, three of fig6-strong's fields
params:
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
  s: 1.0e-2
  refine_s: true
  s_min: 1.0e-4
