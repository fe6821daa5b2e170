"""The results store: task records, the record index, cubes assembled from records, the run
log, and the variable table they share.

- :mod:`~pipeline.store.store`: :class:`Store` (paths, preparation, writing and reading records
  and cubes, the run log) and :func:`results_dir`;
- :mod:`~pipeline.store.records`: one record per task, its checksum and verification;
- :mod:`~pipeline.store.index`: what each record was when last checked (fast ``status``);
- :mod:`~pipeline.store.cube`: the campaign's cube from its records;
- :mod:`~pipeline.store.cubefile`: cube files written with a checksum and verified on read;
  :mod:`~pipeline.store.rebuild`: every reader's verification, a failing cube rebuilt from its
  verified records;
- :mod:`~pipeline.store.claims`, :mod:`~pipeline.store.sharing`: several runs on one store
  (per-task claims, the stale-claim rule, the store and cube locks, waiting for another run);
  :mod:`~pipeline.store.machine`: which machine wrote a file and whether its pid runs;
- :mod:`~pipeline.store.combine`: cubes combined as xarray users combine files (fixed
  parameters as length-1 dimensions, every cube's provenance kept);
- :mod:`~pipeline.store.units`: the one table of unit strings;
- :mod:`~pipeline.store.variables`: names, units and long names of every stored variable;
- :mod:`~pipeline.store.netcdf`, :mod:`~pipeline.store.safe_io`: atomic writes that never
  follow a planted link;
- :mod:`~pipeline.store.provenance`: code revision, kernel hash, versions, host, time.
"""
import importlib

_EXPORTS = {"Store": "store", "results_dir": "store", "ENV_RESULTS": "store",
            "RECORD_STATES": "records", "record_checksum": "records",
            "VARIABLES": "variables", "describe_variable": "variables",
            "variable_attrs": "variables"}

__all__ = list(_EXPORTS)


def __getattr__(name):
    # loaded on first use: the scene registry reads pipeline.store.variables from the command
    # line's parser, which must not load xarray
    if name not in _EXPORTS:
        raise AttributeError(f"module 'pipeline.store' has no attribute {name!r}")
    return getattr(importlib.import_module(f"pipeline.store.{_EXPORTS[name]}"), name)
