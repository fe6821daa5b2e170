"""``python -m pipeline bench``: the force-field benchmark, shipped with the package (it runs from
an installed, non-editable package; ``benchmarks/bench_forcefield.py`` is a thin script over it).

- ``forcefield``: the command (``add_arguments(parser)``, ``main(args) -> int``): the main table
  (BCC N = 1024 and 8192 at RMS force errors 1e-4 and 1e-6, 1 and 2 threads) against LAMMPS
  pppm/dipole timed in the same run, interleaved, with where our time goes per row; the
  scaling, calibration and safety parts.
- ``systems``: the benchmark systems and their converged reference.
- ``timing``: timing, the parameter refinement, the per-stage breakdown.
- ``lammps``: the LAMMPS driver (``python -m pipeline.bench.lammps`` under MPI) and its scan cache.
- ``calibration``: the data behind the error estimates (SPME fit, real-space safety factor).
- ``readme``: the README's performance table from one run's JSON (``python -m pipeline.bench.readme``).
"""
