# Stability: the stiff and extreme cases, checked for an honest status (converged, contact,
# not-converged, clamped, unstable, failed) and no NaN without a reason (DESIGN.md section 4).
# A small Cartesian grid: the stiffest matrix (Y = 3 GPa) next to the paper's, fields below,
# near and above the clamping field E_c ~ 500 MV/m (eqn A5), the dense eta = 0.064 (BCC
# r_p = 2.5 sigma) and the most distorted boxes (ell = 0.4: SC c = 1.09 sigma at eta = 0.064).
# Extremes that cannot share this grid (the validator refuses delta ~ 1.5 at ell = 0.4 or
# eta = 0.064: overlaps) are in stability-disorder.yaml (delta = 1.45) and
# stability-large.yaml (N ~ 1e4). Perfect lattices: n_cells = 3 is exact (N-independent).
#   python -m pipeline campaign stability.yaml && python -m pipeline figure stability
name: stability
scene: strain
description: Stiff and extreme cases (Y up to 3 GPa, E near/above E_c, eta = 0.064, ell = 0.4 and 2.5)
grid:
  lattice: [sc, bcc]
  eta: [0.0083, 0.064]
  Y: [1.0e5, 3.0e9]                 # Pa
  E: [250.0e6, 500.0e6, 1.0e9]      # V/m
  ell: [0.4, 2.5]
params:
  n_cells: 3
  boundary: vacuum-box
  method: quasistatic
