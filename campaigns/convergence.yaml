# Ewald accuracy against cost: for each target relative accuracy (RMS force error /
# ewald.force_scale) the measured RMS force error and energy error against a tight reference
# (reference_accuracy 1e-9), the Wang-Holm estimate, and the median time per force
# evaluation. Cubic (ell = 1) and very anisotropic boxes (ell = 0.4, 2.5), BCC and FCC, both
# perturbed (delta = 0.5 sigma): on a perfect lattice the dipolar forces vanish by symmetry
# and the measured force error is round-off (~1e-25 N, seen in the first run): no test. (The random composite cannot take delta = 0.5
# at ell = 0.4: make_structure finds no overlap-free displacement.) 30 tasks, ~70 s on 2
# shared cores (measured).
#   python -m pipeline campaign convergence.yaml && python -m pipeline figure convergence
# Measured: 30 task(s) in 36 s wall (fresh store, 2 local workers, 2026-12-13).
name: convergence
scene: convergence
description: Ewald error against run time along the accuracy axis (cubic and anisotropic boxes)
grid:
  lattice: [bcc, fcc]
  ell: [0.4, 1.0, 2.5]
  accuracy: [1.0e-3, 1.0e-4, 1.0e-5, 1.0e-6, 1.0e-7]
params:
  E: 250.0e6        # V/m
  eta: 0.0083
  N: 1024
  delta: 0.5        # sigma
  boundary: vacuum-box   # named: the Ewald errors do not depend on it (docs/boundaries.md)
  reference_accuracy: 1.0e-9
