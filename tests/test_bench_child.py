"""The bench's child processes end with it: an interrupted or killed bench leaves no LAMMPS
(mpiexec and its ranks, each rank in a session of its own under MPICH's Hydra) running."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.bench import child

ROOT = Path(__file__).resolve().parent.parent

# stands in for mpiexec: deaf to SIGINT and SIGTERM, with a "rank" in a session of its own that
# is deaf too (so only the SIGKILL of the whole tree ends them); each writes its pid when ready
FAKE_MPIEXEC = f"""#!{sys.executable}
import os, signal, subprocess, sys, time
DEAF = "import signal; signal.signal(signal.SIGTERM, signal.SIG_IGN); signal.signal(signal.SIGINT, signal.SIG_IGN)"
exec(DEAF)
d = os.environ["FAKE_DIR"]
rank = subprocess.Popen([sys.executable, "-c", DEAF + "; import os, time; "
                         "open(os.path.join({{d!r}}, 'rank'), 'w').write(str(os.getpid())); time.sleep(600)"
                         .format(d=d)], start_new_session=True)
while not os.path.exists(os.path.join(d, "rank")):
    time.sleep(0.02)
open(os.path.join(d, "mpiexec"), "w").write(str(os.getpid()))
time.sleep(600)
"""

# the bench's side of it: LammpsSide.scan (child.run under the hood) inside sigterm_raises, as
# forcefield.main runs it
BENCH = """
import signal, sys
# a shell starts background jobs with SIGINT ignored, and children inherit that: give the bench
# the handler an interactive start has (Python installs it only where SIGINT was not ignored)
signal.signal(signal.SIGINT, signal.default_int_handler)
import numpy as np
from pipeline.bench import child, lammps
lammps._mpiexec = lambda: sys.argv[1]
pos = np.zeros((2, 3)); pos[1] = 0.5
with child.sigterm_raises():
    lammps.LammpsSide("fake", cache=sys.argv[2]).scan("two", pos, np.ones(3), pos, 1e-4)
"""


def _gone(pid):
    """True if ``pid`` has ended (a zombie waiting for a reaper counts as ended)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def _wait_for(cond, seconds):
    deadline = time.monotonic() + seconds
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.05)
    return cond()


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="process tree from Linux /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_bench_ends_mpiexec_and_its_ranks(tmp_path, sig):
    fake = tmp_path / "mpiexec"
    fake.write_text(FAKE_MPIEXEC)
    fake.chmod(0o755)
    d = tmp_path / "pids"
    d.mkdir()
    env = {**os.environ, "FAKE_DIR": str(d),
           "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    bench = subprocess.Popen([sys.executable, "-c", BENCH, str(fake), str(tmp_path / "c.json")],
                             env=env, stderr=subprocess.PIPE, text=True)
    pids = []
    try:
        assert _wait_for(lambda: (d / "mpiexec").exists() and (d / "rank").exists(), 60), \
            bench.stderr.read() if bench.poll() is not None else "fake mpiexec did not start"
        pids = [int((d / n).read_text()) for n in ("mpiexec", "rank")]
        time.sleep(0.2)
        assert not any(_gone(p) for p in pids)  # both running, signals ignored
        bench.send_signal(sig)
        assert bench.wait(timeout=60) != 0
        assert _wait_for(lambda: all(_gone(p) for p in pids), 10), \
            f"left running: {[p for p in pids if not _gone(p)]}"
    finally:
        for p in pids:
            if not _gone(p):
                os.kill(p, signal.SIGKILL)
        if bench.poll() is None:
            bench.kill()
        bench.wait()


def test_run_ends_the_tree_on_a_timeout_and_returns_output_otherwise(tmp_path):
    done = child.run([sys.executable, "-c", "import sys; print('out'); print('err', file=sys.stderr)"])
    assert (done.returncode, done.stdout, done.stderr) == (0, "out\n", "err\n")
    f = tmp_path / "grandchild"
    code = ("import subprocess, sys, time; g = subprocess.Popen([sys.executable, '-c', "
            "'import time; time.sleep(600)'], start_new_session=True); "
            f"open({str(f)!r}, 'w').write(str(g.pid)); time.sleep(600)")
    with pytest.raises(subprocess.TimeoutExpired):
        child.run([sys.executable, "-c", code], timeout=5)
    g = int(f.read_text())
    try:
        assert _wait_for(lambda: _gone(g), 10)
    finally:
        if not _gone(g):
            os.kill(g, signal.SIGKILL)


# a bench killed by SIGKILL runs no handler: the rank (in a session of its own, deaf to SIGTERM,
# as under Hydra) must notice by itself, through child.exit_with(bench pid)
KILLED_BENCH = """
import os, subprocess, sys, time
rank = subprocess.Popen([sys.executable, "-c",
    "import signal, sys, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
    "from pipeline.bench import child; child.exit_with(int(sys.argv[1]), interval=0.1); "
    "open(sys.argv[2], 'w').write('ready'); time.sleep(600)", str(os.getpid()), sys.argv[1]],
    start_new_session=True)
open(sys.argv[2], "w").write(str(rank.pid))
time.sleep(600)
"""


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="process states from Linux /proc")
def test_a_rank_watching_the_bench_ends_when_the_bench_is_killed(tmp_path):
    ready, pid_file = tmp_path / "ready", tmp_path / "rank"
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    bench = subprocess.Popen([sys.executable, "-c", KILLED_BENCH, str(ready), str(pid_file)], env=env)
    rank = None
    try:
        assert _wait_for(lambda: ready.exists() and pid_file.exists(), 60)
        rank = int(pid_file.read_text())
        time.sleep(0.3)
        assert not _gone(rank)  # the watch does not end a rank whose bench runs
        bench.kill()
        bench.wait()
        assert _wait_for(lambda: _gone(rank), 10), "the rank outlived the SIGKILLed bench"
    finally:
        if rank is not None and not _gone(rank):
            os.kill(rank, signal.SIGKILL)
        if bench.poll() is None:
            bench.kill()
        bench.wait()


def test_the_lammps_side_tells_its_ranks_to_watch_the_bench(monkeypatch, tmp_path):
    from pipeline.bench import lammps
    seen = []

    def fake_run(cmd, env=None, timeout=None):
        seen.append(cmd)
        out = cmd[cmd.index("--out") + 1]
        with open(out, "w") as fh:
            fh.write('{"tried": [], "passing": []}')
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setattr(child, "run", fake_run)
    monkeypatch.setattr(lammps, "_mpiexec", lambda: "mpiexec")
    pos = np.zeros((2, 3))
    lammps.LammpsSide("fake", cache=tmp_path / "c.json").scan("two", pos, np.ones(3), pos, 1e-4)
    (cmd,) = seen
    assert cmd[cmd.index("--watch") + 1] == str(os.getpid())
