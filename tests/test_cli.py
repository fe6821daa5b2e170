"""The command line: help, exit statuses, and a real campaign end to end through the CLI."""
from __future__ import annotations

import math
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
                                               "corrupt", "0", "unverified", "0", "running",
                                               "0", "total", "4", "stale", "0", "cube:",
                                               "missing"]
    env = dict(os.environ, ELECTROSTRICTION_RESULTS=str(results),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    run = subprocess.run([sys.executable, "-m", "pipeline", "campaign", str(path),
                          "--workers", "2"], env=env, cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "tiny: 4 tasks, 4 with results" in run.stdout
    assert "4/4 done, 0 failed" in run.stderr  # the progress line

    assert cli.main(["status", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.split()[:2] == ["done", "4"] and "cube: verified" in out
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
            # units on every quantity; text and CF flag variables carry none
            quantity = var.dtype.kind not in "OUS" and "flag_meanings" not in var.attrs
            assert bool(var.attrs.get("units")) == quantity and var.attrs.get("long_name"), name
        assert ds.attrs["campaign_text"] == TINY


def test_campaign_with_a_failed_task_exits_1(write_campaign, results):
    path = write_campaign("scene: convergence\nname: cf\ngrid:\n  E: [0, 2.5e8]\n"
                          "params:\n  lattice: sc\n  N: 8\n  accuracy: 1.0e-3\n", name="cf")
    assert cli.main(["campaign", str(path), "--workers", "1", "--quiet"]) == 1
    assert (results / "cf.nc").exists()


def test_bench_is_passed_through(capsys):
    """`python -m pipeline bench ARGS` runs the installed package's benchmark
    (pipeline.bench.forcefield) with ARGS: its own argparse answers --help, and it refuses a bad
    thread count with exit 2 before any work. Nothing outside the package is read."""
    with pytest.raises(SystemExit) as exc:
        cli.main(["bench", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--json" in out and "--parts" in out
    assert cli.main(["bench", "--threads", "0"]) == 2
    assert "--threads [0] outside" in capsys.readouterr().err
