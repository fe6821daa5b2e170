"""Command line: ``python -m pipeline {campaign,status,report,figure,bench} ...``.

    python -m pipeline campaign FILE [--workers N] [--scheduler ADDRESS] [--force]
    python -m pipeline status FILE
    python -m pipeline report NAME
    python -m pipeline figure NAME|all
    python -m pipeline bench [--json PATH]

Every subcommand takes ``--results DIR`` (default: $ELECTROSTRICTION_RESULTS, else
``results/`` of the project root above the current directory, else ``./results``).
Exit status: 0 on success; 2 for a refused campaign or bad arguments (nothing written);
1 when tasks failed or the requested data does not exist.
"""
from __future__ import annotations

import argparse
import sys

from .errors import CampaignError, CampaignInterrupted


def _add_results(p):
    p.add_argument("--results", metavar="DIR", default=None,
                   help="results directory (default: $ELECTROSTRICTION_RESULTS or "
                        "<project>/results)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m pipeline",
        description="Electrostriction campaigns: run sweeps, inspect the store, make figures.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    from .campaign import SCENE_NAMES, schema_table
    p = sub.add_parser("campaign", help="run a campaign file (only the missing tasks)",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Validate a campaign file, run its missing tasks on dask and "
                                   "assemble results/<name>.nc. Bare names resolve in "
                                   "campaigns/.",
                       epilog="campaign file keys: name, scene (" + ", ".join(SCENE_NAMES)
                              + "), description, grid (lists or {start, stop, num} or "
                                "{start, stop, step}), params, seeds\n\nparameters "
                                "(default, SI units):\n" + schema_table())
    p.add_argument("file", help="campaign YAML file, e.g. quickstart.yaml")
    p.add_argument("--workers", type=int, default=2, metavar="N",
                   help="local worker processes, one thread each (default 2)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on an existing dask cluster, e.g. tcp://127.0.0.1:8786")
    p.add_argument("--force", action="store_true", help="recompute tasks already stored")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_results(p)

    p = sub.add_parser("status", help="done/missing/failed counts of a campaign",
                       description="Count the campaign's tasks that are done, failed, missing "
                                   "or corrupt in the store (nothing is run).")
    p.add_argument("file", help="campaign YAML file")
    _add_results(p)

    p = sub.add_parser("report", help="table of a campaign's cube",
                       description="Print results/<NAME>.nc as a table: coordinates, status, "
                                   "result, error and run time per task.")
    p.add_argument("name", help="campaign name (the cube results/<NAME>.nc)")
    p.add_argument("--max-rows", type=int, default=None, metavar="N")
    _add_results(p)

    p = sub.add_parser("figure", help="make a paper figure from stored data",
                       description="Make figure NAME (or all) from the stored cubes only "
                                   "(pipeline.figures).")
    p.add_argument("name", help="figure name, or 'all'")
    _add_results(p)

    p = sub.add_parser("compare", help="the comparison with the paper, from stored cubes",
                       description="Derive the paper's quoted numbers from the stored fig6, "
                                   "fig8, fig9, fig10, fig11 and paper-scale cubes; print the "
                                   "table and write results/comparison.md and .json.")
    _add_results(p)

    p = sub.add_parser("bench", help="force-field speed and accuracy benchmark",
                       description="Run pipeline.bench (Engineer E); options are passed on.",
                       add_help=False)
    p.add_argument("bench_args", nargs="*",
                   help="arguments of pipeline.bench, e.g. --json PATH (try bench --help)")
    return parser


def _err(msg: str) -> None:
    print(f"error: {msg}", file=sys.stderr)


def _bench(argv) -> int:
    try:
        from . import bench
    except ImportError as exc:
        _err(f"the benchmark is not available yet: pipeline/bench.py (Engineer E) "
             f"could not be imported ({exc})")
        return 1
    return int(bench.main(list(argv)) or 0)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "bench":
        # everything after `bench` belongs to pipeline.bench (its own argparse and --help)
        return _bench(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    from . import api
    try:
        if args.command == "campaign":
            if args.workers < 1:
                _err(f"--workers must be at least 1, got {args.workers}")
                return 2
            cube = api.run_campaign(args.file, workers=args.workers, scheduler=args.scheduler,
                                    force=args.force, results=args.results,
                                    progress=not args.quiet)
            status = cube["status"].values.ravel().tolist()
            n_failed = status.count("failed") + status.count("missing")
            from .store import Store
            print(f"{cube.attrs['campaign']}: {len(status)} tasks, "
                  f"{len(status) - n_failed} with results, {n_failed} failed/missing -> "
                  f"{Store(args.results).cube_path(cube.attrs['campaign'])}")
            n_stale = int(cube.attrs.get("n_stale_records", 0))
            if n_stale:
                _err(f"warning: {n_stale} record(s) were computed by other kernel code than the "
                     "current one (see `status`); --force recomputes them")
            return 1 if n_failed else 0
        if args.command == "compare":
            from . import compare
            return compare.main([] if args.results is None else ["--results", str(args.results)])
        if args.command == "status":
            counts = api.status(args.file, results=args.results)
            print(" ".join(f"{k} {v}" for k, v in counts.items()))
            last = api.last_run(args.file, results=args.results)
            if last is not None:
                note = ("" if last["state"] == "finished"
                        else " (still running, or killed: rerun to compute what is missing)")
                print(f"last run {last['run_id']}: {last['state']}{note}", file=sys.stderr)
            return 0
        if args.command == "report":
            from .report import table
            print(table(api.load(args.name, results=args.results), max_rows=args.max_rows))
            return 0
        if args.command == "figure":
            out = api.figure(args.name, results=args.results)
            for path in (out if isinstance(out, (list, tuple)) else [out] if out else []):
                print(path)
            return 0
        if args.command == "bench":
            return _bench(args.bench_args)
    except CampaignError as exc:
        _err(str(exc))
        return 2
    except CampaignInterrupted as exc:  # Ctrl-C: one line, the shell's code for SIGINT
        print(exc, file=sys.stderr)
        return 130
    except (FileNotFoundError, RuntimeError) as exc:
        _err(str(exc))
        return 1
    return 2
