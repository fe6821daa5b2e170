# Fig. 6 at a softer matrix, where the SI strains reach the paper's ~10 %. With the paper's
# Y = 0.1 MPa the SI dipolar stresses are a few Pa at 250 MV/m and strains ~1e-4..1e-3
# (DESIGN.md section 3); strain scales as 1/Y in linear response, so Y = 300 Pa brings them
# to ~3-30 %, into the nonlinear regime. We do not rescale anything else.
# Note: the Maxwell overlay (eqn 47) scales as 1/Y too (hundreds of times larger still).
#   python -m pipeline campaign paper-scale.yaml && python -m pipeline figure paper-scale
name: paper-scale
scene: strain
description: Strain vs field at a soft matrix (Y = 300 Pa) where strains reach the paper's size
grid:
  lattice: [sc, bcc, fcc, random]
  boundary: [tinfoil, vacuum-box]
  E: [0.0, 50.0e6, 100.0e6, 150.0e6, 200.0e6, 250.0e6]   # V/m
params:
  Y: 300.0          # Pa
  eta: 0.0083
  eps_p: 100.0
  eps_m: 2.0
  N: 128            # SC 125, BCC 128, FCC 108, random 128
  method: quasistatic
seeds: 2
