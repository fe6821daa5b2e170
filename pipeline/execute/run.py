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
from __future__ import annotations

import ast
import concurrent.futures
import contextlib
import logging
import multiprocessing
import signal
import socket
import sys
import threading
import time
import traceback
from pathlib import Path

from pipeline.errors import ExecutionError
from pipeline.store import provenance
from pipeline.store.provenance import utc_now, worker_provenance
from pipeline.scenes import SCENES

log = logging.getLogger(__name__)

WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "OPENBLAS_NUM_THREADS": "1"}

CONNECT_TIMEOUT = 10.0
"""Seconds to wait for an external scheduler (a refused connection fails at once)."""

LOST_SCHEDULER_AFTER = 10.0
"""Seconds without a connection to the scheduler after which the run stops."""

HEARTBEAT = 30.0
"""Seconds between progress lines while no task finishes and stderr is not a terminal."""

provenance.kernel_hash()  # bound to the kernel source this process loads, before it can change


def configure_logging(level: int | str = "INFO", *, stream=None) -> logging.Handler:
    """Send the pipeline's messages (logger ``pipeline``) to ``stream`` (stderr) at ``level``
    (a logging level or its name: "DEBUG", "INFO", "WARNING", ...); returns the handler.

    Calling it again replaces the handler. At DEBUG the messages carry the logger name and
    dask's own log messages are let through as well."""
    if isinstance(level, str):
        names = {"DEBUG": logging.DEBUG, "INFO": logging.INFO, "WARNING": logging.WARNING,
                 "ERROR": logging.ERROR, "CRITICAL": logging.CRITICAL}
        if level.upper() not in names:
            raise ValueError(f"unknown log level {level!r}; expected one of "
                             + ", ".join(names))
        level = names[level.upper()]
    logger = logging.getLogger("pipeline")
    for h in list(logger.handlers):
        if getattr(h, "_pipeline_handler", False):
            logger.removeHandler(h)
    handler = logging.StreamHandler(stream or sys.stderr)
    handler._pipeline_handler = True
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"
                                           if level <= logging.DEBUG else "%(message)s"))
    logger.addHandler(handler)
    logger.setLevel(level)
    logger.propagate = False
    return handler


def _dask_log_level() -> int:
    return logging.WARNING if log.getEffectiveLevel() <= logging.DEBUG else logging.CRITICAL


def _cap_threads() -> None:
    # numba.set_num_threads only: changing NUMBA_NUM_THREADS in a process whose Numba threads
    # are already running makes Numba's next config reload (at a compilation) raise. Local
    # workers get the variable at spawn (WORKER_ENV); this caps external workers and the parent.
    try:
        import numba
        if numba.get_num_threads() != 1:
            numba.set_num_threads(1)
    except Exception:  # numba missing or threading layer not initialisable: nothing to cap
        pass


def run_task(scene: str, params: dict, key: str) -> dict:
    """Run one task (in a worker). Returns the result dict the store writes; never raises.

    Besides the scene's outputs: ``wall_time`` and ``cpu_time`` [s] (CPU time of this
    process, all its threads), ``started`` (UTC) and ``provenance`` (the worker's host, pid,
    kernel hash, versions)."""
    _cap_threads()
    started = utc_now()
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        out = SCENES[scene].run(dict(params))
        result = {
            "outputs": out.get("outputs", {}),
            "coords": out.get("coords", {}),
            "dims": out.get("dims", {}),
            "status": out.get("status", "converged"),
            "message": out.get("message", ""),
        }
    except Exception as exc:  # MemoryError included: a complete record with status failed
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
        hint = (": the task needs more memory than this worker has" if isinstance(
            exc, MemoryError) else "")
        result = {"outputs": {}, "coords": {}, "dims": {}, "status": "failed",
                  "message": f"{type(exc).__name__}: {exc}{hint}{where}"}
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    result["outputs"].setdefault("wall_time", wall)
    result.update(wall_time=wall, cpu_time=cpu, started=started, key=key,
                  provenance=worker_provenance())
    return result


