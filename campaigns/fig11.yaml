# Paper Fig. 11 and Appendix A: the clamping stability function psi(r) of eqn A3 (closed form,
# drawn by the figure for the paper's A = 0.015 ... 0.15 at r_p = 4 sigma) and the critical
# field E_c of eqn A5 per lattice (r_p = 4, 5, 6.3 sigma at eta = 0.0083). A theory scene:
# closed forms only, no particle kernel, so no boundary convention enters (the default,
# tinfoil, is recorded).
#   python -m pipeline campaign fig11.yaml && python -m pipeline figure fig11
# Measured: 3 task(s) in 4 s wall (fresh store, 2 local workers, 2026-12-16).
name: fig11
scene: theory
description: Clamping stability psi(r) and critical field E_c per lattice (paper Fig. 11, eqns A3-A5)
grid:
  lattice: [sc, bcc, fcc]
params:
  E: 250.0e6        # V/m
  eta: 0.0083
  Y: 1.0e5          # Pa
  eps_p: 100.0
  eps_m: 2.0
  sigma: 200.0e-9   # m
