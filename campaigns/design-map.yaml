# The design map (docs/design-map.md): for perfect SC, BCC and FCC composites, the linear strain
# coefficient Sigma/E^2 (electrostriction, kernel.linear) beside the Maxwell coefficient of
# eqn 47, and the onset field up to which the quasi-static balance stays a stable minimum
# (kernel.onset: the first lattice mode, long-wavelength shear, fold of the strain or contact
# along the branch of balances of the infinite lattice), with the strain there.
# 3 lattices x 2 boundaries x 4 eta x 5 contrasts x 11 ell = 1320 tasks.
# Materials: eps_m = 2 (SEBS, the paper's Section 6) and the paper's Y = 0.1 MPa; eps_p on the
# grid gives eps_p/eps_m = 2 .. 1000. Other Y and eps_m follow exactly (docs/design-map.md):
# Sigma/E^2 scales as beta^2 eta^2 / (eps_m Y~) and E_onset as sqrt(eps_m Y~) / (eta |beta|)
# (tests/test_onset.py), the strain at onset not at all, except where contact ends the branch
# (the core's range is fixed in sigma, the spacing is not: BCC at eta = 0.1, ell <= 0.6).
# The task's E is only a reference (every output is independent of it); n_cells = 3 is exact for
# the strain coefficient of a perfect lattice, and the onset is that of the infinite lattice.
# Measured: 1320 tasks in 6.7 min wall on 2 workers from an empty store, nothing else running
# (9 min 42 s on a loaded machine); see docs/design-map.md.
#   python -m pipeline campaign design-map.yaml
#   python -m pipeline figure design-map
name: design-map
scene: design
description: Design map - strain per V^2 and onset field of perfect-lattice composites (beyond the paper, issue 12)
grid:
  lattice: [sc, bcc, fcc]
  boundary: [tinfoil, vacuum-box]
  eta: [0.002, 0.01, 0.03, 0.1]
  eps_p: [4.0, 20.0, 60.0, 200.0, 2000.0]
  ell: [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.15, 1.3, 1.5, 1.75, 2.0]
params:
  eps_m: 2.0
  Y: 0.1e6
  n_cells: 3
