# Paper Fig. 6 at the paper's magnitudes (issue 17 item 5): strain vs field for SC, BCC, FCC and
# random composites, computed quasi-statically (T = 0) through contacts to the equilibrium.
# Y is a grid axis: the printed Y = 0.1 MPa (SI strains ~1e-4, no contacts below ~150 MV/m)
# and the soft matrix Y = 300 Pa (the strain's size matches the paper's, pairs touch from
# ~10 MV/m on) on the same structures, so the coupling figure can compare them point by point.
# boundary: vacuum-box-center, the convention the paper computed (its Fig. 9 extrema to ~1 %,
# the BCC/FCC elongation of its Fig. 6; docs/boundaries.md). It is the central cell of a finite
# block of images, not a real sample's stress: a figure drawn from this cube says so.
# Random: N = 1024 with 16 seeds (mean and standard error per field, each status apart); the
# sizes N = 128 and 512 are campaigns/fig6-strong-sizes.yaml (4 seeds: a campaign has one seed
# count for every size, and 16 at each would double this campaign's time).
# Lattices: one task per point (a perfect lattice does not depend on the seed): SC 1000,
# BCC 1024, FCC 864 particles. E = 0 tasks are free (strain 0).
# Limits: none below the defaults; the budget (max_force_evals 1e6, max_task_seconds 3600)
# bounds every relaxation (max_relax_steps null).
# Tasks: 2 Y x 8 fields x (16 random + 3 lattices) = 304 with a field.
#   python -m pipeline campaign fig6-strong.yaml && python -m pipeline figure fig6-strong
name: fig6-strong
scene: strain
description: Strain vs field through contacts at Y = 300 Pa and 0.1 MPa (paper Fig. 6, quasistatic)
grid:
  lattice: [sc, bcc, fcc, random]
  Y: [300.0, 1.0e5]                      # Pa: the soft matrix and the paper's printed value
  E: [0.0, 25.0e6, 50.0e6, 75.0e6, 100.0e6, 150.0e6, 200.0e6, 250.0e6]   # V/m
params:
  eta: 0.0083
  eps_p: 100.0
  eps_m: 2.0
  N: 1024           # SC 1000, BCC 1024, FCC 864, random 1024
  boundary: vacuum-box-center
  method: quasistatic
seeds: 16
