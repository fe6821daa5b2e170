"""Campaign runner: YAML grids -> tasks on dask -> per-task records -> xarray cubes -> figures."""
