# A small real campaign (about a minute on 2 cores): the electrostatic energy per particle of
# frozen SC, BCC and FCC structures in the field, for two boundary conventions.
# At ell = 1 the tin-foil energy is -rho mu^2 / (6 eps0 eps_m) for every cubic lattice and the
# vacuum-box energy ~0 (docs/physics.md); the distorted lattices (ell != 1) split them.
#   python -m pipeline campaign quickstart.yaml
#   python -m pipeline report quickstart
name: quickstart
scene: energy
description: Electrostatic energy per particle of SC/BCC/FCC vs field and distortion (quickstart)
grid:
  lattice: [sc, bcc, fcc]
  boundary: [tinfoil, vacuum-box]
  E: [50.0e6, 150.0e6, 250.0e6]
  ell: [0.8, 1.0, 1.25]
params:
  N: 250          # SC 216, BCC 250, FCC 256 particles
  accuracy: 1.0e-5
