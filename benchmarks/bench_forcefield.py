"""Force-field benchmark (``python -m pipeline bench``): a thin script over
``pipeline.bench.forcefield``, which ships with the package.

    python benchmarks/bench_forcefield.py [--json PATH] [--quick] [--parts ...]
"""
import sys
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent
if (_ROOT / 'pipeline' / 'bench').is_dir():  # a clone: its own package, installed or not
    sys.path.insert(0, str(_ROOT))
import pipeline.bench.forcefield as _bench  # noqa: E402


def main(argv=None) -> int:
    """Parse ``argv`` (a list; None: sys.argv) and run the benchmark."""
    return _bench.cli(argv)


if __name__ == "__main__":
    sys.exit(main())
