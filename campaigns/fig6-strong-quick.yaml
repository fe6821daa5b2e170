# CI copy of fig6-strong.yaml (tests/test_strong_campaign.py): the same physics and options
# (both matrices as the Y axis, vacuum-box-center, quasistatic through contacts), cut to a few
# tasks that run in well under a minute of CPU. What it cuts: N = 64 instead of 1024 (FCC 108
# particles, random 64); SC and BCC (fig6-strong.yaml has them; the SC collapse into touching
# columns at Y = 300 Pa, 250 MV/m took 45 s of CPU at N = 64 and is tested on its own in
# tests/test_solvers_contact.py at N = 27); the fields 0 and 250 MV/m only (the random seeds
# hold pairs there at both matrices or one); 2 seeds instead of 16.
# Tasks: 2 Y x (2 random + 1 FCC) = 6 with a field.
#   python -m pipeline campaign fig6-strong-quick.yaml
name: fig6-strong-quick
scene: strain
description: CI copy of fig6-strong (N = 64, FCC and random, 0 and 250 MV/m, 2 seeds)
grid:
  lattice: [fcc, random]
  Y: [300.0, 1.0e5]                      # Pa
  E: [0.0, 250.0e6]                      # V/m
params:
  eta: 0.0083
  eps_p: 100.0
  eps_m: 2.0
  N: 64            # FCC 108 (3 cells), random 64
  boundary: vacuum-box-center
  method: quasistatic
seeds: 2
