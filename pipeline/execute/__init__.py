"""Execution of tasks on dask.distributed, with the parent process as the only store writer.

``run_tasks(tasks, on_result=..., workers=2)`` starts a LocalCluster of ``workers``
single-threaded worker processes on loopback, with temporary TLS credentials so that no other
process can connect to it and run code (``Security.temporary()``); ``scheduler="tcp://host:port"``
connects to an existing cluster (security from the dask config, see docs/cluster.md) and
``client=`` uses a Client the caller already has. Each task runs :func:`run_task` on a worker,
which never raises: a scene error becomes a result with status ``failed`` and the error text,
and the other tasks go on. The parent writes each record as its result arrives (one writer:
concurrent netCDF writes fail, xarray issues 3781/6000), so an interrupted run keeps every
finished task. Our own Client is never made the default client: a default distributed client
puts a cluster-wide lock around every netCDF write of this process.

Ctrl-C: the first SIGINT stops the run after the record being written; finished results not
yet written are written, the cluster is closed, and KeyboardInterrupt is raised (the API turns
it into :class:`pipeline.errors.CampaignInterrupted`, "k of n stored"). The local workers start
with SIGINT ignored, so a Ctrl-C at the terminal (sent to the whole process group) reaches only
this process; a second Ctrl-C abandons the clean-up.

Numba: worker processes get ``NUMBA_NUM_THREADS=1`` (and :func:`run_task` calls
``numba.set_num_threads(1)``) so that 2 workers on 2 cores do not oversubscribe. Before any
local worker starts, the parent runs the scene once on a tiny copy of a task (:func:`warm_up`)
so the ``cache=True`` on-disk cache is complete and workers only read it (concurrent
compilation into the same cache is racy: numba issue 4807).

Provenance: each result carries the worker's host, pid, CPU time and kernel hash
(:func:`pipeline.store.provenance.worker_provenance`). Workers whose kernel differs from this
process's are refused before any task is submitted; a result from such a worker that joined
later is stored (it says which code computed it), counted stale and warned about.

Results do not depend on the number of workers: each task is a pure function of its
parameters (seeded structures, kernels bit-identical for any thread count, SPEC rule).
"""
from pipeline.execute.cluster import check_workers, connect, start_local_cluster
from pipeline.execute.guard import GUARD_ADVICE, in_worker_bootstrap, unguarded_script_call
from pipeline.execute.logs import configure_logging
from pipeline.execute.run import run_tasks
from pipeline.execute.tasks import run_task, warm_up
from pipeline.store import provenance as _provenance

__all__ = ["run_tasks", "run_task", "warm_up", "configure_logging", "start_local_cluster",
           "connect", "check_workers", "GUARD_ADVICE", "in_worker_bootstrap",
           "unguarded_script_call"]

_provenance.kernel_hash()  # bound to the kernel source this process loads, before it can change
