"""The dask cluster a run uses: a local one behind temporary TLS credentials, or an existing
scheduler; its workers' code checked; closed quickly even when a worker is busy in compiled
code."""
from __future__ import annotations

import concurrent.futures
import contextlib
import logging
import signal
import socket
import threading

from pipeline.errors import ExecutionError
from pipeline.execute.guard import GUARD_ADVICE
from pipeline.execute.logs import dask_log_level
from pipeline.store import provenance
from pipeline.store.provenance import worker_provenance

__all__ = ["WORKER_ENV", "CONNECT_TIMEOUT", "start_local_cluster", "connect", "check_workers",
           "dashboard", "processes", "shutdown"]

log = logging.getLogger("pipeline.execute")

WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "OPENBLAS_NUM_THREADS": "1"}

WORKER_CONFIG = {"distributed.worker.profile.enabled": False}
"""Dask settings of local workers (the nanny hands the parent's config to them): dask's sampling
profiler (every 10 ms) took 3.0 s of a 40 s md task's CPU (fig5, 1-worker cluster), and nobody
reads its profiles here."""

CONNECT_TIMEOUT = 10.0
"""Seconds to wait for an external scheduler (a refused connection fails at once)."""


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
    import dask
    from distributed import Client, LocalCluster
    from distributed.security import Security
    try:
        with _sigint_ignored(), dask.config.set(WORKER_CONFIG):
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                   security=Security.temporary(), env=dict(WORKER_ENV),
                                   silence_logs=dask_log_level())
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


def dashboard(client) -> str | None:
    try:
        import bokeh  # noqa: F401  (the dashboard needs it)
    except ImportError:
        return None
    with contextlib.suppress(Exception):
        return client.dashboard_link
    return None


def processes(provenance: dict) -> list:
    """psutil handles of the worker processes (they remember each process's start time, so a
    reused pid is never mistaken for a worker)."""
    import psutil
    out = []
    for p in provenance.values():
        with contextlib.suppress(psutil.Error):
            out.append(psutil.Process(p["pid"]))
    return out


def shutdown(client, cluster, workers=()) -> None:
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