def warm_up(scene: str, params: dict) -> float:
    """Compile the scene's Numba code in this process (tiny task); returns seconds taken."""
    t0 = time.perf_counter()
    sc = SCENES[scene]
    if sc.tiny is not None:
        try:
            sc.run(sc.tiny(dict(params)))
        except Exception:
            pass  # the real task will report its own error
    return time.perf_counter() - t0


# --- scripts without the __main__ guard ------------------------------------------------------

GUARD_ADVICE = ('put the call under `if __name__ == "__main__":` (the local dask workers are '
                "new Python processes that import the main script again, and would run the "
                "campaign again)")


def _statement_lists(node):
    for field in ("body", "orelse", "finalbody"):
        stmts = getattr(node, field, None)
        if isinstance(stmts, list) and stmts and isinstance(stmts[0], ast.AST):
            yield stmts
    for h in getattr(node, "handlers", ()) or ():
        yield h.body
    for case in getattr(node, "cases", ()) or ():
        yield case.body


def _is_main_test(test) -> bool:
    if not isinstance(test, ast.Compare) or len(test.ops) != 1 or not isinstance(
            test.ops[0], ast.Eq):
        return False
    sides = [test.left, *test.comparators]
    return (any(isinstance(n, ast.Name) and n.id == "__name__" for n in sides)
            and any(isinstance(n, ast.Constant) and n.value == "__main__" for n in sides))


def _guarded(body, line: int) -> bool:
    """Whether ``line`` lies in the if-branch of an ``if __name__ == "__main__":``."""
    for node in body:
        if not node.lineno <= line <= (node.end_lineno or node.lineno):
            continue
        if isinstance(node, ast.If) and _is_main_test(node.test):
            return any(n.lineno <= line <= (n.end_lineno or n.lineno) for n in node.body)
        return any(_guarded(stmts, line) for stmts in _statement_lists(node))
    return False


def unguarded_script_call() -> str | None:
    """``"script.py:LINE"`` when the current call comes from the top level of a main script
    that spawned worker processes would import and run again (outside
    ``if __name__ == "__main__":``); None otherwise (guarded, interactive, ``python -m pkg``).

    Mirrors what multiprocessing's spawn start method re-runs in a child: the main module,
    except a package's ``__main__`` and interactive sessions."""
    import dask
    if dask.config.get("distributed.worker.multiprocessing-method", "spawn") == "fork":
        return None
    main = sys.modules.get("__main__")
    spec_name = getattr(getattr(main, "__spec__", None), "name", None)
    if spec_name is not None and (spec_name == "__main__" or spec_name.endswith(".__main__")):
        return None
    if not getattr(main, "__file__", None):
        return None
    frame = sys._getframe(1)
    while frame is not None and not (frame.f_code.co_name == "<module>"
                                     and frame.f_globals.get("__name__") == "__main__"):
        frame = frame.f_back
    if frame is None:
        return None
    try:
        tree = ast.parse(Path(frame.f_code.co_filename).read_text(encoding="utf-8"))
    except (OSError, SyntaxError, ValueError, UnicodeDecodeError):
        return None
    line = frame.f_lineno
    return None if _guarded(tree.body, line) else f"{frame.f_code.co_filename}:{line}"


def in_worker_bootstrap() -> bool:
    """True while a spawned child process imports the parent's main script."""
    return bool(getattr(multiprocessing.current_process(), "_inheriting", False))


# --- clusters --------------------------------------------------------------------------------

@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored while the local cluster starts: the worker processes spawned meanwhile
    inherit the ignored disposition (Python then installs no KeyboardInterrupt handler in
    them), so a Ctrl-C at the terminal, sent to the whole process group, reaches only this
    process, which stops the workers itself. (Blocking the signal instead is not inherited:
    distributed spawns from a thread that exists before.) A Ctrl-C during these few seconds is
    lost; the next one works."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def start_local_cluster(workers: int):
    """(cluster, client): ``workers`` single-threaded worker processes on loopback behind
    temporary TLS credentials (a client without them cannot connect), the dashboard on a free
    loopback port (None still binds :8787 and collides with other clusters)."""
    from distributed import Client, LocalCluster
    from distributed.security import Security
    try:
        with _sigint_ignored():
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                   security=Security.temporary(), env=dict(WORKER_ENV),
                                   silence_logs=_dask_log_level())
            client = Client(cluster, set_as_default=False)
    except Exception as exc:
        raise ExecutionError(
            f"the local dask cluster did not start ({type(exc).__name__}: {exc}); in a "
            f"script, {GUARD_ADVICE}") from None
    return cluster, client


