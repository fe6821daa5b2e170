"""report: text/csv/markdown tables of a cube, the status filter, whole messages, CPU time and
worker columns when the cube has them (and graceful without)."""
from __future__ import annotations

import io

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from pipeline import cli
from pipeline.analysis.report import table

LONG = ("clamped at E = 2.1e8 V/m after 23 force evaluations: pair 17-42 reached 1.02 sigma "
        "along z; the strain is NaN because no equilibrium exists beyond the first contact")


def _cube(with_cost=True):
    E = np.array([1e8, 2.5e8])
    lat = np.array(["sc", "bcc"], dtype=object)
    strain = np.array([[1e-4, 2e-4], [3e-4, np.nan]])
    status = np.array([["converged", "converged"], ["converged", "clamped"]], dtype=object)
    message = np.array([["", ""], ["", LONG]], dtype=object)
    ds = xr.Dataset(
        {"strain": (("lattice", "E"), strain, {"units": "1"}),
         "strain_err": (("lattice", "E"), strain * 0.01, {"units": "1"}),
         "wall_time": (("lattice", "E"), np.array([[1.5, 2.5], [3.5, 87.0]]), {"units": "s"}),
         "status": (("lattice", "E"), status), "message": (("lattice", "E"), message),
         "P_z_t": (("lattice", "E", "time"), np.arange(12.0).reshape(2, 2, 3), {"units": "Pa"})},
        coords={"lattice": lat, "E": ("E", E, {"units": "V/m"}), "time": [0.0, 1.0, 2.0]},
        attrs={"campaign": "rep", "code_revision": "abc"})
    if with_cost:
        ds["cpu_time"] = (("lattice", "E"), np.array([[1.4, 2.4], [3.4, 0.76]]), {"units": "s"})
        ds["worker"] = (("lattice", "E"), np.array([["w1", "w2"], ["w1", "w2"]], dtype=object))
    return ds


def test_text_table_shows_cost_and_the_whole_reason():
    out = table(_cube())
    header = out.splitlines()[0].split()
    assert header[:3] == ["lattice", "E", "status"]
    assert header.index("wall_time") < header.index("cpu_time") < header.index("worker")
    assert "0.76" in out and "w2" in out
    # the row is cut to fit; the whole message is listed under the table
    assert LONG in " ".join(out.split()) and "[1] bcc" not in out.splitlines()[3]
    assert "lattice=bcc, E=2.5e+08 (clamped)" in out
    assert "total task run time 94.5 s wall, 7.96 s CPU" in out


def test_text_table_without_cost_variables():
    out = table(_cube(with_cost=False))
    assert "cpu_time" not in out and "worker" not in out and "CPU" not in out
    assert "total task run time 94.5 s wall" in out


def test_status_filter():
    out = table(_cube(), status=("clamped",))
    rows = [r for r in out.splitlines()[3:] if r.startswith(("sc", "bcc"))]
    assert len(rows) == 1 and rows[0].split()[:3] == ["bcc", "2.5e+08", "clamped"]
    assert "shown: 1 with status clamped" in out


def test_csv_round_trip():
    df = pd.read_csv(io.StringIO(table(_cube(), fmt="csv")), index_col=["lattice", "E"])
    assert len(df) == 4 and "P_z_t" not in df.columns  # rows are tasks: no time series
    assert df.loc[("bcc", 2.5e8), "status"] == "clamped"
    assert df.loc[("bcc", 2.5e8), "message"] == LONG  # whole
    assert df.loc[("sc", 1e8), "strain"] == pytest.approx(1e-4, rel=1e-15)  # every digit
    assert df.loc[("bcc", 2.5e8), "cpu_time"] == 0.76


def test_markdown_table():
    out = table(_cube(), fmt="markdown", status=("converged",)).splitlines()
    assert out[0].startswith("| lattice | E [V/m] | status |") and "wall_time [s]" in out[0]
    assert out[1].startswith("|---|") and len(out) == 2 + 3


def test_cli_report_formats_and_bad_status(tmp_path, capsys):
    _cube().to_netcdf(tmp_path / "rep.nc")
    assert cli.main(["report", "rep", "--results", str(tmp_path), "--format", "csv",
                     "--status", "clamped"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and lines[1].startswith("bcc,250000000.0,clamped")
    assert cli.main(["report", "rep", "--results", str(tmp_path), "--status", "clampd"]) == 2
    assert "unknown status 'clampd' (did you mean 'clamped'?)" in capsys.readouterr().err


def test_text_table_fits_100_columns_with_every_message_whole():
    # a fig10-like cube: three grid axes, the longest boundary name, a long worker name, long
    # messages on converged and clamped tasks (224-character lines before)
    lat = np.array(["bcc", "fcc"], dtype=object)
    bnd = np.array(["tinfoil", "vacuum-box-center"], dtype=object)
    ell = np.array([0.4, 0.5])
    shape = (2, 2, 2)
    status = np.full(shape, "converged", dtype=object)
    status[1, 1, 1] = "clamped"
    message = np.full(shape, "", dtype=object)
    message[0, 1, 0] = "converged after 412 steps; two pairs in contact at 1.01 sigma " * 2
    message[1, 1, 1] = LONG
    dims = ("lattice", "boundary", "ell")
    var = {"strain": np.full(shape, -1.0734567e-3), "strain_err": np.full(shape, 1.234e-9),
           "wall_time": np.full(shape, 12.25), "cpu_time": np.full(shape, 11.5),
           "n_force_evals": np.full(shape, 123456.0)}
    ds = xr.Dataset({k: (dims, v, {"units": "s" if "time" in k else "1"})
                     for k, v in var.items()}, coords={"lattice": lat, "boundary": bnd,
                                                       "ell": ell},
                    attrs={"campaign": "fig10-like", "code_revision": "v0.1.0-123-gabcdef0-dirty"})
    ds["status"] = (dims, status)
    ds["message"] = (dims, message)
    ds["worker"] = (dims, np.full(shape, "compute-node-017.cluster.example.org:1234567",
                                  dtype=object))
    out = table(ds)
    assert max(len(line) for line in out.splitlines()) <= 100
    flat = " ".join(out.split())
    assert LONG in flat and " ".join(message[0, 1, 0].split()) in flat
    assert "-0.001073" in out and "1.234e-09" in out    # the results are never cut
    assert "fig10-like: 8 tasks, clamped 1, converged 7" in out
    assert "left out to fit 100 columns: worker, n_force_evals" in out
