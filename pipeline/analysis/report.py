"""A cube as a table: one row per task with its grid coordinates, status, the main result, its
error and its cost (wall time, and CPU time and worker where the cube has them).

Three formats: ``text`` (aligned columns with a units row; messages cut to fit, and the whole
message of every task that did not converge listed under the table), ``csv`` and ``markdown``
(every per-task scalar variable from ``Dataset.to_dataframe()``, messages whole). Values are SI;
the text and markdown tables print 4 significant digits, csv every digit. Time series (``time``,
``cycle`` dims) are summarised by their last finite value in the text table and left out of csv
and markdown, whose rows are tasks.
"""
from __future__ import annotations

import difflib
import textwrap

from typing import TYPE_CHECKING

import numpy as np

from kernel.constants import EQUILIBRIUM_STATUSES, TASK_STATUSES

from pipeline.errors import CampaignError

if TYPE_CHECKING:   # the command line's parser imports this module: pandas only when used
    import pandas as pd
    import xarray as xr

FORMATS = ("text", "csv", "markdown")
STATUSES = TASK_STATUSES + ("missing",)

# (variable, error variable) pairs shown when present, in this order
_MAIN = (("strain", "strain_err"), ("U_el", "energy_error"), ("force_rms_error", None),
         ("P_z", None), ("P_xy", None), ("time_per_eval", None))
_COST = ("wall_time", "cpu_time", "worker", "n_force_evals")
_SKIP = {"status", "message", "task_key", *_COST}
MESSAGE_WIDTH = 60
"""Widest message column of the text table [characters]."""
MIN_MESSAGE_WIDTH = 16
"""Narrowest message column worth showing; with less room messages go under the table."""
WIDTH = 100
"""Longest line of the text table [characters]: readable in a 100-column terminal."""


def _fmt(v) -> str:
    if isinstance(v, (float, np.floating)):
        return "nan" if np.isnan(v) else f"{v:.4g}"
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    return str(v)


