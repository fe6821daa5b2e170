# Ewald accuracy against cost: for each target relative accuracy (RMS force error /
# ewald.force_scale) the measured RMS force error and energy error against a tight reference
# (reference_accuracy 1e-9), the Wang-Holm estimate, and the median time per force
# evaluation. Cubic (ell = 1) and very anisotropic boxes (ell = 0.4, 2.5), a lattice and the
# random composite.
#   python -m pipeline campaign convergence.yaml && python -m pipeline figure convergence
name: convergence
scene: convergence
description: Ewald error against run time along the accuracy axis (cubic and anisotropic boxes)
grid:
  lattice: [bcc, random]
  ell: [0.4, 1.0, 2.5]
  accuracy: [1.0e-3, 1.0e-4, 1.0e-5, 1.0e-6, 1.0e-7]
params:
  E: 250.0e6        # V/m
  eta: 0.0083
  N: 1024
  boundary: vacuum-box
  reference_accuracy: 1.0e-9
