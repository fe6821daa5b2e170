"""Command line: ``python -m pipeline {campaign,status,report,figure,compare,bench} ...``.

    python -m pipeline campaign FILE [--workers N] [--scheduler ADDRESS] [--force]
    python -m pipeline status FILE
    python -m pipeline report NAME [--status S[,S]] [--format text|csv|markdown]
    python -m pipeline figure NAME|all
    python -m pipeline bench [--json PATH]
    python -m pipeline --version

Every subcommand takes ``--results DIR`` (default: $ELECTROSTRICTION_RESULTS, else
``results/`` of the project root above the current directory, else ``./results``) and
``--log-level``/``-v``. Exit status: 0 on success; 2 for bad input (a refused campaign, bad
arguments: nothing written); 1 when tasks failed, the requested data does not exist or the
environment failed (disk full, no permission, unreachable scheduler); 130 when interrupted.
Every failure is one message naming the file or address and what to do; an unexpected error is
one line too, with its traceback under ``--log-level debug``.
"""
from __future__ import annotations

import argparse
import errno
import logging
import os
import sys
import textwrap
import traceback

from .errors import (CampaignError, CampaignInterrupted, CubeUnreadable, ExecutionError,
                     StoreCorrupted, StoreError, TaskFailed)

LOG_LEVELS = ("debug", "info", "warning", "error")

LOG = logging.getLogger("pipeline")


def version() -> str:
    """The installed package's version (``pipeline.__version__``, else the package metadata)."""
    import pipeline
    if getattr(pipeline, "__version__", None):
        return str(pipeline.__version__)
    from importlib import metadata
    try:
        return metadata.version("electrostriction")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def _positive(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text[:40]!r}") from None
    if not x > 0 or x == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text[:40]!r}")
    return x


