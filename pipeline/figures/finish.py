"""What every figure gets once it is drawn (:func:`finish`, applied by ``style.styled``): the
rules a journal checks, applied the same way to every figure.

- **One scaling per axis.** Where matplotlib would print a multiplier or an offset above an
  axis ("x10^-3" over "strain [%]": scaled twice), the power of ten moves into the axis label
  ("strain [10^-5]", percent folded in) and the ticks carry no offset text
  (:class:`ScaledFormatter`, :func:`scaled_label`).
- **Error bars visible, or said to be hidden.** A series whose every error bar is shorter than
  its symbol makes the figure say so (:data:`HIDDEN_ERROR_BARS`, in the legend's title or a
  corner note); legends never show error-bar glyphs (:func:`legend_handles`), so no legend
  draws a bar the data do not show.
"""
from __future__ import annotations

import math
import re

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.container import ErrorbarContainer
from matplotlib.ticker import ScalarFormatter

HIDDEN_ERROR_BARS = "error bars smaller than the symbols"
"""The note of a figure whose every error bar hides behind its symbol."""
SOME_HIDDEN_ERROR_BARS = "error bars not seen: smaller than the symbols"
"""The note of a figure where only some series' error bars hide behind their symbols."""


class ScaledFormatter(ScalarFormatter):
    """Tick labels in units of 10^``exponent``, which the axis label states: no offset text."""

    def __init__(self, exponent: int):
        super().__init__(useOffset=False, useMathText=True)
        self.exponent = int(exponent)
        # equal power limits fix the order of magnitude (ScalarFormatter's documented rule)
        self.set_powerlimits((self.exponent, self.exponent))

    def get_offset(self):
        return ""


def scaled_label(label: str, exponent: int) -> str:
    """``label`` for ticks divided by 10^``exponent``: the power joins the unit in brackets
    ("[J]" -> "[$10^{-17}$ J]", "[$10^{-21}$ J]" -> "[$10^{-24}$ J]"); percent becomes a
    plain power ("[%]" with 10^-3 -> "[$10^{-5}$]"); a label without a unit gets one."""
    m = re.search(r"\s*\[([^\[\]]*)\]\s*$", label)
    head, unit = (label[:m.start()], m.group(1).strip()) if m else (label, "")
    k = 0
    power = re.match(r"^\$10\^\{?(-?\d+)\}?\$\s*(.*)$", unit)
    if power:
        k, unit = int(power.group(1)), power.group(2).strip()
    if unit == "%":
        k, unit = k - 2, ""
    if unit == "1":
        unit = ""
    e = k + int(exponent)
    scale = f"$10^{{{e}}}$" if e else ""
    inside = " ".join(t for t in (scale, unit) if t) or "1"
    return f"{head.rstrip()} [{inside}]".strip()


def _axes_of(fig):
    for ax in fig.axes:
        yield ax
        yield from getattr(ax, "child_axes", [])


def _sibling_label(ax, which: str) -> str:
    """The label of the axis ``which`` of ``ax``, else of a panel in its grid row (y) or
    column (x) that has one (panels share a label on the outer edge)."""
    own = ax.get_ylabel() if which == "y" else ax.get_xlabel()
    if own or ax.get_subplotspec() is None:
        return own
    spec = ax.get_subplotspec()
    for other in ax.figure.axes:
        s = other.get_subplotspec() if hasattr(other, "get_subplotspec") else None
        if other is ax or s is None or s.get_gridspec() is not spec.get_gridspec():
            continue
        same = (s.rowspan == spec.rowspan) if which == "y" else (s.colspan == spec.colspan)
        text = other.get_ylabel() if which == "y" else other.get_xlabel()
        if same and text:
            return text
    return ""


