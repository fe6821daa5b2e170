"""A plain-text table of a cube: one row per task with its grid coordinates, status, the main
result, its error and the run time (DESIGN.md section 5: "table, with error against run time").

Values are printed in SI (the units row under the header) with 4 significant digits.
"""
from __future__ import annotations

import numpy as np
import xarray as xr

# (variable, error variable) pairs shown when present, in this order
_MAIN = (("strain", "strain_err"), ("U_el", "energy_error"), ("force_rms_error", None),
         ("P_z", None), ("P_xy", None), ("time_per_eval", None))


def _fmt(v) -> str:
    if isinstance(v, (float, np.floating)):
        return "nan" if np.isnan(v) else f"{v:.4g}"
    return str(v)


def table(cube: xr.Dataset, *, max_rows: int | None = None) -> str:
    """The cube as a text table (rows in C order of its grid dims; time series summarised by
    their last value)."""
    dims = [d for d in cube["status"].dims]
    columns = list(dims) + ["status"]
    shown = []
    for v, err in _MAIN:
        if v in cube:
            shown.append(v)
            if err and err in cube:
                shown.append(err)
    if not shown:  # e.g. the theory scene: every scalar result
        skip = {"status", "message", "task_key", "wall_time", "n_force_evals"}
        shown = [v for v in cube.data_vars if v not in skip and cube[v].dims == tuple(dims)
                 and cube[v].dtype.kind == "f"]
    shown += [v for v in ("wall_time", "n_force_evals") if v in cube]
    columns += shown + ["message"]
    rows = []
    stacked = cube.stack(__task__=dims) if dims else cube.expand_dims("__task__")
    n = stacked.sizes["__task__"]
    for i in range(n):
        row = stacked.isel(__task__=i)
        cells = []
        for c in columns:
            if c in dims:
                cells.append(_fmt(row[c].values.item()))
                continue
            val = row[c]
            extra = [d for d in val.dims]
            if extra:  # e.g. time: the last finite value
                arr = np.asarray(val.values, dtype=float).ravel()
                arr = arr[np.isfinite(arr)]
                cells.append(_fmt(arr[-1]) if arr.size else "nan")
            else:
                cells.append(_fmt(val.values.item()))
        rows.append(cells)
        if max_rows is not None and len(rows) >= max_rows:
            break
    units = []
    for c in columns:
        u = cube[c].attrs.get("units", "") if c in cube.variables else ""
        units.append(f"[{u}]" if u and u != "1" else "")
    widths = [max(len(str(c)), len(u), *(len(r[j]) for r in rows)) if rows else len(c)
              for j, (c, u) in enumerate(zip(columns, units))]
    widths[-1] = min(widths[-1], 60)

    def line(cells):
        return "  ".join(str(c)[:w].ljust(w) for c, w in zip(cells, widths)).rstrip()
    out = [line(columns), line(units), line(["-" * w for w in widths])]
    out += [line(r) for r in rows]
    counts = {s: int((cube["status"] == s).sum()) for s in np.unique(cube["status"].values)}
    total_time = float(np.nansum(cube["wall_time"].values)) if "wall_time" in cube else np.nan
    out.append("")
    out.append(f"{cube.attrs.get('campaign', '')}: {n} tasks, "
               + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
               + f"; total task run time {total_time:.3g} s; code {cube.attrs.get('code_revision', '?')}")
    if max_rows is not None and n > max_rows:
        out.append(f"(first {max_rows} of {n} rows)")
    return "\n".join(out)
