# Clamping statistics of random composites (issue 10 item 4, docs/clamping.md): the field of
# the first contact E_first_contact (the smallest field at which relaxation in the start box
# pulls a pair into the core, kernel.solvers.contact, 1 % in E) per seed and size, at a field
# above every seed's first contact (the largest of N = 128's first 16 seeds is about 370 MV/m;
# a seed still without a contact at E stores NaN and is counted as censored). The strain solve
# at that field is part of each task; its equilibrium holds tens of pairs in contact.
# Compared with eqn A5's E_c (r_p* = 2.205 for the random composite: 161 MV/m as printed).
# Measured: 64 tasks in 2.7 min wall from an empty store (2 workers, nothing else running).
#   python -m pipeline campaign clamping.yaml && python -m pipeline figure clamping
name: clamping
scene: strain
description: Field of the first contact of random composites vs N (clamping statistics)
grid:
  N: [128, 256, 512, 1024]
params:
  lattice: random
  E: 450.0e6        # V/m
  eta: 0.0083
  Y: 1.0e5          # Pa
  eps_p: 100.0
  eps_m: 2.0
  method: quasistatic
seeds: 16
