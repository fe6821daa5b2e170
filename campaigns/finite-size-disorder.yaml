# Disordered lattices against the random composite in linear response (issue 10 item 3): the
# strain coefficient Sigma/E^2 and its frozen/relaxation parts (scene linear, every boundary
# convention per task) of SC, BCC and FCC with site randomness delta (eqn 54, Fig. 8's axis),
# and of the random composite at the same size (a displaced random structure is random: its
# delta axis adds seeds, pooled as the reference). N = 2048: SC 2197, BCC 2000, FCC 2048,
# random 2048 particles (all >= 1024). 32 seeds.
# delta stops at 1.4 sigma: the campaign validator refuses delta > 1.49 on SC at eta = 0.0083
# (its worst case 2 delta sigma + sigma <= the nearest-neighbour distance 3.98 sigma), although
# kernel.lattice builds far larger delta (it redraws a displacement that would overlap).
# A separate campaign from finite-size.yaml: its axes (lattice x delta at one N) are not those
# of the size scan (N for one structure), and one grid is a Cartesian product.
# Analysis: pipeline/finite_size.py; results: docs/random-composites.md.
#   python -m pipeline campaign finite-size-disorder.yaml && python -m pipeline figure finite-size-disorder
# Measured: 1,920 grid points (1,827 tasks: perfect lattices are seed-free) in 3.0 min wall
# from an empty store (2 local workers, nothing else running, 2026-12-16); 12.5 min loaded.
name: finite-size-disorder
scene: linear
description: Disordered SC/BCC/FCC and random composites, Sigma/E^2 against delta (linear response)
grid:
  lattice: [sc, bcc, fcc, random]
  delta: {start: 0.0, stop: 1.4, step: 0.1}   # sigma
params:
  N: 2048
  E: 100.0e6        # V/m
  eta: 0.0083
  Y: 1.0e5          # Pa
  eps_p: 100.0
  eps_m: 2.0
seeds: 32
