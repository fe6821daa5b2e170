"""The results store: task records, the record index, cubes assembled from records, the run
log, and the variable table they share.

- :mod:`~pipeline.store.store`: :class:`Store` (paths, preparation, writing and reading records
  and cubes, the run log) and :func:`results_dir`;
- :mod:`~pipeline.store.records`: one record per task, its checksum and verification;
- :mod:`~pipeline.store.index`: what each record was when last checked (fast ``status``);
- :mod:`~pipeline.store.cube`: the campaign's cube from its records;
- :mod:`~pipeline.store.variables`: names, units and long names of every stored variable;
- :mod:`~pipeline.store.netcdf`, :mod:`~pipeline.store.safe_io`: atomic writes that never
  follow a planted link;
- :mod:`~pipeline.store.provenance`: code revision, kernel hash, versions, host, time.
"""
from pipeline.store.records import RECORD_STATES, record_checksum
from pipeline.store.store import ENV_RESULTS, Store, results_dir
from pipeline.store.variables import VARIABLES, describe_variable, variable_attrs

__all__ = ["Store", "results_dir", "ENV_RESULTS", "RECORD_STATES", "record_checksum",
           "VARIABLES", "describe_variable", "variable_attrs"]
