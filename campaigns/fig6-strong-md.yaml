# The md cross-check of fig6-strong.yaml for the random composite (issue 17 item 4): the
# paper's own Appendix B protocol (NVT Nose-Hoover, h = 380 ps, 380 ns equilibration + 38 ns
# statistics per cycle, box step s = 1e-3 of L_z0, 300 K) through contacts, on the same
# structures as the quasi-static campaign at its soft matrix: the same boundary
# (vacuum-box-center), eta, eps_p, eps_m, sigma (200 nm, the default), N = 1024, random seeds
# 0-3 of its 16 (the structure's seed is also md's velocity seed), three of its fields (50, 150,
# 250 MV/m). The lattices' cross-check is fig6-strong-md-lattices.yaml (one thermal replica
# each: a seed axis here would run every lattice 4 times).
# Y is a one-value grid axis, as in fig6-strong (pipeline.analysis.compare reads both by Y).
# Compare with fig6-strong at Y = 300 Pa point by point (lattice, E, seed: the task keys
# differ, other scene and method).
# Scene trajectory: each task stores the strain of the strain scene plus the series that show a
# run through contacts (P_z_t, P_xy_t, dP_t, strain_t, n_contacts_t; cycle_strain, cycle_dP,
# cycle_n_contacts).
# Statuses: contact (a balance with pairs held at the core), converged (none held), clamped only
# for a runaway past strain_limit (0.9), not-converged when max_cycles (400) or the budget ends
# the run (message names which).
# Measured (2026-12-22, 1 worker on a machine loaded at 3-8): all 12 tasks `contact`; CPU per
# task 107-137 s at 50 MV/m, 223-316 s at 150, 219-376 s at 250; 2841 s in all (24 min over 2
# free cores; the issue's aim 2 h). md against fig6-strong's quasi-static strains: README,
# "md through contacts". An md step costs 0.99 force evaluations (bench_md.py --section contacts).
#   python -m pipeline campaign fig6-strong-md.yaml
name: fig6-strong-md
scene: trajectory
description: md (Appendix B) cross-check of fig6-strong at Y = 300 Pa through contacts
grid:
  lattice: [random]              # the lattices: fig6-strong-md-lattices.yaml (1 replica)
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
  s: 1.0e-3
seeds: 4