def fold_scale(ax) -> None:
    """Move the power of ten matplotlib would print above or beside an axis into its label
    (module docstring); additive offsets are switched off. Call after a draw."""
    if not ax.axison or hasattr(ax, "zaxis"):   # 3-D axes scale their own way
        return
    for which, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
        fmt = axis.get_major_formatter()
        if (axis.get_scale() != "linear" or not isinstance(fmt, ScalarFormatter)
                or isinstance(fmt, ScaledFormatter) or not axis.get_offset_text().get_text()):
            continue
        lo, hi = sorted(axis.get_view_interval())
        locs = [v for v in axis.get_majorticklocs() if lo <= v <= hi]
        if not any(t.get_visible() for t in axis.get_ticklabels()) or not locs:
            axis.get_offset_text().set_visible(False)
            continue
        fmt.set_useOffset(False)
        fmt.set_locs(locs)
        largest = max(abs(v) for v in locs)
        if not fmt.get_offset() or largest == 0:
            continue
        exponent = math.floor(math.log10(largest))
        axis.set_major_formatter(ScaledFormatter(exponent))
        label = scaled_label(_sibling_label(ax, which), exponent)
        (ax.set_ylabel if which == "y" else ax.set_xlabel)(label)


def error_bar_state(container: ErrorbarContainer) -> str | None:
    """"hidden" when every finite error bar of ``container`` is no longer than its symbol
    (in pixels at the figure's current layout), "shown" when one is longer, None when it has
    no error bar."""
    data_line, _, bar_sets = container.lines
    if not bar_sets:
        return None
    ax = data_line.axes
    marker = data_line.get_marker() not in (None, "None", "none", "", " ")
    symbol_px = (data_line.get_markersize() if marker else 1.0) * ax.figure.dpi / 72.0
    lengths = []
    for bars in bar_sets:
        for seg in bars.get_segments():
            seg = np.asarray(seg, float)
            if seg.shape[0] < 2 or not np.all(np.isfinite(seg)):
                continue
            p = ax.transData.transform(seg)
            if np.all(np.isfinite(p)):
                lengths.append(float(np.hypot(*(p[-1] - p[0]))))
    if not lengths:
        return None
    return "shown" if max(lengths) > symbol_px else "hidden"


def _legend_note(fig, ax, text: str) -> None:
    """Append ``text`` to the title of the figure's legend, else of ``ax``'s (or another
    panel's) legend, else write it in ``ax``'s lower right corner."""
    legends = list(fig.legends) + [a.get_legend() for a in [ax] + list(fig.axes)
                                   if a.get_legend() is not None]
    for lg in legends:
        old = lg.get_title().get_text()
        if text in old:
            return
    if legends:
        lg = legends[0]
        old = lg.get_title().get_text()
        lg.set_title(f"{old}\n{text}" if old else text)
        return
    ax.text(0.98, 0.02, text, transform=ax.transAxes, ha="right", va="bottom", fontsize=7)


def note_hidden_error_bars(fig) -> str | None:
    """Say where error bars hide behind their symbols (module docstring); returns the note
    added, None when every error bar shows (or there is none)."""
    states = [(ax, error_bar_state(c)) for ax in _axes_of(fig) for c in ax.containers
              if isinstance(c, ErrorbarContainer)]
    states = [(ax, s) for ax, s in states if s is not None]
    hidden = [ax for ax, s in states if s == "hidden"]
    if not hidden:
        return None
    text = HIDDEN_ERROR_BARS if len(hidden) == len(states) else SOME_HIDDEN_ERROR_BARS
    _legend_note(fig, hidden[0], text)
    return text


def legend_handles(handles):
    """Legend handles with every error-bar container replaced by its data line (symbol and
    line style only): a legend glyph never shows bars."""
    return [h.lines[0] if isinstance(h, ErrorbarContainer) else h for h in handles]


def axes_legend(ax, **kw):
    """``ax.legend(**kw)`` over the axes' labelled artists, through :func:`legend_handles`."""
    handles, labels = ax.get_legend_handles_labels()
    return ax.legend(legend_handles(handles), labels, **kw)


def legend_bar_glyphs(legend) -> int:
    """Number of error-bar glyphs (line collections) a drawn legend holds (tests)."""
    return len([a for a in legend.findobj(LineCollection) if a is not legend])


def finish(fig):
    """Apply the rules of the module docstring to a drawn figure; returns it."""
    fig.draw_without_rendering()
    for ax in list(_axes_of(fig)):
        fold_scale(ax)
    note_hidden_error_bars(fig)
    return fig