def connect(address: str, *, timeout: float = CONNECT_TIMEOUT):
    """A Client of the scheduler at ``address`` (not the default client), or ExecutionError
    within ``timeout`` seconds saying what is wrong."""
    from distributed import Client
    from distributed.comm.addressing import parse_address, parse_host_port
    hint = ("is `dask scheduler` running there, and is the address right "
            "(tcp://HOST:PORT or tls://HOST:PORT, default port 8786)?")
    try:
        scheme, loc = parse_address(address)
        if scheme in ("tcp", "tls"):
            host, port = parse_host_port(loc, default_port=8786)
    except (ValueError, TypeError) as exc:
        raise ExecutionError(f"--scheduler {address!r}: not a dask scheduler address "
                             f"({exc}); expected tcp://HOST:PORT") from None
    if scheme in ("tcp", "tls"):
        try:
            socket.create_connection((host, port), timeout=timeout).close()
        except OSError as exc:
            reason = exc.strerror or str(exc) or type(exc).__name__
            raise ExecutionError(f"cannot reach the dask scheduler at {address}: {reason}; "
                                 f"{hint}") from None
    try:
        return Client(address, timeout=f"{timeout}s", set_as_default=False)
    except Exception as exc:
        raise ExecutionError(f"cannot connect to the dask scheduler at {address} "
                             f"({type(exc).__name__}: {exc}); {hint} A tls:// scheduler "
                             "needs the credentials in the dask config (docs/cluster.md)"
                             ) from None


def check_workers(client, *, timeout: float = 10.0) -> dict:
    """The provenance of every connected worker; ExecutionError when one runs other kernel
    code than this process (a mixed install would store results of two codes as one)."""
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        fut = pool.submit(client.run, worker_provenance)
        try:
            info = fut.result(timeout=timeout)
        except concurrent.futures.TimeoutError:
            log.warning("the dask workers did not say which code they run within %.0f s; "
                        "each record is checked instead", timeout)
            return {}
    if not info:
        log.info("no dask worker is connected yet: the tasks wait for workers to join")
    here = provenance.kernel_hash()
    other = {addr: p for addr, p in info.items() if p.get("kernel_hash") != here}
    if other:
        shown = "; ".join(f"{addr} on {p.get('host')}: kernel {p.get('kernel_hash')} "
                          f"(electrostriction {p.get('version')}, {p.get('code_revision')})"
                          for addr, p in list(other.items())[:3])
        raise ExecutionError(f"{len(other)} of {len(info)} dask worker(s) run other kernel "
                             f"code than this process (kernel {here}): {shown}; install the "
                             "same package version on every node (docs/cluster.md)")
    return info


def _dashboard(client) -> str | None:
    try:
        import bokeh  # noqa: F401  (the dashboard needs it)
    except ImportError:
        return None
    with contextlib.suppress(Exception):
        return client.dashboard_link
    return None


# --- the run ---------------------------------------------------------------------------------

class _SigintStops:
    """While active (main thread only): the first SIGINT sets ``stop``; a second raises
    KeyboardInterrupt, abandoning the clean-up."""

    def __init__(self):
        self.stop = threading.Event()
        self._old = None

    def _handle(self, signum, frame):
        if self.stop.is_set():
            raise KeyboardInterrupt
        self.stop.set()

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


