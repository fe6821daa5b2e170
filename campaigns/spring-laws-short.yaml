# The spring-laws campaign with short chains: contour length 1.5 times the rest length (the
# bonds lock at 50 % extension), fene and langevin only (hookean has no maximum extension).
# Its figure `spring-laws-short` is drawn like `spring-laws`. Measured: 78 tasks in 33 s wall on
# 2 workers from an empty store. At 300 MV/m BCC reaches 10.60 % (fene), 10.70 % (langevin).
#   python -m pipeline campaign spring-laws-short.yaml
#   python -m pipeline figure spring-laws-short
name: spring-laws-short
scene: strain
description: Strain vs field for fene and langevin springs with max_extension 1.5 at Y = 300 Pa (beyond the paper, issue 12)
grid:
  lattice: [sc, bcc, fcc]
  springs: [fene, langevin]
  E: {start: 0.0, stop: 300.0e6, step: 25.0e6}     # V/m
params:
  Y: 300.0
  boundary: vacuum-box
  method: quasistatic
  n_cells: 4
  max_extension: 1.5
  # SC with FENE or Langevin chains above ~200 MV/m collapses along z: the probes of ever
  # flatter boxes (L_z -> 5 sigma in a 4-cell box) need SPME meshes up to 288 x 288 x 45, 0.1 s
  # per force call, and such a task ran for over 10 minutes without a balance. The budget ends
  # it as not-converged with that reason (the figure marks it: no equilibrium).
  max_task_seconds: 30.0
