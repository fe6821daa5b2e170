"""LAMMPS pppm/dipole timed on the benchmark's systems: the MPI driver and the side that calls it.

Driver (run under MPI by ``LammpsSide``; a module of the installed package, no clone needed):

    mpiexec -n RANKS python -m pipeline.bench.lammps --system SYS.npz --target 1e-4 --out OUT.json
        [--scan | --settings SETTINGS.json] [--repeats R] [--watch PID]

SYS.npz holds ``positions`` (N, 3), ``box`` (3,) and the converged reference ``forces`` (N, 3) of
unit z-dipoles in reduced units (prefactor 1, LAMMPS ``units lj``, where the dipole-dipole energy
is the same mu_i mu_j (1 - 3 cos^2) / r^3). Engine: pair lj/cut/dipole/long with zero LJ and
kspace pppm/dipole, order 7. LAMMPS's ``accuracy`` keyword and the real-space cut-off do not map
onto the measured RMS force error, so ``--scan`` (one rank) measures every setting of the grid
and gives the passing ones a short timing; a timing run (``--settings``: a JSON list of
{cutoff, accuracy, steps}) reports for each setting ms per step of ``run`` with no integrator (positions fixed, no neighbour rebuild) and ``thermo 1``
on pe and press: energy + forces + virial every step, as ours. "MPI ranks" are LAMMPS's threads
here: the dipole styles have no OpenMP variant.

The scan is the expensive part (13 min for BCC N = 1024 at 1e-6, longer for N = 8192), so
``LammpsSide`` caches it per system, target and LAMMPS version in a JSON file (default
``~/.cache/electrostriction/lammps-scans.json``, ``$XDG_CACHE_HOME`` honoured; ``--lammps-cache``
sets it): a later bench run only re-times the cached fastest settings, interleaved with ours. The
package ships the scans of this project's machine (``SHIPPED``, same keys): which settings meet
the target is a property of the LAMMPS version and the system, so a fresh machine with that
version starts from them; the timing run measures each setting's error again, and if none of the
shipped candidates meets the target here the scan is run after all.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import child

ORDER = 7
# scanned settings: real-space cut-off [lattice constants, a = 1] x LAMMPS accuracy = target x
# factor. First scans (BCC/BCT N = 1024): measured errors 0.2-0.7 x the requested accuracy and
# not monotonic in either; the fastest passing settings at cut-off 3-3.5 (1e-4) and 4 (1e-6)
CUTOFFS = (2.5, 3.0, 3.25, 3.5, 3.75, 4.0, 4.5)
ACCURACY_FACTORS = (2.0, 3.0, 5.0, 8.0, 12.0)
PICK_CANDIDATES = 3   # fastest passing settings of the 1-rank scan timed on each rank count
SHIPPED = Path(__file__).with_name("lammps_scans.json")  # scans shipped with the package
REPEAT_SECONDS = 0.3  # steps per timed repeat: about this long


# --------------------------------------------------------------------------------------------
# driver (inside the MPI job)
def _make(lammps, pos, box, cutoff, accuracy):
    lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    for c in ("units lj", "atom_style hybrid sphere dipole", "boundary p p p", "atom_modify map array",
              f"region box block 0 {box[0]} 0 {box[1]} 0 {box[2]}", "create_box 1 box"):
        lmp.command(c)
    n = len(pos)
    lmp.create_atoms(n, list(range(1, n + 1)), [1] * n, np.mod(pos, box).ravel().tolist())
    for c in ("set group all dipole 0 0 1", "set group all diameter 1.0", "mass * 1.0",
              f"pair_style lj/cut/dipole/long {cutoff} {cutoff}", "pair_coeff * * 0.0 1.0",
              f"kspace_style pppm/dipole {accuracy}", f"kspace_modify order {ORDER}",
              "neighbor 0.3 bin", "neigh_modify every 1 delay 0 check yes",
              "thermo_style custom step pe press", "thermo 1", "run 0"):
        lmp.command(c)
    return lmp


def _ms_per_step(lmp, steps, repeats, cpu=None):
    """Wall ms per step of each repeat; the rank's CPU ms per step appended to ``cpu``."""
    out = []
    for _ in range(repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        lmp.command(f"run {steps} pre no post no")
        out.append(1e3 * (time.perf_counter() - t0) / steps)
        if cpu is not None:
            cpu.append(1e3 * (time.process_time() - c0) / steps)
    return out


def _rms_error(lmp, ref):
    n = len(ref)
    f = np.array(lmp.gather_atoms("f", 1, 3), dtype=float).reshape(n, 3)  # by atom id
    scale = np.sqrt(np.mean(np.sum(ref**2, axis=1)))
    return float(np.sqrt(np.mean(np.sum((f - ref) ** 2, axis=1))) / scale)


def _scan(lammps, pos, box, ref, target):
    """Every (cut-off, accuracy) of the grid with its measured error; those within the target get
    a short timing (min of 2 x 3 steps), fastest first. One rank only."""
    tried = []
    for rc in CUTOFFS:
        for f in ACCURACY_FACTORS:
            lmp = _make(lammps, pos, box, rc, target * f)
            if lmp.extract_setting("world_size") != 1:
                raise SystemExit("pipeline.bench.lammps: --scan runs on one rank")
            rec = {"cutoff": rc, "accuracy": target * f, "error": _rms_error(lmp, ref)}
            if rec["error"] <= target:
                rec["ms_short"] = float(np.min(_ms_per_step(lmp, 3, 2)))
            tried.append(rec)
            lmp.close()
    passing = sorted((r for r in tried if "ms_short" in r), key=lambda r: r["ms_short"])
    return {"tried": tried, "passing": passing}


def driver_main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.bench.lammps",
                                 description="LAMMPS pppm/dipole side of the force-field benchmark")
    ap.add_argument("--system", required=True)
    ap.add_argument("--target", type=float, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--scan", action="store_true", help="scan the settings grid (one rank)")
    ap.add_argument("--settings", help="JSON list of {cutoff, accuracy, steps} to time")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--watch", type=int, metavar="PID",
                    help="end this rank once process PID (the bench) has ended")
    a = ap.parse_args(argv)
    if a.watch is not None:
        child.exit_with(a.watch)
    from lammps import lammps

    d = np.load(a.system)
    pos, box, ref = d["positions"], d["box"], d["forces"]
    rank = 0
    if a.scan:
        result = _scan(lammps, pos, box, ref, a.target)
    else:
        with open(a.settings) as fh:
            settings = json.load(fh)
        result = []
        for st in settings:  # the same sequence of runs on every rank
            lmp = _make(lammps, pos, box, st["cutoff"], st["accuracy"])
            lmp.command(f"run {st['steps']} pre no post no")  # warm-up
            cpu = []
            ts = _ms_per_step(lmp, st["steps"], a.repeats, cpu)
            result.append({**st, "error": _rms_error(lmp, ref), "ms": ts, "cpu_ms": cpu,
                           "ranks": int(lmp.extract_setting("world_size"))})
            rank = lmp.extract_setting("world_rank")
            lmp.close()
    if rank == 0:
        with open(a.out, "w") as fh:
            json.dump(result, fh, indent=1)
    return 0


