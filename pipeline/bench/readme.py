"""The README's performance table, generated from one ``python -m pipeline bench --json`` run.

    python -m pipeline.bench.readme BENCH.json > table.md

Markdown: a header line with the run's date, machine, code revision, LAMMPS version and the load
averages at its end, then one row per (system, target, threads) of the main table: our median
ms, our measured error, LAMMPS's median ms and error on as many MPI ranks, and LAMMPS / ours
(median of the interleaved rounds' ratios) and, on 1 thread / 1 rank, the ratio of CPU times
(robust to other load on a shared machine); then where our time goes per row on the first
thread count, and the CPU each thread spent per evaluation on more threads. Nothing is typed by
hand: every number is read from the JSON.
"""
from __future__ import annotations

import argparse
import json
import sys

STAGE_ORDER = ("real-space pairs", "spreading", "FFTs", "influence", "gathering", "cell sort", "other")


def _fmt(x, spec):
    return "n/a" if x is None else format(x, spec)


def table(run: dict) -> str:
    """Markdown text of the main table of one bench run (the JSON's dict)."""
    meta = run.get("meta", {})
    rows = [r for r in run.get("records", []) if r.get("engine") == "pme" and "stages_ms" in r]
    if not rows:
        raise ValueError("the run has no main-table records (run `python -m pipeline bench "
                         "--json PATH` with the main part)")
    rev = meta.get("revision", {})
    m = meta.get("machine", {})
    out = [f"Measured {meta.get('date', '?')} on {m.get('node', '?')} ({m.get('processor', '?')}, "
           f"{m.get('cpus', '?')} cpus), revision {rev.get('revision', '?')}, LAMMPS "
           f"{meta.get('lammps') or 'not timed'} (pppm/dipole order 7, settings scanned for the "
           f"fastest within the target), load averages at the end {meta.get('load_end')}; "
           f"`python -m pipeline bench --json` ({_fmt(meta.get('seconds'), '.0f')} s).", "",
           "| system | target | threads / ranks | ours ms | ours error | LAMMPS ms | LAMMPS error "
           "| LAMMPS / ours | CPU ratio (1 thread) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lm = r.get("lammps") or {}
        out.append(f"| {r['system']} (N = {r.get('n', '?')}) | {r['target']:.0e} | {r['threads']} "
                   f"| {r['median_ms']:.2f} | {r['error']:.2e} | {_fmt(lm.get('median_ms'), '.2f')} "
                   f"| {_fmt(lm.get('error'), '.2e')} | {_fmt(r.get('ratio'), '.2f')} "
                   f"| {_fmt(r.get('cpu_ratio'), '.2f')} |")
    staged = [r for r in rows if r.get("stages_ms")]
    if staged:
        out += ["", "Where our time goes (ms, stage by stage, "
                f"{staged[0]['threads']} thread):", "",
                "| system | target | total | " + " | ".join(STAGE_ORDER) + " |",
                "|---|---|---|" + "---|" * len(STAGE_ORDER)]
        for r in staged:
            s = r["stages_ms"]
            out.append(f"| {r['system']} | {r['target']:.0e} | {s['total']:.2f} | "
                       + " | ".join(_fmt(s.get(k), '.2f') for k in STAGE_ORDER) + " |")
    out += _thread_table(rows)
    return "\n".join(out) + "\n"


def _thread_table(rows):
    """Lines of the per-thread CPU table of the rows on >= 2 threads (``thread_cpu``), with the
    1-thread row's CPU over the busiest thread's: the thread scaling a quiet machine can reach."""
    multi = [r for r in rows if r.get("thread_cpu")]
    if not multi:
        return []
    one = {(r["system"], r["target"]): r for r in rows if r["threads"] == 1}
    out = ["", "CPU per thread on more threads (ms per evaluation; on a shared machine the wall "
           "times above include waits for a core, the busiest thread's CPU does not):", "",
           "| system | target | threads | way | CPU per thread | run-queue wait | "
           "1-thread CPU / busiest thread |", "|---|---|---|---|---|---|---|"]
    for r in multi:
        tc = r["thread_cpu"]
        base = (one.get((r["system"], r["target"])) or {}).get("settings", {}).get("cpu_ms")
        bound = base / tc["cpu_ms"][0] if base and tc["cpu_ms"] else None
        out.append(f"| {r['system']} | {r['target']:.0e} | {r['threads']} | {tc['way']} | "
                   + ", ".join(f"{c:.2f}" for c in tc["cpu_ms"])
                   + f" | {_fmt(tc.get('runqueue_wait_ms'), '.2f')} | {_fmt(bound, '.2f')} |")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.bench.readme",
                                 description="README performance table from a bench run's JSON")
    ap.add_argument("json", help="the file written by `python -m pipeline bench --json PATH`")
    a = ap.parse_args(argv)
    with open(a.json) as fh:
        run = json.load(fh)
    try:
        sys.stdout.write(table(run))
    except ValueError as exc:
        print(f"error: {a.json}: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
