"""LAMMPS side of the force-field benchmark: a thin script over ``pipeline.bench.lammps`` (the
bench runs that module under MPI itself: ``mpiexec -n RANKS python -m pipeline.bench.lammps``).

    mpiexec -n RANKS python benchmarks/bench_lammps.py --system SYS.npz --target 1e-4 --out OUT.json --scan
"""
import sys
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent
if (_ROOT / 'pipeline' / 'bench').is_dir():  # a clone: its own package, installed or not
    sys.path.insert(0, str(_ROOT))
from pipeline.bench.lammps import driver_main  # noqa: E402

if __name__ == "__main__":
    sys.exit(driver_main())
