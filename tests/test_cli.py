"""The command line: help, exit statuses, and a real campaign end to end through the CLI."""
from __future__ import annotations

import math
import re
import os
import subprocess
import sys
from pathlib import Path

import pytest
import xarray as xr

from pipeline import cli

ROOT = Path(__file__).resolve().parent.parent

TINY = """\
scene: energy
name: tiny
description: two lattices, two fields
grid:
  lattice: [sc, bcc]
  E: [1.0e8, 2.5e8]
params:
  N: 16
"""


@pytest.mark.parametrize("command", [[], ["campaign"], ["status"], ["report"], ["figure"]])
def test_help(command, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(command + ["--help"])
    assert exc.value.code == 0
    assert "usage: python -m pipeline" in capsys.readouterr().out


def test_bad_arguments_exit_nonzero(capsys):
    for argv in (["nonsense"], ["campaign"], ["campaign", "x.yaml", "--workers", "two"]):
        with pytest.raises(SystemExit) as exc:
            cli.main(argv)
        assert exc.value.code == 2
    assert cli.main(["campaign", "quickstart.yaml", "--workers", "0"]) == 2
    assert "--workers must be at least 1" in capsys.readouterr().err


def test_report_and_figure_of_missing_cube_fail(results, capsys):
    assert cli.main(["report", "nothing-here"]) == 1
    assert "no cube" in capsys.readouterr().err
    assert cli.main(["figure", "nothing-here"]) == 1
    assert not (results / "nothing-here.nc").exists()


def test_campaign_status_report_end_to_end(write_campaign, results, capsys):
    path = write_campaign(TINY, name="tiny")
    assert cli.main(["status", str(path)]) == 0
    assert capsys.readouterr().out.split() == ["done", "0", "failed", "0", "missing", "4",
                                               "corrupt", "0", "total", "4", "stale", "0"]
    env = dict(os.environ, ELECTROSTRICTION_RESULTS=str(results),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    run = subprocess.run([sys.executable, "-m", "pipeline", "campaign", str(path),
                          "--workers", "2"], env=env, cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "tiny: 4 tasks, 4 with results" in run.stdout
    assert "4/4 done, 0 failed" in run.stderr  # the progress line

    assert cli.main(["status", str(path)]) == 0
    assert capsys.readouterr().out.split()[:2] == ["done", "4"]
    assert cli.main(["report", "tiny"]) == 0
    table = capsys.readouterr().out
    assert "lattice" in table and "U_el" in table and "wall_time" in table
    assert "tiny: 4 tasks, converged 4" in table

    with xr.open_dataset(results / "tiny.nc") as ds:
        point = ds.sel(lattice="bcc", E=250e6)
        assert point["status"].item() == "converged"
        # the default boundary is tin-foil: a cubic lattice at ell = 1 has exactly
        # U_el = -rho mu^2 / (6 eps0 eps_m) per particle (the Lorentz cavity field;
        # docs/physics.md), to the Ewald accuracy (1e-5)
        eps0, sigma, eta, eps_m = 8.8541878128e-12, 200e-9, 0.0083, 2.0
        rho = eta / (math.pi * sigma**3 / 6)
        expected = -rho * float(point["mu"]) ** 2 / (6 * eps0 * eps_m)
        assert float(point["U_el"]) == pytest.approx(expected, rel=1e-5)
        for name, var in ds.variables.items():
            assert var.attrs.get("units") and var.attrs.get("long_name"), name
        assert ds.attrs["campaign_text"] == TINY


def test_campaign_with_a_failed_task_exits_1(write_campaign, results):
    path = write_campaign("scene: convergence\nname: cf\ngrid:\n  E: [0, 2.5e8]\n"
                          "params:\n  lattice: sc\n  N: 8\n  accuracy: 1.0e-3\n", name="cf")
    assert cli.main(["campaign", str(path), "--workers", "1", "--quiet"]) == 1
    assert (results / "cf.nc").exists()


def test_bench_is_passed_through(capsys):
    bench = pytest.importorskip("pipeline.bench")
    with pytest.raises(SystemExit) as exc:
        cli.main(["bench", "--help"])
    assert exc.value.code == 0
    assert "--json" in capsys.readouterr().out


def test_version(capsys):
    from importlib import metadata
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == \
        f"python -m pipeline {metadata.version('electrostriction')}"


def test_corrupt_cube_in_report_is_one_message(results, capsys):
    results.mkdir()
    (results / "broken.nc").write_bytes(b"\x89HDF\r\n\x1a\n" + b"garbage" * 100)
    assert cli.main(["report", "broken"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "broken.nc: cannot read the cube" in err
    assert "rerun `python -m pipeline campaign broken.yaml`" in err


def test_results_that_is_a_file_is_one_message(write_campaign, tmp_path, capsys):
    path = write_campaign(TINY, name="tiny")
    not_a_dir = tmp_path / "results-file"
    not_a_dir.write_text("")
    assert cli.main(["campaign", str(path), "--results", str(not_a_dir), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(not_a_dir) in err and "Traceback" not in err


@pytest.mark.parametrize("exc,wanted", [
    (PermissionError(13, "Permission denied", "/r/tasks/x.nc"),
     r"/r/tasks/x\.nc: Permission denied: make it writable, or choose another results "
     r"directory with --results DIR"),
    (OSError(28, "No space left on device", "/r/tasks/x.nc"),
     r"/r/tasks/x\.nc: no space left on the device: free space .* rerun to resume"),
    (OSError(30, "Read-only file system", "/r/x.nc"), r"/r/x\.nc: Read-only file system: make"),
    (RuntimeError("NetCDF: HDF error"),
     r"writing to .* failed \(NetCDF: HDF error\): the disk may be full or the directory "
     r"read-only"),
    (TimeoutError("Timed out trying to connect to tcp://10.0.0.1:8786 after 30 s"),
     r"lost or could not reach the dask scheduler tcp://10\.0\.0\.1:8786 \(TimeoutError: "
     r"Timed out .*\): check that it runs"),
    (ZeroDivisionError("float division by zero"),
     r"unexpected ZeroDivisionError: float division by zero; run with --log-level debug for "
     r"the traceback$"),
])
def test_failures_while_running_are_one_message(exc, wanted, write_campaign, results,
                                                monkeypatch, capsys):
    # the failure injected where the store, netCDF or dask raise it: api.run_campaign
    from pipeline import api

    def fail(*args, **kwargs):
        raise exc
    monkeypatch.setattr(api, "run_campaign", fail)
    path = write_campaign(TINY, name="tiny")
    assert cli.main(["campaign", str(path), "--scheduler", "tcp://10.0.0.1:8786"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(wanted, err.strip()), err


def test_debug_log_level_prints_the_traceback(write_campaign, results, monkeypatch, capsys):
    from pipeline import api

    def fail(*args, **kwargs):
        raise ZeroDivisionError("boom")
    monkeypatch.setattr(api, "run_campaign", fail)
    path = write_campaign(TINY, name="tiny")
    assert cli.main(["campaign", str(path), "--log-level", "debug"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "ZeroDivisionError: boom" in err
    assert "run with --log-level debug" not in err


def test_interrupt_is_exit_130(write_campaign, results, monkeypatch, capsys):
    from pipeline import api

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(api, "run_campaign", interrupted)
    assert cli.main(["campaign", str(write_campaign(TINY, name="tiny"))]) == 130
    assert "rerun to compute the rest" in capsys.readouterr().err


def test_campaign_help_cites_the_docs_not_internal_notes(capsys):
    with pytest.raises(SystemExit):
        cli.main(["campaign", "--help"])
    out = capsys.readouterr().out
    assert "docs/campaigns.md" in out and "docs/boundaries.md" in out
    for internal in ("team choice", "DESIGN.md", "Engineer"):
        assert internal not in out
    assert "max_force_evals" in out and "dt: auto" not in out.split("parameters")[0]