def parse_statuses(text: str | None) -> tuple | None:
    """``"clamped,failed"`` -> ('clamped', 'failed'); None for no filter. CampaignError for a
    status that does not exist (with a did-you-mean)."""
    if not text:
        return None
    out = []
    for s in (x.strip() for x in str(text).split(",")):
        if s not in STATUSES:
            close = difflib.get_close_matches(s, STATUSES, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise CampaignError(f"--status: unknown status {s[:40]!r}{hint}; statuses are: "
                                + ", ".join(STATUSES))
        out.append(s)
    return tuple(out)


def columns(cube: xr.Dataset) -> tuple[list, list]:
    """(grid dims, value columns) of the table: main results with their errors (or, for a cube
    without any, every per-task float variable), then the cost columns present."""
    dims = list(cube["status"].dims)
    shown = []
    for v, err in _MAIN:
        if v in cube:
            shown.append(v)
            if err and err in cube:
                shown.append(err)
    if not shown:  # e.g. the theory scene: every scalar result
        shown = [v for v in cube.data_vars if v not in _SKIP and cube[v].dims == tuple(dims)
                 and cube[v].dtype.kind == "f"]
    shown += [v for v in _COST if v in cube]
    return dims, shown


def _rows(cube: xr.Dataset, statuses):
    """The cube stacked to one row per task (C order of the grid), filtered by status."""
    dims = list(cube["status"].dims)
    stacked = cube.stack(__task__=dims) if dims else cube.expand_dims("__task__")
    if statuses is not None:
        keep = np.isin(np.asarray(stacked["status"].values).astype(str), statuses)
        stacked = stacked.isel(__task__=np.flatnonzero(keep))
    return stacked


def _cell(val) -> str:
    if val.dims:  # a time series: its last finite value
        arr = np.asarray(val.values, dtype=float).ravel()
        arr = arr[np.isfinite(arr)]
        return _fmt(arr[-1]) if arr.size else "nan"
    return _fmt(val.values.item())


def table(cube: xr.Dataset, *, max_rows: int | None = None, status=None,
          fmt: str = "text", width: int = WIDTH) -> str:
    """The cube as a table in ``fmt`` (text, csv or markdown); ``status``: a status or a tuple
    of statuses to keep (None: every task); ``max_rows``: the first rows only; ``width``: the
    longest line of the text table [characters] (columns of cost left out, then messages
    moved under the table, until a row fits)."""
    if fmt not in FORMATS:
        raise ValueError(f"fmt must be one of {', '.join(FORMATS)}, got {fmt!r}")
    statuses = (status,) if isinstance(status, str) else status
    if fmt != "text":
        return _dataframe_table(cube, statuses=statuses, max_rows=max_rows, fmt=fmt)
    dims, shown = columns(cube)
    cols = dims + ["status"] + shown
    stacked = _rows(cube, statuses)
    n = stacked.sizes["__task__"]
    rows, messages = [], []
    for i in range(n if max_rows is None else min(n, max_rows)):
        row = stacked.isel(__task__=i)
        rows.append([_fmt(row[c].values.item()) if c in dims else _cell(row[c]) for c in cols])
        messages.append((_fmt(row["message"].values.item()) if "message" in row else "",
                         str(row["status"].item())))
    units = [_units(cube, c) for c in cols]
    keep = _fit(cols, units, rows, width)
    left_out = [c for j, c in enumerate(cols) if j not in keep]
    cols, units = [cols[j] for j in keep], [units[j] for j in keep]
    rows = [[r[j] for j in keep] for r in rows]
    widths = [max(len(c), len(u), *(len(r[j]) for r in rows)) for j, (c, u) in
              enumerate(zip(cols, units))]
    room = width - sum(widths) - 2 * len(widths)
    msg_width = min(MESSAGE_WIDTH, room) if room >= MIN_MESSAGE_WIDTH else 0
    notes = []
    for k, (r, (msg, st)) in enumerate(zip(rows, messages), 1):
        whole = msg_width and len(msg) <= msg_width and st in EQUILIBRIUM_STATUSES
        if msg and not whole:
            notes.append((k, ", ".join(f"{d}={r[j]}" for j, d in enumerate(dims)), st, msg))
            msg = f"[{k}] {msg}"
        if msg_width:
            r.append(msg if len(msg) <= msg_width else msg[:msg_width - 3] + "...")
    if msg_width:
        cols, units, widths = cols + ["message"], units + [""], widths + [msg_width]

    def line(cells):
        return "  ".join(str(c)[:w].ljust(w) for c, w in zip(cells, widths)).rstrip()
    out = [line(cols), line(units), line(["-" * w for w in widths])]
    out += [line(r) for r in rows]
    if notes:
        out += ["", "whole messages (tasks without an equilibrium, and messages cut above):"]
        for k, where, st, msg in notes:
            out += textwrap.wrap(f"[{k}] {where} ({st}): {msg}", width,
                                 subsequent_indent="    ")
    out.append("")
    for part in summary(cube, shown=n, statuses=statuses).split("; "):  # one phrase a line
        out += textwrap.wrap(part, width, subsequent_indent="    ")
    if left_out:
        out.append(f"(left out to fit {width} columns: {', '.join(left_out)}; --format csv "
                   "has every column)")
    if max_rows is not None and n > max_rows:
        out.append(f"(first {max_rows} of {n} rows)")
    return "\n".join(out)


def _units(cube, c) -> str:
    u = cube[c].attrs.get("units", "") if c in cube.variables else ""
    return f"[{u}]" if u and u != "1" else ""


def _fit(cols, units, rows, width) -> list:
    """Indices of the columns kept so that a row fits in ``width``: cost columns are left out
    from the last (worker first) while it does not."""
    widths = [max(len(c), len(u), *(len(r[j]) for r in rows)) for j, (c, u) in
              enumerate(zip(cols, units))]
    keep = list(range(len(cols)))
    for c in reversed(_COST):
        if sum(widths[j] + 2 for j in keep) - 2 <= width:
            break
        if c in cols:
            keep.remove(cols.index(c))
    return keep


def summary(cube: xr.Dataset, *, shown=None, statuses=None) -> str:
    """One line: task counts by status, total wall (and CPU) time, code revision."""
    status = np.asarray(cube["status"].values).astype(str)
    counts = {s: int((status == s).sum()) for s in np.unique(status)}
    times = [f"{float(np.nansum(cube[v].values)):.3g} s {label}"
             for v, label in (("wall_time", "wall"), ("cpu_time", "CPU")) if v in cube]
    text = (f"{cube.attrs.get('campaign', '')}: {status.size} tasks, "
            + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
            + (f"; total task run time {', '.join(times)}" if times else "")
            + f"; code {cube.attrs.get('code_revision', '?')}")
    if statuses is not None:
        text += f"; shown: {shown} with status {', '.join(statuses)}"
    return text


def dataframe(cube: xr.Dataset, *, statuses=None) -> pd.DataFrame:
    """The per-task scalar variables of the cube as a DataFrame indexed by the grid dims
    (``Dataset.to_dataframe``), rows filtered by status; columns carry no units (see the
    cube's attrs)."""
    import pandas as pd
    dims = tuple(cube["status"].dims)
    dims_of = {v: cube[v].dims for v in cube.data_vars}
    names = ["status"] + [v for v in cube.data_vars if dims_of[v] == dims and v != "status"]
    df = cube[names].to_dataframe() if dims else pd.DataFrame(
        {v: [cube[v].values.item()] for v in names})
    for c in df.columns:
        if df[c].dtype == object:
            df[c] = df[c].map(lambda x: x.decode("utf-8", "replace")
                              if isinstance(x, bytes) else x)
    if statuses is not None:
        df = df[df["status"].isin(statuses)]
    return df


def _dataframe_table(cube, *, statuses, max_rows, fmt) -> str:
    df = dataframe(cube, statuses=statuses)
    if max_rows is not None:
        df = df.head(max_rows)
    if fmt == "csv":
        return df.to_csv().rstrip("\n")
    return _markdown(df, cube)


def _markdown(df: pd.DataFrame, cube: xr.Dataset) -> str:
    """A GitHub markdown table (pipes in cells escaped), units in the header."""
    def head(c):
        u = cube[c].attrs.get("units", "") if c in cube.variables else ""
        return f"{c} [{u}]" if u and u != "1" else str(c)

    def cell(v):
        return _fmt(v).replace("|", "\\|").replace("\n", " ")
    flat = df.reset_index() if df.index.names != [None] else df
    cols = list(flat.columns)
    out = ["| " + " | ".join(head(c) for c in cols) + " |",
           "|" + "|".join("---" for _ in cols) + "|"]
    for rec in flat.itertuples(index=False):
        out.append("| " + " | ".join(cell(v) for v in rec) + " |")
    return "\n".join(out)
