"""The look of every figure: journal column widths, legible print sizes, TrueType fonts, panel
letters, parameters in math text, the boundary convention, and notes a reader needs.

- Widths are the journals' columns (:data:`SINGLE` 3.4 in, :data:`DOUBLE` 7.0 in); figures are
  drawn at print size, so the font sizes below are what the page shows (>= 7 pt everywhere).
- PDFs embed TrueType (Type 42) fonts, never Type 3 (``pdf.fonttype: 42``), as publishers ask.
- Panel letters (a), (b), ... are unique within a figure and start each panel's title; a
  figure of one panel has none. Panel titles are labels (:data:`LABEL_MAX` characters at most).
- No title or prose inside a figure: :func:`caption` attaches the title and the notes (the
  parameters, the conventions, what was cut), which ``make_figure`` writes beside the image as
  ``<name>.caption.md`` and into the PNG/PDF metadata.
- :func:`param_text` writes the fixed parameters in math text ($\\eta$, $\\varepsilon_p$,
  $Y$ = 0.1 MPa) and names the boundary convention, which decides signs (docs/boundaries.md).
- :func:`styled` finishes every figure (:mod:`pipeline.figures.finish`): one scaling per axis,
  error bars hidden behind their symbols said in the legend.

:func:`style` is the context every figure is drawn and saved in (``make_figure`` uses it; call
``with style(): fig.savefig(...)`` when saving a figure yourself).
"""
from __future__ import annotations

import contextlib
import math
import re

import matplotlib

from pipeline.figures.finish import finish, legend_handles

SINGLE = 3.4
"""Single-column width [in]."""
DOUBLE = 7.0
"""Double-column (full page) width [in]."""
MIN_FONT_PT = 7.0
"""Smallest font size used [pt] at print size."""

RC = {
    "pdf.fonttype": 42, "ps.fonttype": 42,              # TrueType in PDF/PS, no Type 3
    "font.family": "DejaVu Sans", "mathtext.fontset": "dejavusans",
    "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "figure.titlesize": 8,
    "legend.fontsize": 7, "legend.title_fontsize": 7,
    "xtick.labelsize": 7, "ytick.labelsize": 7,
    "axes.linewidth": 0.6, "xtick.major.width": 0.6, "ytick.major.width": 0.6,
    "xtick.minor.width": 0.5, "ytick.minor.width": 0.5,
    "xtick.major.size": 3, "ytick.major.size": 3, "xtick.direction": "in",
    "ytick.direction": "in", "lines.linewidth": 1.0, "lines.markersize": 4,
    "errorbar.capsize": 2, "legend.frameon": False, "legend.handlelength": 1.6,
    "legend.borderaxespad": 0.3, "legend.labelspacing": 0.3, "axes.titlelocation": "left",
    "savefig.dpi": 300, "figure.dpi": 150,
}


@contextlib.contextmanager
def style():
    """The rcParams of every figure (creation and saving)."""
    with matplotlib.rc_context(RC):
        yield


def styled(fn):
    """Decorator: draw the figure function inside :func:`style` and :func:`finish` it (one
    scaling per axis, hidden error bars said)."""
    import functools

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with style():
            return finish(fn(*args, **kwargs))
    return wrapper


def panel_title(ax, k: int | None, text: str = "") -> None:
    """Panel letter (a), (b), ... (k = 0, 1, ...; None: a figure's only panel, no letter) and a
    title, left-aligned above the panel."""
    if k is None:
        ax.set_title(text, loc="left")
        return
    letter = f"({'abcdefghijklmnopqrstuvwxyz'[k]})" if k < 26 else f"({k + 1})"
    ax.set_title(f"{letter} {text}".rstrip(), loc="left")


LABEL_MAX = 40
"""Most printed characters of a panel title: a label, not a sentence (the caption says more)."""


def printed_length(text: str) -> int:
    """Roughly the printed length of a text with math markup ($\\eta$ prints as one glyph)."""
    return len(re.sub(r"\\[A-Za-z]+|[${}_^]", lambda m: "x" if len(m.group()) > 1 else "",
                      text))


def caption(fig, title: str, *notes: str) -> None:
    """Attach the caption of ``fig``: its title (one sentence) and notes (the parameters, the
    conventions, what was cut), written beside the image as ``<name>.caption.md`` and into
    its metadata by ``make_figure``, never drawn inside the figure. Empty notes are dropped;
    a note may hold several lines."""
    lines = [str(title).strip()] + [ln.strip() for n in notes if n
                                    for ln in str(n).split("\n") if ln.strip()]
    fig._pipeline_caption = lines


def caption_lines(fig) -> list:
    """The caption of ``fig`` as a list of lines (title first); [] when it has none."""
    return list(getattr(fig, "_pipeline_caption", []))


