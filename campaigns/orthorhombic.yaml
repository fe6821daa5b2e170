# Do BCO / FCO structures appear? (the paper's Section 7, issue 12 item 1). The quasi-static
# solver with relax: orthorhombic (L_x, L_y, L_z free at constant volume) over lattice x delta x
# ell x E; the stored lateral_ratio = L_x/L_y - 1 is nonzero where the tetragonal balance
# (L_x = L_y) is unstable to an orthorhombic distortion. The figure plots it over E per lattice
# with the status of every point. Small boxes (n_cells = 3: N = 54, 108) at the paper-scale
# modulus Y = 300 Pa (E_c = 44, 66 MV/m for BCC, FCC).
# Reduced grid: the first grid (sc, bcc, fcc x tinfoil, vacuum-box x 6 ell x 7 E up to
# 300 MV/m, 504 tasks) ran at about 18 tasks per minute on a loaded machine (SC, tin-foil and the
# clamped high-field tasks are the slow ones): about half an hour. This grid (vacuum-box, BCC and
# FCC, E <= 150 MV/m, 100 tasks) measured 2 min 0 s wall on 2 workers, loaded machine.
# Result (docs/beyond-the-paper.md): L_x = L_y on every contact-free perfect lattice; FCC at
# ell = 0.5, 150 MV/m with pairs in contact is FCO (+2.4 %); displaced sites (delta = 0.5)
# give |L_x/L_y - 1| up to 0.45 % without contacts, 2.5 % with them.
#   python -m pipeline campaign orthorhombic.yaml
#   python -m pipeline figure orthorhombic
name: orthorhombic
scene: strain
description: Orthorhombic relaxation - lateral strain ratio L_x/L_y - 1 over lattice, ell, field and randomness (beyond the paper, issue 12)
grid:
  lattice: [bcc, fcc]
  delta: [0.0, 0.5]
  ell: [0.5, 0.7, 1.0, 1.4, 2.0]
  E: [25.0e6, 50.0e6, 75.0e6, 100.0e6, 150.0e6]   # V/m
params:
  boundary: vacuum-box
  relax: orthorhombic
  method: quasistatic
  Y: 300.0
  n_cells: 3
