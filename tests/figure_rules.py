"""The rules a journal applies to a figure (issue 18, item 7), checked on matplotlib's own
objects: written here from the rules, not with pipeline.figures' helpers, so a figure module
and its finishing step cannot agree on a wrong reading.

:func:`problems` lists what breaks a rule (empty: the figure passes); :func:`read_value` reads a
plotted value back through the tick labels and the axis label only, as a reader would.
"""
import math
import re

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.container import ErrorbarContainer

LABEL_CHARS = 40
"""Longest panel title [printed characters]: at 8 pt DejaVu Sans (~4.8 pt per character) one
panel of a three-panel double-column figure (about 2.1 in = 151 pt) holds ~31-40; a longer text
is a sentence, the caption's job."""
HIDDEN_NOTE = "smaller than the symbols"
"""What a figure must say when error bars hide behind their symbols."""


def printed(text: str) -> int:
    """Printed characters of a text with math markup: a TeX command is one glyph, $ { } ^ _
    none."""
    text = re.sub(r"\\[A-Za-z]+", "x", text)
    return len(re.sub(r"[${}^_]", "", text))


def all_axes(fig):
    for ax in fig.axes:
        yield ax
        yield from getattr(ax, "child_axes", [])


def panels(fig):
    """The data panels: visible axes holding data, no colorbars."""
    out = []
    for ax in fig.axes:
        if not ax.axison or hasattr(ax, "_colorbar"):
            continue
        if ax.lines or ax.collections or ax.patches or ax.images or ax.containers:
            out.append(ax)
    return out


def figure_texts(fig) -> str:
    """Every visible text of the figure (titles, labels, notes, legend entries and titles)."""
    from matplotlib.text import Text
    return "\n".join(t.get_text() for t in fig.findobj(Text) if t.get_visible())


def bar_state(container: ErrorbarContainer):
    """"hidden" (every finite bar no longer than the symbol, in pixels), "shown", or None."""
    line, _, bars = container.lines
    if not bars:
        return None
    ax = line.axes
    has_marker = str(line.get_marker()).lower() not in ("none", "", " ")
    symbol = (line.get_markersize() if has_marker else 1.0) * ax.figure.dpi / 72.0
    longest = None
    for coll in bars:
        for seg in coll.get_segments():
            seg = np.asarray(seg, float)
            if len(seg) < 2 or not np.isfinite(seg).all():
                continue
            px = ax.transData.transform(seg)
            d = float(np.hypot(*(px[-1] - px[0])))
            longest = d if longest is None else max(longest, d)
    if longest is None:
        return None
    return "shown" if longest > symbol else "hidden"


def problems(fig) -> list:
    """What in ``fig`` breaks the rules (module docstring); [] when nothing does."""
    fig.draw_without_rendering()
    out = []
    if fig.get_suptitle().strip():
        out.append(f"figure title inside the figure: {fig.get_suptitle()[:60]!r}")
    for ax in fig.axes:
        for loc in ("left", "center", "right"):
            t = ax.get_title(loc=loc)
            if "\n" in t or printed(t) > LABEL_CHARS:
                out.append(f"panel title is not a label: {t!r}")
    for ax in all_axes(fig):
        for name in ("xaxis", "yaxis", "zaxis"):
            axis = getattr(ax, name, None)
            off = axis.get_offset_text() if axis is not None else None
            if off is not None and off.get_visible() and off.get_text().strip():
                label = axis.get_label().get_text()
                out.append(f"offset {off.get_text()!r} on an axis labelled {label!r}")
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    for lg in legends:
        glyphs = [a for a in lg.findobj(LineCollection)]
        if glyphs:
            out.append(f"legend with {len(glyphs)} error-bar glyph(s)")
    states = [bar_state(c) for ax in all_axes(fig) for c in ax.containers
              if isinstance(c, ErrorbarContainer)]
    states = [s for s in states if s is not None]
    said = HIDDEN_NOTE in figure_texts(fig)
    if "hidden" in states and not said:
        out.append("error bars hidden behind their symbols, and the figure does not say so")
    if states and "hidden" not in states and said:
        out.append("the figure says error bars hide, but every one shows")
    data = panels(fig)
    if len(data) == 1 and re.match(r"\s*\(a\)", data[0].get_title(loc="left")):
        out.append("a single panel carries the letter (a)")
    return out


def label_scale(label: str) -> float:
    """The factor the unit in brackets at the end of an axis label gives the tick numbers:
    "[%]" 0.01, "[$10^{-5}$]" 1e-5, "[$10^{-17}$ J]" 1e-17, "[MV/m]" or none 1."""
    m = re.search(r"\[([^\[\]]*)\]\s*$", label)
    unit = m.group(1).strip() if m else ""
    factor = 1.0
    p = re.match(r"^\$10\^\{?(-?\d+)\}?\$", unit)
    if p:
        factor = 10.0 ** int(p.group(1))
        unit = unit[p.end():].strip()
    if unit == "%":
        factor *= 0.01
    return factor


def read_value(ax, y, label=None) -> float:
    """A plotted ordinate ``y`` (data units) as a reader gets it from the tick labels and the
    axis label alone (``label``: the label to read, default the axes' own)."""
    ax.figure.draw_without_rendering()
    fmt = ax.yaxis.get_major_formatter()
    lo, hi = sorted(ax.get_ylim())
    ticks = [t for t in ax.yaxis.get_majorticklocs() if lo <= t <= hi and t != 0]
    fmt.set_locs(ax.yaxis.get_majorticklocs())
    loc = max(ticks, key=abs)
    text = fmt(loc).replace("\u2212", "-")
    shown = float(re.search(r"-?\d+(\.\d*)?(e-?\d+)?", text).group())
    return y * shown / loc * label_scale(label if label is not None else ax.get_ylabel())


def close(a, b, rel=1e-9) -> bool:
    return math.isclose(a, b, rel_tol=rel, abs_tol=0.0)
