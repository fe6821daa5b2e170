# The magnitude question (issue 17 item 6, docs/strong-regime.md): the strain against the dipolar
# coupling g = rho^2 mu^2 / (4 pi eps0 eps_m Y) (stored variable `coupling`) at the paper's printed
# modulus Y = 0.1 MPa and at the soft matrix Y = 300 Pa, on the same structures (random N = 512,
# 2 seeds; the lattices at N = 128 are in coupling.yaml).
# g is proportional to E^2 / Y, so the two moduli meet on the g axis only where the soft
# matrix sees the field E sqrt(300 Pa / 0.1 MPa) = 0.05477 E: the second half of the E list is
# the first half times 0.05477, so every Y = 0.1 MPa point has a Y = 300 Pa twin at the same g.
# The first half alone is the paper's Fig. 6 fields (25-250 MV/m) at both moduli.
#   python -m pipeline campaign coupling-n512.yaml && python -m pipeline figure coupling-n512
name: coupling-n512
scene: strain
description: Strain against the dipolar coupling g at Y = 0.1 MPa and 300 Pa, random N = 512
grid:
  N: [512]
  Y: [300.0, 1.0e5]        # Pa
  E: [0.0, 25.0e6, 50.0e6, 100.0e6, 150.0e6, 200.0e6, 250.0e6,
      1.3693e6, 2.7386e6, 5.4772e6, 8.2158e6, 10.9545e6, 13.6931e6]   # V/m
params:
  eta: 0.0083
  eps_p: 100.0
  eps_m: 2.0
  lattice: random
  boundary: tinfoil
  method: quasistatic
seeds: 2
