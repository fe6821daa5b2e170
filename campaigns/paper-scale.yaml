# Fig. 6 at a softer matrix, where the SI strains reach the paper's ~10 %. With the paper's
# Y = 0.1 MPa the SI dipolar stresses are a few Pa at 250 MV/m and strains ~1e-4..1e-3
# (docs/physics.md, Magnitudes); strain scales as 1/Y in linear response, so Y = 300 Pa brings them
# to ~3-30 %, into the nonlinear regime. We do not rescale anything else.
# But the clamping field falls with the matrix too (eqn A5: E_c ~ sqrt(Y), ~30 MV/m at 300 Pa),
# while the strain at a given field grows as 1/Y: the strain reachable below E_c does not
# grow as Y falls. Measured (N = 128, vacuum-box): BCC 8.6 % and SC -74 % at 250 MV/m, both
# with status clamped. The figure marks such points (grey x); 25 MV/m is below E_c.
# Note: the Maxwell overlay (eqn 47) scales as 1/Y too (hundreds of times larger still).
#   python -m pipeline campaign paper-scale.yaml && python -m pipeline figure paper-scale
# Measured: 56 task(s) in 43 s wall (fresh store, 2 local workers, 2026-12-13).
name: paper-scale
scene: strain
description: Strain vs field at a soft matrix (Y = 300 Pa) where strains reach the paper's size
grid:
  lattice: [sc, bcc, fcc, random]
  E: [0.0, 25.0e6, 50.0e6, 100.0e6, 150.0e6, 200.0e6, 250.0e6]   # V/m
params:
  Y: 300.0          # Pa
  eta: 0.0083
  eps_p: 100.0
  eps_m: 2.0
  N: 128            # SC 125, BCC 128, FCC 108, random 128
  boundary: vacuum-box-center   # the convention whose Fig. 9 extrema match the paper's
  method: quasistatic
seeds: 2