def _progress_bar(total: int, label: str, enabled: bool):
    from tqdm.auto import tqdm
    tty = hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    return tqdm(total=total, desc=label or "tasks", unit="task", file=sys.stderr,
                disable=not enabled, mininterval=0.5 if tty else HEARTBEAT,
                bar_format="{desc}: {percentage:3.0f}%|{bar:24}| {n_fmt}/{total_fmt} done"
                           "{postfix} [{elapsed}<{remaining}, {rate_fmt}]",
                postfix="0 failed")


def _lost_result(exc: BaseException) -> dict:
    from distributed import KilledWorker
    why = (": its worker died, e.g. out of memory or a crash in compiled code"
           if isinstance(exc, KilledWorker) else "")
    return {"outputs": {}, "status": "failed", "wall_time": float("nan"), "started": "",
            "message": f"{type(exc).__name__}: {exc}{why}"}


def run_tasks(tasks, *, on_result, workers: int = 2, scheduler: str | None = None,
              client=None, progress: bool = True, label: str = "") -> dict:
    """Run ``tasks`` on dask; call ``on_result(task, result)`` in this process as each ends.

    workers : local worker processes (LocalCluster), when neither scheduler nor client.
    scheduler : address of an existing dask scheduler.
    client : a distributed Client to use (not closed here).
    Returns timing figures {'warmup': s, 'startup': s, 'run': s}. Raises KeyboardInterrupt
    after a Ctrl-C (every finished result written first), ExecutionError when the cluster
    cannot run the tasks, and whatever ``on_result`` raises (the run stops there).
    """
    timings = {"warmup": 0.0, "startup": 0.0, "run": 0.0}
    if not tasks:
        return timings
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    if client is None and scheduler is None:
        where = unguarded_script_call()
        if where:
            raise ExecutionError(f"{where}: the campaign is started at the top level of the "
                                 f"script; {GUARD_ADVICE}")
    own_client = client is None
    cluster, local_workers = None, []
    t0 = time.perf_counter()
    if scheduler:  # before the warm-up: a wrong address fails at once
        client = connect(scheduler)
    try:
        # compile once here, before any local worker exists (numba issue 4807): one tiny task
        # per distinct code path (random insertion, md vs quasistatic, induction)
        paths = {}
        for t in tasks:
            p = t.params
            paths.setdefault((t.scene, p.get("lattice") == "random", p.get("method"),
                              p.get("induction")), t)
        log.info("%s: %d task(s) to run; compiling/loading Numba code here first (%d tiny "
                 "task(s))", label, len(tasks), len(paths))
        tw = time.perf_counter()
        timings["warmup"] = sum(warm_up(t.scene, t.params) for t in paths.values())
        log.info("%s: warm-up %.1f s; starting %s", label, time.perf_counter() - tw,
                 f"on {scheduler}" if scheduler else "on the given client" if client
                 else f"{workers} local worker process(es)")
        if client is None:
            cluster, client = start_local_cluster(workers)
        local_workers = _processes(check_workers(client)) if cluster else []
        timings["startup"] = time.perf_counter() - t0 - timings["warmup"]
        link = _dashboard(client)
        if link:
            log.info("%s: dask dashboard %s", label, link)
        t1 = time.perf_counter()
        try:
            interrupted = _run_all(client, tasks, on_result, progress=progress, label=label,
                                   address=scheduler or getattr(client, "scheduler", None))
        finally:
            timings["run"] = time.perf_counter() - t1
    finally:
        _shutdown(client if own_client else None, cluster, local_workers)
    if interrupted:
        raise KeyboardInterrupt
    return timings


