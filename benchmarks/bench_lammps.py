"""LAMMPS side of the force-field benchmark, run under MPI by ``bench_forcefield.py`` (a script).

    mpiexec -n RANKS python benchmarks/bench_lammps.py --system SYS.npz --target 1e-4 --out OUT.json

SYS.npz holds ``positions`` (N, 3), ``box`` (3,) and the converged reference ``forces`` (N, 3) of
unit z-dipoles in reduced units (prefactor 1, LAMMPS ``units lj``, where the dipole-dipole energy
is the same mu_i mu_j (1 - 3 cos^2) / r^3). Engine: pair lj/cut/dipole/long with zero LJ and
kspace pppm/dipole, order 7 (the anchors' settings). LAMMPS's ``accuracy`` keyword and the
real-space cut-off do not map onto the measured RMS force error, so the driver scans both, keeps
the settings whose measured error (RMS |dF| / RMS |F| against the reference) is within the
target, and times them: ms per step of ``run`` with no integrator (positions fixed, no neighbour
rebuild) and ``thermo 1`` on pe and press, i.e. energy + forces + virial every step, as ours.
"MPI ranks" are LAMMPS's threads here: the dipole styles have no OpenMP variant.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

# scanned settings: real-space cut-off [lattice constants] x LAMMPS accuracy = target x factor.
# First scans (BCC/BCT N = 1024): measured errors 0.2-0.7 x the requested accuracy, the fastest
# passing settings at cut-off 3 (1e-4) and 4 (1e-6) with factor 5, so the grid reaches past both
CUTOFFS = (3.0, 3.5, 4.0, 4.5)
ACCURACY_FACTORS = (2.0, 3.0, 5.0, 8.0, 12.0)
TIMED_CANDIDATES = 4  # with --candidates: the first few (fastest of an earlier scan) are re-timed
ORDER = 7


def make(lammps, pos, box, cutoff, accuracy):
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


def forces(lmp, n):
    return np.array(lmp.gather_atoms("f", 1, 3), dtype=float).reshape(n, 3)  # by atom id


def ms_per_step(lmp, steps, repeats):
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        lmp.command(f"run {steps} pre no post no")
        out.append(1e3 * (time.perf_counter() - t0) / steps)
    return out


def rms_error(lmp, ref):
    n = len(ref)
    scale = np.sqrt(np.mean(np.sum(ref**2, axis=1)))
    return float(np.sqrt(np.mean(np.sum((forces(lmp, n) - ref) ** 2, axis=1))) / scale)


def scan(lammps, pos, box, ref, target):
    """Every (cut-off, accuracy) of the grid with its measured error; those within the target get a
    short timing. One rank only: the pick from these timings must not differ between ranks."""
    tried, passing = [], []
    for rc in CUTOFFS:
        for f in ACCURACY_FACTORS:
            lmp = make(lammps, pos, box, rc, target * f)
            if lmp.extract_setting("world_size") != 1:
                raise SystemExit("bench_lammps: the scan runs on one rank; pass --candidates for more")
            rec = {"cutoff": rc, "accuracy": target * f, "error": rms_error(lmp, ref)}
            if rec["error"] <= target:
                rec["ms_short"] = float(np.min(ms_per_step(lmp, 3, 2)))
                passing.append(rec)
            tried.append(rec)
            lmp.close()
    passing.sort(key=lambda r: r["ms_short"])
    return tried, passing


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--system", required=True)
    ap.add_argument("--target", type=float, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--candidates", help="JSON list of {cutoff, accuracy, error} from an earlier "
                    "scan (errors do not depend on the rank count): re-time these instead of scanning")
    a = ap.parse_args(argv)
    from lammps import lammps

    d = np.load(a.system)
    pos, box, ref = d["positions"], d["box"], d["forces"]
    result = {"n": len(pos), "target": a.target}
    if a.candidates:
        with open(a.candidates) as fh:
            cands = json.load(fh)[:TIMED_CANDIDATES]
    else:
        tried, passing = scan(lammps, pos, box, ref, a.target)
        result.update(tried=tried, passing=passing)
        cands = passing[:1]
    # full timing of each candidate, the same sequence of runs on every rank
    timed, rank = [], 0
    for c in cands:
        lmp = make(lammps, pos, box, c["cutoff"], c["accuracy"])
        lmp.command(f"run {a.steps} pre no post no")  # warm-up
        ts = ms_per_step(lmp, a.steps, a.repeats)
        timed.append({"cutoff": c["cutoff"], "accuracy": c["accuracy"], "error": c["error"],
                      "median_ms": float(np.median(ts)), "min_ms": float(np.min(ts)),
                      "max_ms": float(np.max(ts))})
        rank = lmp.extract_setting("world_rank")
        result["ranks"] = int(lmp.extract_setting("world_size"))
        lmp.close()
    best = min(timed, key=lambda r: r["median_ms"]) if timed else None  # rank 0's times are reported
    result.update(timed=timed, best=best)
    if best is not None:
        result.update({k: best[k] for k in ("median_ms", "min_ms", "max_ms", "error")})
    if rank == 0:
        with open(a.out, "w") as fh:
            json.dump(result, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
