"""Child processes of the bench that do not outlive it.

The LAMMPS side runs ``mpiexec`` (MPICH's Hydra), which starts ``hydra_pmi_proxy`` and every
rank each in a session of its own (measured: pid = pgid = sid for the proxy and both ranks), so
neither killing ``mpiexec`` (what ``subprocess.run`` does on an exception) nor killing its process
group reaches the ranks: they ran on at full CPU after the bench was interrupted. ``run`` takes a
snapshot of the child's whole process tree (by parent pid, from /proc) when it stops waiting for
any reason and ends every process of it: SIGTERM first (Hydra forwards it to its ranks), SIGKILL
to what is left after ``GRACE_SECONDS``. ``sigterm_raises`` turns SIGTERM into an exception in the
main thread so that a ``kill PID`` of the bench unwinds through ``run`` like Ctrl-C does. A
SIGKILL of the bench runs no code of it, so the ranks watch it themselves: ``exit_with``
(the LAMMPS driver's ``--watch PID``) ends a rank once the bench is gone.
"""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time

GRACE_SECONDS = 3.0  # after SIGTERM, before SIGKILL
WATCH_SECONDS = 0.5  # how often ``exit_with`` looks for the watched process


class Terminated(SystemExit):
    """SIGTERM (or SIGHUP) received: exit status 128 + the signal number."""


def _stat(pid):
    """(parent pid, start time, state) of ``pid`` from /proc/PID/stat, or None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            s = fh.read()
    except OSError:
        return None
    f = s[s.rindex(")") + 2:].split()  # after the command name, which may hold spaces
    return int(f[1]), f[19], f[0]


def descendants(pid):
    """[(pid, start time)] of every live process below ``pid`` (Linux /proc; [] elsewhere).
    The start time tells a process from a later one with the same pid."""
    try:
        names = os.listdir("/proc")
    except OSError:
        return []
    kids = {}
    for d in names:
        st = _stat(d) if d.isdigit() else None
        if st is not None:
            kids.setdefault(st[0], []).append((int(d), st[1]))
    out, todo = [], [pid]
    while todo:
        for k in kids.get(todo.pop(), []):
            out.append(k)
            todo.append(k[0])
    return out


def _alive(pid, start):
    st = _stat(pid)
    return st is not None and st[1] == start and st[2] != "Z"


def _signal_all(procs, sig):
    for pid, start in procs:
        if _alive(pid, start):
            with contextlib.suppress(OSError):
                os.kill(pid, sig)


def end_tree(proc: subprocess.Popen, grace=None):
    """End ``proc`` and every process below it: SIGTERM, then SIGKILL after ``grace`` seconds
    (default GRACE_SECONDS) to those still there; ``proc`` reaped."""
    grace = GRACE_SECONDS if grace is None else grace
    tree = descendants(proc.pid)
    if proc.poll() is None:
        with contextlib.suppress(OSError):
            proc.terminate()
    _signal_all(tree, signal.SIGTERM)
    deadline = time.monotonic() + grace
    while time.monotonic() < deadline and (proc.poll() is None or any(_alive(*p) for p in tree)):
        time.sleep(0.05)
    if proc.poll() is None:
        proc.kill()
    _signal_all(tree, signal.SIGKILL)
    proc.wait()


def run(cmd, *, env=None, timeout=None):
    """``subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)`` whose child and
    its descendants are ended (``end_tree``) on any way out: a timeout (``TimeoutExpired``
    raised), KeyboardInterrupt, ``Terminated``, any other exception."""
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except BaseException:
        end_tree(proc)
        for pipe in (proc.stdout, proc.stderr):
            pipe.close()
        raise
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def exit_with(pid, *, interval=None, status=1):
    """End this process (``os._exit(status)``, no clean-up: the parent that would read its output
    is gone) once process ``pid`` has ended, checked every ``interval`` seconds (default
    WATCH_SECONDS) by a daemon thread, which is returned; at once if ``pid`` is gone already.
    Start time and state come from /proc, so a later process given the same pid does not count
    as the watched one. Runs while the main thread is in LAMMPS: its Python module calls the
    library through ctypes, which releases the GIL."""
    interval = WATCH_SECONDS if interval is None else interval
    st = _stat(pid)
    if st is None or st[2] == "Z":
        os._exit(status)

    def watch():
        while _alive(pid, st[1]):
            time.sleep(interval)
        os._exit(status)

    t = threading.Thread(target=watch, name=f"exit-with-{pid}", daemon=True)
    t.start()
    return t


def _raise(signum, frame):
    raise Terminated(128 + signum)


@contextlib.contextmanager
def sigterm_raises():
    """Within the block, SIGTERM and SIGHUP raise ``Terminated`` in the main thread (Python's
    default ends the process without unwinding, so no ``finally`` would end the children); the
    previous handlers restored after it. Off the main thread, nothing is changed."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _raise) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