def _run_all(client, tasks, on_result, *, progress: bool, label: str, address) -> bool:
    """Submit every task and handle results as they arrive; True when stopped by Ctrl-C."""
    from distributed import as_completed
    futures = client.map(run_task, [t.scene for t in tasks], [t.params for t in tasks],
                         [t.key for t in tasks], key=[f"task-{t.key}" for t in tasks],
                         pure=False)
    by_future = dict(zip(futures, tasks))
    here = provenance.kernel_hash()
    foreign: set = set()
    handled: set = set()
    failed = 0
    tty = hasattr(sys.stderr, "isatty") and sys.stderr.isatty()

    def handle(fut, bar) -> None:
        nonlocal failed
        if fut.key in handled or fut.status not in ("finished", "error"):
            return  # cancelled: by a lost scheduler (checked below) or by another client
        try:
            result = (fut.result() if fut.status == "finished"
                      else _lost_result(fut.exception()))
        except Exception as exc:  # the result could not be fetched: the cluster went away
            raise lost(f"{type(exc).__name__}: {exc}") from None
        handled.add(fut.key)
        prov = result.get("provenance") or {}
        if prov and prov.get("kernel_hash") != here and prov.get("host") not in foreign:
            foreign.add(prov.get("host"))
            log.warning("%s: worker %s:%s ran other kernel code (%s; this process %s): its "
                        "records count as stale; install the same package version on every "
                        "node", label, prov.get("host"), prov.get("pid"),
                        prov.get("kernel_hash"), here)
        on_result(by_future[fut], result)
        failed += result.get("status") == "failed"
        bar.set_postfix_str(f"{failed} failed", refresh=False)
        bar.update(1)
        fut.release()

    def lost(why: str = "") -> ExecutionError:
        return ExecutionError(f"lost the connection to the dask scheduler at {address} "
                              f"({why or 'client ' + client.status}); every finished task is "
                              "stored: rerun to compute the rest")

    try:
        with _SigintStops() as sigint, _progress_bar(len(tasks), label, progress) as bar:
            ac = as_completed(futures, loop=client.loop)
            last = lost_since = time.monotonic()
            while not ac.is_empty() and not sigint.stop.is_set():
                batch = ac.next_batch(block=False)
                for fut in batch:
                    handle(fut, bar)
                now = time.monotonic()
                if client.status == "running":
                    lost_since = now
                elif client.status in ("closed", "failed") or now - lost_since > \
                        LOST_SCHEDULER_AFTER:
                    raise lost()
                if batch:
                    last = now
                    continue
                sigint.stop.wait(0.1)
                if now - last > (1.0 if tty else HEARTBEAT):
                    bar.refresh()
                    last = now
            if sigint.stop.is_set():
                # results that arrived with the interrupt are finished work: keep them, and
                # start nothing more meanwhile
                arrived = [f for f in futures if f.status == "finished"]
                with contextlib.suppress(Exception):
                    client.cancel([f for f in futures if not f.done()])
                for fut in arrived:
                    handle(fut, bar)
                return True
        missing = len(tasks) - len(handled)
        if missing:
            if client.status != "running":
                raise lost()
            raise ExecutionError(f"{missing} task(s) were cancelled on the dask cluster (by "
                                 "another client?); every finished task is stored: rerun to "
                                 "compute the rest")
        return False
    finally:
        with contextlib.suppress(Exception):  # a client we do not own keeps running
            client.cancel([f for f in futures if not f.done()])


def _processes(provenance: dict) -> list:
    """psutil handles of the worker processes (they remember each process's start time, so a
    reused pid is never mistaken for a worker)."""
    import psutil
    out = []
    for p in provenance.values():
        with contextlib.suppress(psutil.Error):
            out.append(psutil.Process(p["pid"]))
    return out


def _shutdown(client, cluster, workers=()) -> None:
    """Close our client and local cluster quickly. A worker busy in compiled code cannot answer
    a polite close, so once the cluster is closing (its nannies restart nothing) a worker that
    is still there is killed: its task is abandoned, and the next run computes it. A second
    Ctrl-C meanwhile skips the rest."""
    import psutil

    def close_cluster():
        with contextlib.suppress(Exception):
            cluster.close(timeout=10)
    with contextlib.suppress(KeyboardInterrupt):
        with contextlib.suppress(Exception):
            if client is not None:
                client.close(timeout=2)
        if cluster is None:
            return
        closer = threading.Thread(target=close_cluster, name="close-local-cluster", daemon=True)
        closer.start()
        closer.join(0.5)
        if closer.is_alive():
            for proc in workers:
                with contextlib.suppress(psutil.Error):
                    if proc.is_running():
                        proc.kill()
        closer.join(10)
