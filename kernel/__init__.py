"""Physics kernel: pure functions on NumPy arrays, SI units, Numba in the hot loops.

No YAML, no xarray, no files, no printing here; ``pipeline`` does everything around it.
"""