def caption_markdown(name: str, fig) -> str:
    """The sidecar ``<name>.caption.md``: the figure's name and title, then one paragraph per
    note (math in $...$ as in the figure)."""
    lines = caption_lines(fig)
    if not lines:
        return f"**{name}.**\n"
    head = f"**{name}.** {lines[0]}"
    return "\n\n".join([head] + lines[1:]) + "\n"


def si_text(value: float, unit: str) -> str:
    """``0.1 MPa``, ``300 Pa``, ``250 MV/m``: a value with an SI prefix (3 significant digits)."""
    v = float(value)
    if v == 0 or not math.isfinite(v):
        return f"{v:g} {unit}"
    prefixes = ((1e9, "G"), (1e6, "M"), (1e3, "k"), (1.0, ""), (1e-3, "m"), (1e-6, "µ"),
                (1e-9, "n"))
    for factor, p in prefixes:
        if abs(v) >= factor:
            return f"{v / factor:.3g} {p}{unit}"
    return f"{v:.3g} {unit}"


def sci_text(value: float) -> str:
    """``$1.15 \\times 10^{-4}$``: a dimensionless number in math text, 3 significant digits
    (plain below 10^3 and above 10^-2)."""
    v = float(value)
    if v == 0 or not math.isfinite(v) or 1e-2 <= abs(v) < 1e3:
        return f"{v:.3g}".replace("-", "\u2212")
    e = math.floor(math.log10(abs(v)))
    m = v / 10**e
    if round(abs(m), 2) >= 10:
        m, e = m / 10, e + 1
    return rf"${m:.3g} \times 10^{{{e}}}$"


def _number_text(v) -> str:
    return f"{float(v):.3g}"


_MATH = {"eta": r"\eta", "eps_p": r"\varepsilon_p", "eps_m": r"\varepsilon_m", "N": "N",
         "delta": r"\delta", "ell": r"\ell", "sigma": r"\sigma"}

BOUNDARY_NOTE = {
    "vacuum-box-center": "vacuum-box-center reproduces the paper's numbers but is not the stress "
                         "of any real sample (docs/boundaries.md)",
}


def param_text(get, names, *, dims=()) -> str:
    """The fixed parameters ``names`` in math text, e.g. ``$Y$ = 0.1 MPa, $\\eta$ = 0.0083``;
    ``get(name)`` returns a value or None; names in ``dims`` (grid axes) are left out.
    ``boundary`` is written as a word (its name in docs/boundaries.md)."""
    parts = []
    for n in names:
        if n in dims:
            continue
        v = get(n)
        if v is None:
            continue
        try:
            if n == "Y":
                # moduli from 0.1 MPa up in MPa/GPa, as the literature writes them
                y = float(v)
                parts.append("$Y$ = " + (si_text(y, "Pa") if y < 1e5 or y >= 1e9
                                         else f"{y / 1e6:.3g} MPa"))
            elif n == "E":
                parts.append(f"$E$ = {float(v) / 1e6:.4g} MV/m")
            elif n == "sigma":
                parts.append(rf"$\sigma$ = {si_text(v, 'm')}")
            elif n == "boundary":
                parts.append(f"boundary {v}")
            elif n == "N":
                parts.append(f"$N$ = {int(float(v))}")
            else:
                parts.append(f"${_MATH.get(n, n)}$ = {_number_text(v)}")
        except (TypeError, ValueError):
            parts.append(f"{n} = {v}")
    return ", ".join(parts)


def boundary_notes(boundaries) -> str:
    """The notes (one line each) that the boundary conventions shown need."""
    return "\n".join(BOUNDARY_NOTE[b] for b in dict.fromkeys(map(str, boundaries))
                     if b in BOUNDARY_NOTE)


def add_legend_note(legend, text: str, ax=None) -> None:
    """Append a line to a legend's title (or, without a legend, a note in the axes corner)."""
    if legend is not None:
        old = legend.get_title().get_text()
        legend.set_title(f"{old}\n{text}" if old else text)
    elif ax is not None:
        ax.text(0.98, 0.02, text, transform=ax.transAxes, ha="right", va="bottom",
                fontsize=MIN_FONT_PT)


def figure_legend(fig, axes, *, ncols: int | None = None, title: str | None = None, first=()):
    """One legend under the panels with every labelled entry of ``axes`` (first occurrence of
    each label; the labels in ``first`` lead, in that order), instead of a legend over one
    panel's data."""
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    rank = {lab: i for i, lab in enumerate(first)}
    order = sorted(range(len(labels)), key=lambda i: (rank.get(labels[i], len(rank)), i))
    handles, labels = legend_handles([handles[i] for i in order]), [labels[i] for i in order]
    if not handles:
        return None
    if ncols is None:  # what fits the width at 7 pt
        ncols = 2 if fig.get_figwidth() < 0.75 * DOUBLE else 4
    return fig.legend(handles, labels, loc="outside lower center",
                      ncols=min(ncols, len(handles)), title=title)
