# Strain against field for Hookean, FENE and inverse-Langevin springs at the paper-scale modulus
# (Y = 300 Pa, where strains reach 10-30 %), up to and beyond the clamping field (issue 12
# item 2; the paper's Section 7 expects smaller strains with Langevin chains). Every law has the
# same small-strain modulus (chi calibration unchanged), so the curves part only at large
# strain. Default max_extension 4 (16 Kuhn segments); the shorter chains (1.5) are in
# spring-laws-short.yaml (a campaign grid cannot pair hookean with a max_extension). The
# figures `spring-laws` and `spring-laws-short` draw one cube each, with the status of every
# point. Boundary vacuum-box (a free box-shaped sample: BCC and FCC elongate, SC contracts).
# Measured: 117 tasks in 3.8 min wall on 2 workers from an empty store (the SC tasks above
# 200 MV/m end on the 30 s budget below). Result: at 300 MV/m BCC reaches 12.08 % (hookean),
# 11.93 % (fene), 11.99 % (langevin); SC has no equilibrium from 150 MV/m on.
#   python -m pipeline campaign spring-laws.yaml && python -m pipeline campaign spring-laws-short.yaml
#   python -m pipeline figure spring-laws
name: spring-laws
scene: strain
description: Strain vs field for hookean, fene and langevin springs at Y = 300 Pa (beyond the paper, issue 12)
grid:
  lattice: [sc, bcc, fcc]
  springs: [hookean, fene, langevin]
  E: {start: 0.0, stop: 300.0e6, step: 25.0e6}     # V/m
params:
  Y: 300.0
  boundary: vacuum-box
  method: quasistatic
  n_cells: 4          # SC 64, BCC 128, FCC 256 particles
  # SC with FENE or Langevin chains above ~200 MV/m collapses along z: the probes of ever
  # flatter boxes (L_z -> 5 sigma in a 4-cell box) need SPME meshes up to 288 x 288 x 45, 0.1 s
  # per force call, and such a task ran for over 10 minutes without a balance. The budget ends
  # it as not-converged with that reason (the figure marks it: no equilibrium).
  max_task_seconds: 30.0