# --------------------------------------------------------------------------------------------
# the side that calls the driver
def _env():
    """Environment of the MPI job: the PyPI ``lammps[mpi]`` wheel needs the interpreter's lib
    folder (libmpi) on LD_LIBRARY_PATH; one OpenMP thread per rank; this process's ``pipeline``
    package first on PYTHONPATH (the driver is ``python -m pipeline.bench.lammps``)."""
    import pipeline
    env = dict(os.environ)
    root = str(Path(pipeline.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    lib = os.path.join(sys.prefix, "lib")
    env["LD_LIBRARY_PATH"] = lib + (os.pathsep + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH") else "")
    env["OMP_NUM_THREADS"] = "1"
    return env


def _mpiexec():
    return shutil.which("mpiexec", path=os.path.dirname(sys.executable)) or shutil.which("mpiexec")


def probe() -> str | None:
    """The LAMMPS version (e.g. '20250722') if LAMMPS with pppm/dipole can be started under
    mpiexec here, else None."""
    import importlib.util
    if importlib.util.find_spec("lammps") is None or not _mpiexec():
        return None
    code = ("from lammps import lammps; l = lammps(cmdargs=['-log', 'none', '-screen', 'none']); "
            "print(l.version(), l.has_style('kspace', 'pppm/dipole')); l.close()")
    try:
        r = child.run([sys.executable, "-c", code], env=_env(), timeout=120)
    except (OSError, subprocess.SubprocessError):
        return None
    words = r.stdout.split()
    return words[0] if r.returncode == 0 and len(words) == 2 and words[1] == "True" else None


def default_cache() -> Path:
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(root) / "electrostriction" / "lammps-scans.json"


def _read(path):
    """The JSON object in ``path``, or {} if it is missing or unreadable."""
    try:
        with open(path) as fh:
            data = json.load(fh)
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


class LammpsSide:
    """LAMMPS on the benchmark's systems: scans cached in ``cache`` (JSON) per system, target and
    LAMMPS ``version``; ``rescan`` ignores cached entries (and replaces them)."""

    def __init__(self, version, *, cache=None, rescan=False):
        self.version = str(version)
        self.cache = Path(cache) if cache is not None else default_cache()
        self.rescan = bool(rescan)
        self.scans_run = 0

    def key(self, name, pos, box, target):
        h = hashlib.sha256(np.ascontiguousarray(pos).tobytes() + np.asarray(box, float).tobytes())
        grid = json.dumps([CUTOFFS, ACCURACY_FACTORS, ORDER])
        return (f"lammps {self.version} | {name} | N={len(pos)} | target={target:g} | "
                f"positions {h.hexdigest()[:16]} | grid {hashlib.sha256(grid.encode()).hexdigest()[:8]}")

    def _load(self):
        return _read(self.cache)

    def _store(self, key, value):
        data = self._load()
        data[key] = value
        self.cache.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.cache.parent, suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh, indent=1)
        os.replace(tmp, self.cache)

    def _run(self, pos, box, ref, target, ranks, extra, timeout=3600):
        with tempfile.TemporaryDirectory() as tmp:
            sysf, outf = os.path.join(tmp, "sys.npz"), os.path.join(tmp, "out.json")
            np.savez(sysf, positions=pos, box=box, forces=ref)
            cmd = [_mpiexec(), "-n", str(ranks), sys.executable, "-m", "pipeline.bench.lammps",
                   "--system", sysf, "--target", repr(float(target)), "--out", outf,
                   "--watch", str(os.getpid()), *extra]
            r = child.run(cmd, env=_env(), timeout=timeout)  # its MPI ranks end with it
            if r.returncode != 0 or not os.path.exists(outf):
                raise RuntimeError(f"LAMMPS driver failed (exit {r.returncode}): "
                                   f"{r.stderr.strip()[-400:]}")
            with open(outf) as fh:
                return json.load(fh)

    def scan(self, name, pos, box, ref, target, *, rescan=False):
        """(scan dict {'tried', 'passing'}, source): 'cache' (this machine's), 'shipped'
        (``SHIPPED``) or 'run now'; ``rescan`` (or the side's) runs it whatever is stored."""
        key = self.key(name, pos, box, target)
        if not (rescan or self.rescan):
            for source, data in (("cache", self._load()), ("shipped", _read(SHIPPED))):
                if key in data:
                    return data[key], source
        t0 = time.perf_counter()
        entry = self._run(pos, box, ref, target, 1, ["--scan"])
        entry["scan_seconds"] = time.perf_counter() - t0
        self.scans_run += 1
        self._store(key, entry)
        return entry, "run now"

    def time(self, pos, box, ref, target, settings, ranks, repeats):
        """[{cutoff, accuracy, steps, error, ms (list of ``repeats`` ms per step), ranks}] of the
        settings (scan entries) on ``ranks`` MPI ranks, one MPI job."""
        todo = [{"cutoff": s["cutoff"], "accuracy": s["accuracy"],
                 "steps": int(np.clip(round(1e3 * REPEAT_SECONDS / max(s["ms_short"], 1e-3)), 2, 50))}
                for s in settings]
        with tempfile.TemporaryDirectory() as tmp:
            f = os.path.join(tmp, "settings.json")
            with open(f, "w") as fh:
                json.dump(todo, fh)
            return self._run(pos, box, ref, target, ranks, ["--settings", f, "--repeats", str(repeats)])


if __name__ == "__main__":
    raise SystemExit(driver_main())
