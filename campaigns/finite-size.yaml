# Finite-size study of the random composite (issue 10 item 3): the exact small-field strain
# coefficient Sigma/E^2 (scene linear: kernel.linear, one dipolar evaluation and one CG solve
# per structure, all five boundary conventions from it, dim boundary) and its frozen-structure
# and relaxation parts, N = 128 .. 131,072 (11 sizes, factor 2), 32 seeds each, at the paper's
# parameters. E only scales the stored strain (the coefficient does not depend on it); 100 MV/m
# is below eqn A5's clamping field of the random composite (about 161 MV/m).
# Analysis (mean and standard error per N and boundary, the fit to N -> infinity):
# pipeline/finite_size.py, `python -m pipeline.finite_size` prints it; the results and methods:
# docs/random-composites.md. The disordered lattices: finite-size-disorder.yaml.
#   python -m pipeline campaign finite-size.yaml && python -m pipeline figure finite-size
# Peak memory 0.63 GB per task at N = 131,072 (benchmarks/finite_size_timing.py).
# Measured: 352 task(s) in 5.6 min wall from an empty store (2 local workers, nothing else
# running, 2026-12-16); 15.9 min on a machine loaded by other jobs (docs/random-composites.md).
name: finite-size
scene: linear
description: Random composites, Sigma/E^2 against N (linear response, every boundary)
grid:
  N: [128, 256, 512, 1024, 2048, 4096, 8192, 16384, 32768, 65536, 131072]
params:
  lattice: random
  E: 100.0e6        # V/m
  eta: 0.0083
  Y: 1.0e5          # Pa
  eps_p: 100.0
  eps_m: 2.0
seeds: 32