def _common() -> argparse.ArgumentParser:
    """Options of every subcommand (defaults suppressed so they do not mask the main
    parser's)."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--results", metavar="DIR", default=argparse.SUPPRESS,
                   help="results directory (default: $ELECTROSTRICTION_RESULTS or "
                        "./results in the current directory)")
    _logging_options(p)
    return p


def _logging_options(p) -> None:
    p.add_argument("--log-level", choices=LOG_LEVELS, default=argparse.SUPPRESS,
                   help="logging level (default warning; debug also prints tracebacks)")
    p.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                   help="more output: -v info, -vv debug")


def _limit_options(p) -> None:
    from pipeline.campaign.limits import ENV, Limits
    d = Limits()
    p.add_argument("--max-tasks", type=_positive, metavar="N", default=None,
                   help=f"largest campaign accepted (default {d.tasks:,} tasks, or "
                        f"${ENV['tasks']})")
    p.add_argument("--max-particles", type=_positive, metavar="N", default=None,
                   help=f"largest task accepted (default {d.particles:,} particles, or "
                        f"${ENV['particles']})")
    p.add_argument("--max-memory-gb", type=_positive, metavar="GB", default=None,
                   help=f"largest estimated memory of one task (default {d.memory_gb:g} GB, "
                        f"or ${ENV['memory_gb']})")


def _store_options(p) -> None:
    from pipeline.store.claims import CLAIM_TIMEOUT, LOCK_TIMEOUT
    p.add_argument("--no-wait", action="store_true",
                   help="do not wait for tasks another live run is computing (they stay "
                        "missing in this cube)")
    p.add_argument("--claim-timeout", type=_positive, metavar="S", default=CLAIM_TIMEOUT,
                   help="seconds without a heartbeat after which another machine's claim of a "
                        f"task is stale and taken over (default {CLAIM_TIMEOUT:g})")
    p.add_argument("--lock-timeout", type=_positive, metavar="S", default=LOCK_TIMEOUT,
                   help=f"seconds to wait for the store or cube lock (default {LOCK_TIMEOUT:g})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m pipeline",
        description="Electrostriction campaigns: run sweeps, inspect the store, make figures.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    _logging_options(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    common = [_common()]

    from pipeline.campaign.schema import scene_names, schema_table
    p = sub.add_parser("campaign", help="run a campaign file (only the missing tasks)",
                       parents=common, formatter_class=argparse.RawDescriptionHelpFormatter,
                       description=textwrap.fill(
                           "Validate a campaign file, run its missing tasks on dask and "
                           "assemble results/<name>.nc. Bare names resolve in campaigns/. The "
                           "schema and the size limits: docs/campaigns.md; the boundary "
                           "conventions: docs/boundaries.md.", 96),
                       epilog="campaign file keys: name, scene (" + ", ".join(scene_names())
                              + "), description, grid (lists or {start, stop, num} or "
                                "{start, stop, step}), params, seeds\n\nparameters "
                                "(default, SI units; why each default, in parentheses):\n"
                              + schema_table())
    p.add_argument("file", help="campaign YAML file, e.g. quickstart.yaml")
    p.add_argument("--workers", type=int, default=2, metavar="N",
                   help="local worker processes, one thread each (default 2)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on an existing dask cluster, e.g. tcp://127.0.0.1:8786")
    p.add_argument("--force", action="store_true", help="recompute tasks already stored")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _store_options(p)
    _limit_options(p)

    p = sub.add_parser("status", help="done/missing/failed counts of a campaign", parents=common,
                       description="Count the campaign's tasks that are done, failed, missing "
                                   "or corrupt in the store (nothing is run).")
    p.add_argument("file", help="campaign YAML file")
    _limit_options(p)

    from pipeline.analysis.report import FORMATS, STATUSES
    p = sub.add_parser("report", help="table of a campaign's cube", parents=common,
                       description="Print results/<NAME>.nc as a table: coordinates, status, "
                                   "result, error, wall time (and CPU time and worker where "
                                   "stored) per task; the whole message of every task without "
                                   "an equilibrium.")
    p.add_argument("name", help="campaign name (the cube results/<NAME>.nc)")
    p.add_argument("--max-rows", type=int, default=None, metavar="N")
    p.add_argument("--status", metavar="S[,S]", default=None,
                   help="only tasks with these statuses: " + ", ".join(STATUSES))
    p.add_argument("--format", choices=FORMATS, default="text",
                   help="text (default), csv or markdown (every per-task scalar variable)")

    from pipeline.figures.names import FIGURE_NAMES as FIGURES
    p = sub.add_parser("figure", help="make a paper figure from stored data", parents=common,
                       description="Make figure NAME (or all) from the stored cubes only; "
                                   "writes results/figures/NAME.png and .pdf. Figures: "
                                   + ", ".join(FIGURES) + "; any other stored cube gets a "
                                   "generic figure; all: every stored cube (the failures are "
                                   "listed at the end).")
    p.add_argument("name", help="figure name (" + ", ".join(FIGURES) + "), a cube name, or all")

    sub.add_parser("compare", help="the comparison with the paper, from stored cubes",
                   parents=common,
                   description="Derive the paper's quoted numbers from the stored fig6, "
                               "fig8, fig9, fig10, fig11, paper-scale, fig6-strong and "
                               "fig6-strong-md cubes; print the table and write "
                               "results/comparison.md and .json.")

    p = sub.add_parser("bench", help="force-field speed and accuracy benchmark",
                       description="The force-field benchmark (pipeline.bench); options are "
                                   "passed on.",
                       add_help=False)
    p.add_argument("bench_args", nargs="*",
                   help="arguments of the benchmark, e.g. --json PATH (try bench --help)")
    return parser


def _err(msg: str) -> None:
    print(f"error: {msg}", file=sys.stderr)


def _bench(argv) -> int:
    """The force-field benchmark (:mod:`pipeline.bench.forcefield`, part of the installed
    package); it parses its own arguments (``bench --help``)."""
    from pipeline.bench.forcefield import cli as bench_cli
    return int(bench_cli(list(argv)) or 0)


def _log_level(args) -> str:
    verbose = getattr(args, "verbose", 0) or 0
    level = getattr(args, "log_level", None)
    return level or ("debug" if verbose >= 2 else "info" if verbose == 1 else "warning")


def _setup_logging(level: str) -> None:
    # the pipeline's modules log under "pipeline.*": one stderr handler there (dask's loggers
    # keep their own configuration; a root handler would repeat their INFO lines)
    value = getattr(logging, level.upper())
    if not any(getattr(h, "_pipeline_cli", False) for h in LOG.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        handler._pipeline_cli = True
        LOG.addHandler(handler)
        LOG.propagate = False
    LOG.setLevel(value)
    for h in LOG.handlers:
        h.setLevel(value)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "bench":
        # everything after `bench` belongs to the benchmark (its own argparse and --help)
        return _bench(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    results = getattr(args, "results", None)
    level = _log_level(args)
    _setup_logging(level)
    try:
        return _dispatch(args, results)
    except CampaignError as exc:
        _err(str(exc))
        return 2
    except CampaignInterrupted as exc:  # Ctrl-C during a run: one line, the shell's SIGINT code
        print(exc, file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        _err("interrupted: every finished task is stored; rerun to compute the rest")
        return 130
    except BrokenPipeError:
        # the reader stopped (`report ... | head`): no message; stdout to /dev/null so the
        # interpreter's final flush does not fail again
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (StoreError, ExecutionError) as exc:   # the message names the path / what to do
        _err(str(exc))
        return 2
    except (CubeUnreadable, StoreCorrupted, TaskFailed) as exc:
        _err(str(exc))
        return 1
    except FileNotFoundError as exc:
        # our own "no cube ... run campaign first", or a file that vanished
        _err(str(exc) if exc.filename is None else _os_message(exc, args, results))
        return 1
    except Exception as exc:  # noqa: BLE001 - the last line of defence: one line, no traceback
        if level == "debug":
            traceback.print_exc()
        _err(_failure_message(exc, args, results, level))
        return 1


def _results_root(results) -> str:
    from pipeline.store import results_dir
    return str(results_dir(results))


def _os_message(exc: OSError, args, results) -> str:
    """One line for an OSError: the file, the reason and what to do."""
    where = exc.filename or _results_root(results)
    reason = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", -1)):
        return (f"{where}: no space left on the device: free space or choose another "
                "--results DIR; every record already written is kept, rerun to resume")
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return (f"{where}: {reason}: make it writable, or choose another results directory "
                "with --results DIR")
    if exc.errno == errno.ELOOP:
        return (f"{where}: is a symbolic link, and results are never written through one: "
                "remove the link")
    if exc.errno == errno.ENAMETOOLONG:
        return f"{str(where)[:80]}...: file name too long: use a shorter name or path"
    return f"{where}: {reason}"


def _from_dask(exc: BaseException) -> bool:
    mod = type(exc).__module__ or ""
    return mod.split(".")[0] in ("distributed", "tornado") or isinstance(exc, TimeoutError)


def _failure_message(exc: Exception, args, results, level: str) -> str:
    scheduler = getattr(args, "scheduler", None)
    text = " ".join(str(exc).split())[:300]
    if _from_dask(exc) or (scheduler and isinstance(exc, OSError) and exc.filename is None):
        where = f"the dask scheduler {scheduler}" if scheduler else "the local dask cluster"
        return (f"lost or could not reach {where} ({type(exc).__name__}: {text}): check that "
                "it runs and the address is right; every finished task is stored, rerun to "
                "compute the rest")
    if isinstance(exc, OSError):
        return _os_message(exc, args, results)
    if isinstance(exc, RuntimeError) and ("NetCDF" in text or "HDF" in text):
        return (f"writing to {_results_root(results)} failed ({text}): the disk may be full or "
                "the directory read-only; free space or choose another --results DIR; every "
                "record already written is kept, rerun to resume")
    hint = "" if level == "debug" else "; run with --log-level debug for the traceback"
    return f"unexpected {type(exc).__name__}: {text}{hint}"


def _limits(args):
    from pipeline.campaign.limits import Limits
    try:
        return Limits.from_env(tasks=args.max_tasks, particles=args.max_particles,
                               memory_gb=args.max_memory_gb)
    except ValueError as exc:
        raise CampaignError(f"size limits: {exc}") from None


def _dispatch(args, results) -> int:
    # api (dask, xarray) is imported after a campaign is validated: a refusal stays fast
    if args.command == "campaign":
        if args.workers < 1:
            _err(f"--workers must be at least 1, got {args.workers}")
            return 2
        from pipeline.campaign import load_campaign
        campaign = load_campaign(args.file, limits=_limits(args))
        from . import api
        cube = api.run_campaign(campaign, workers=args.workers, scheduler=args.scheduler,
                                force=args.force, results=results, progress=not args.quiet,
                                wait=not args.no_wait, claim_timeout=args.claim_timeout,
                                lock_timeout=args.lock_timeout)
        status = [str(s) for s in cube["status"].values.ravel().tolist()]
        n_failed = status.count("failed") + status.count("missing")
        from pipeline.store import Store
        print(f"{cube.attrs['campaign']}: {len(status)} tasks, "
              f"{len(status) - n_failed} with results, {n_failed} failed/missing -> "
              f"{Store(results).cube_path(cube.attrs['campaign'])}")
        n_stale = int(cube.attrs.get("n_stale_records", 0))
        if n_stale:
            _err(f"warning: {n_stale} record(s) were computed by other kernel code than the "
                 "current one (see `status`); --force recomputes them")
        return 1 if n_failed else 0
    if args.command == "compare":
        from . import api
        from pipeline.store import Store
        store = Store(results)
        from pipeline.analysis import compare
        # compare reads these cubes itself (pipeline.analysis.compare.build)
        api.verify_cubes([n for n in compare.READS if os.path.lexists(store.cube_path(n))],
                         results=results)
        return compare.main([] if results is None else ["--results", str(results)])
    if args.command == "status":
        from pipeline.campaign import load_campaign
        campaign = load_campaign(args.file, limits=_limits(args))
        from . import api
        counts = api.status(campaign, results=results)
        print(" ".join(f"{k} {v}" for k, v in counts.items()))
        for run_id, run in api.in_progress(campaign, results=results).items():
            print(f"in progress: {run['n_tasks']} task(s) in run {run_id} ({run['host']}:"
                  f"{run['pid']})")
        print(f"cube: {_cube_state(api, campaign.name, results)}")
        last = api.last_run(campaign, results=results)
        if last is not None:
            note = ("" if last["state"] == "finished"
                    else " (still running, or killed: rerun to compute what is missing)")
            print(f"last run {last['run_id']}: {last['state']}{note}", file=sys.stderr)
        return 0
    if args.command == "report":
        from pipeline.analysis.report import parse_statuses, table
        statuses = parse_statuses(args.status)
        from . import api
        print(table(_load_cube(api, args.name, results), max_rows=args.max_rows,
                    status=statuses, fmt=args.format))
        return 0
    if args.command == "figure":
        return _figure(args.name, results)
    if args.command == "bench":
        return _bench(args.bench_args)
    return 2


def _cube_state(api, name, results) -> str:
    """The cube's state for ``status``: verified (or rebuilt, warned about), or missing."""
    try:
        api.verify_cubes([name], results=results)
    except FileNotFoundError:
        return "missing"
    return "verified"


def _load_cube(api, name, results):
    """The stored cube; CubeUnreadable (naming the file) when it exists but cannot be read."""
    try:
        return api.load(name, results=results)
    except (FileNotFoundError, CampaignError, CubeUnreadable):
        raise
    except Exception as exc:  # noqa: BLE001 - netCDF/HDF5/xarray raise many types for a bad file
        from pipeline.store import Store
        raise CubeUnreadable(Store(results).cube_path(_cube_name(name)),
                             f"{type(exc).__name__}: {' '.join(str(exc).split())[:120]}") from exc


def _cube_name(name: str) -> str:
    from pipeline.figures.make import clean_name
    return clean_name(name)


def _figure(name, results) -> int:
    import pipeline.figures.make as figures
    from . import api
    if figures.clean_name(name) != "all":
        for path in api.figure(name, results=results):
            print(path)
        return 0
    written, failed, skipped = api.figure_all(results=results)
    for path in written:
        print(path)
    if skipped:
        print(f"skipped (no stored results): {', '.join(skipped)}", file=sys.stderr)
    for n, reason in failed.items():
        _err(f"figure {n}: {reason}")
    if failed:
        _err(f"{len(failed)} figure(s) failed, {len(written) // 2} drawn")
    return 1 if failed else 0
