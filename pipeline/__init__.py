"""Campaign runner: YAML grids -> tasks on dask -> per-task records -> xarray cubes -> figures."""
from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("electrostriction")
except _metadata.PackageNotFoundError:  # imported from a source tree that was never installed
    __version__ = "0+unknown"
