"""Figures a journal takes as they are (issue 18, item 7), checked on every registered figure
and on the generic figure of a user's campaign, from synthetic cubes with known values:

- no title or prose inside a figure; the caption goes to ``<name>.caption.md`` and the image's
  metadata, and says what the old in-figure title said;
- one scaling per axis: no offset text, and a plotted value read back through the tick labels
  and the axis label alone is the stored value;
- error bars visible, or the figure says they hide behind the symbols; no legend glyph shows a
  bar;
- panel letters only where there are panels; symbols ($\\ell$, $\\Sigma_z$, E in MV/m);
- fig6's Maxwell strain on the strain axis when comparable, else written, never on a second
  axis where a curve 2000 times smaller lies on top of it.
"""
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline import figures
from pipeline.figures.make import make_figure
from pipeline.figures.style import caption_lines, style

from figure_cubes import (ALL_CUBES, BND, _ds, cube_fig5, cube_fig6, cube_fig7, cube_fig10,
                          cube_user_strain)
from figure_rules import (HIDDEN_NOTE, all_axes, figure_texts, panels, problems, read_value)

DPI = 50


def _draw(name, cube=None):
    with style():
        return figures.figure_function(name)(cube if cube is not None else ALL_CUBES[name]())


def _line(ax, **match):
    """The one Line2D of ``ax`` whose properties match (color, marker, ...)."""
    found = [ln for ln in ax.lines if all(getattr(ln, f"get_{k}")() == v
                                          for k, v in match.items()) and len(ln.get_xdata())]
    assert len(found) == 1, (match, len(found))
    return found[0]


@pytest.mark.parametrize("name", sorted(ALL_CUBES))
def test_every_figure_keeps_the_journal_rules(name):
    fig = _draw(name)
    assert problems(fig) == []
    assert caption_lines(fig), "no caption"


# ------------------------------------------------------------------------------ one scaling
def test_fig6_strain_reads_back_as_stored():
    """cube_fig6: SC, tin-foil, 250 MV/m is -1e-4 in seed 0 (seed 1 is clamped, not in the
    mean); read through the ticks and the label only, the plotted point gives that number."""
    fig = _draw("fig6")
    ax = fig.axes[0]
    sc = _line(ax, color="black", marker="^", linestyle="-")
    y = float(np.asarray(sc.get_ydata(), float)[-1])
    assert read_value(ax, y) == pytest.approx(-1e-4, rel=1e-9)
    assert not ax.yaxis.get_offset_text().get_text()


def test_fig5_strain_reads_back_as_stored():
    cube = cube_fig5()
    cube["strain_t"] = cube["strain_t"] * 1e-3          # 1.2e-4: a small strain, scaled once
    cube["strain"] = cube["strain"] * 1e-3
    fig = _draw("fig5", cube)
    ax = fig.axes[1]
    line = _line(ax, color="black", linestyle="-")
    y = float(np.asarray(line.get_ydata(), float)[-1])
    assert read_value(ax, y) == pytest.approx(float(cube["strain_t"][-1]), rel=1e-9)


def test_user_campaign_strain_and_energy_read_back_as_stored():
    cube = cube_user_strain()
    fig = _draw("my-campaign", cube)
    ax = panels(fig)[0]
    bcc = _line(ax, color="red")
    want = float(cube["strain"].sel(lattice="bcc").isel(E=-1).mean("seed"))   # 2.01e-6
    assert read_value(ax, float(bcc.get_ydata()[-1])) == pytest.approx(want, rel=1e-9)
    energy = _facet_cube()
    fig = _draw("quickstart", energy)
    ax = fig.axes[0]                                     # tinfoil, ell = 0.8: sc, bcc lines
    bcc = _line(ax, color="red")
    want = float(energy["U_el"].sel(lattice="bcc", boundary="tinfoil", ell=0.8).isel(E=-1))
    assert read_value(ax, float(bcc.get_ydata()[-1])) == pytest.approx(want, rel=1e-9)


# ------------------------------------------------------------------------------ fig6's Maxwell
def _green(ax):
    return [ln for ln in ax.lines if ln.get_color() == "green" and len(ln.get_xdata())]


def test_fig6_maxwell_off_scale_is_written_not_drawn_on_a_second_axis():
    cube = cube_fig6()
    fig = _draw("fig6", cube)
    assert not any(_green(ax) for ax in all_axes(fig))
    assert not any("Maxwell" in ax.get_ylabel() for ax in fig.axes)   # no Maxwell axis
    # eqn 47 as stored: -4.42e-17 (V/m)^-2 x (250 MV/m)^2 = -2.7625 = -276 %
    title = fig.legends[0].get_title().get_text()
    assert "off scale" in title and "\u2212276 % at 250 MV/m" in title
    biggest = float(abs(cube["strain"].where(cube["status"] == "converged")
                        .mean("seed")).max())
    factor = float(f"{2.7625 / biggest:.3g}")            # 3 significant digits: 13,500
    assert any(f"{factor:,.0f} times the largest strain" in line for line in caption_lines(fig))


def test_fig6_maxwell_comparable_shares_the_strain_axis():
    cube = cube_fig6()
    cube["strain_maxwell"] = -3.2e-21 * cube["E"] ** 2       # -2e-4 at 250 MV/m
    fig = _draw("fig6", cube)
    data = [ax for ax in fig.axes if ax.get_title(loc="left").startswith("(")]
    assert len(data) == 2
    for ax in data:
        (line,) = _green(ax)
        assert line.get_linestyle() == "--"
        assert read_value(ax, float(line.get_ydata()[-1]),
                          label=data[0].get_ylabel()) == pytest.approx(-2e-4, rel=1e-9)
    assert "off scale" not in fig.legends[0].get_title().get_text()
    assert problems(fig) == []


# ------------------------------------------------------------------------------ error bars
def test_fig10_says_its_error_bars_hide_and_not_when_they_show():
    fig = _draw("fig10")                                 # strain_err 1e-6: under the symbols
    assert HIDDEN_NOTE in fig.legends[0].get_title().get_text()
    big = cube_fig10()
    big["strain_err"] = 0.3 * abs(big["strain"]).max() + 0 * big["strain_err"]
    fig = _draw("fig10", big)
    assert HIDDEN_NOTE not in figure_texts(fig)
    assert problems(fig) == []


def test_the_rule_check_catches_what_it_checks():
    """The checker of figure_rules finds an offset text, a legend bar glyph, hidden bars without
    a note, a title sentence and a single lettered panel when they are there."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=(3.4, 2.5))
    ax = fig.subplots()
    ax.errorbar([1, 2, 3], [1e-5, 2e-5, 3e-5], yerr=[1e-9] * 3, marker="o", label="x")
    ax.legend()
    ax.set_title("(a) a title that is a whole sentence, far longer than a label", loc="left")
    fig.suptitle("a prose title")
    found = " | ".join(problems(fig))
    for what in ("figure title", "not a label", "offset", "error-bar glyph", "does not say",
                 "single panel"):
        assert what in found, what


# ------------------------------------------------------------------------------ panels, symbols
def _facet_cube():
    ell = np.array([0.8, 1.0, 1.25])
    E = np.array([50e6, 150e6, 250e6])
    U = -np.arange(1, 1 + 2 * 2 * 3 * 3, dtype=float).reshape(2, 2, 3, 3) * 1e-20
    return _ds({"lattice": (["sc", "bcc"], "", "lattice"), "boundary": BND,
                "E": (E, "V/m", "field"), "ell": (ell, "", "c/a")},
               {"U_el": (("lattice", "boundary", "E", "ell"), U, "J")}, campaign="quickstart")


def test_a_single_panel_has_no_letter():
    for name, cube in (("my-campaign", cube_user_strain()), ("fig7", cube_fig7())):
        fig = _draw(name, cube)
        (ax,) = panels(fig)
        assert not re.match(r"\s*\(a\)", ax.get_title(loc="left")), name


def test_user_campaign_figure_writes_symbols_not_names():
    fig = _draw("quickstart", _facet_cube())
    text = figure_texts(fig)
    assert not re.search(r"(?<!\\)\bell\b", text)        # $\ell$, never the word ell
    titles = [ax.get_title(loc="left") for ax in panels(fig)]
    assert titles[0] == r"(a) tinfoil, $\ell$ = 0.8"
    assert all(ax.get_xlabel() == "$E$ [MV/m]" for ax in panels(fig))
    fig.draw_without_rendering()
    ticks = [float(t.get_text().replace("\u2212", "-")) for t in fig.axes[0].get_xticklabels()
             if t.get_text()]
    assert 250 <= max(ticks) <= 300                      # 50 ... 250 MV/m, not 2.5e8 V/m
    cap = " ".join(caption_lines(fig))
    assert "one line per lattice" in cap and r"one panel per boundary x $\ell$" in cap
    fig = _draw("my-campaign", cube_user_strain())
    text = figure_texts(fig)
    assert "L_z" not in text and "(L_z" not in " ".join(ax.get_title() for ax in fig.axes)
    assert r"$\Sigma_z$" in panels(fig)[0].get_ylabel()
    assert r"$\Sigma_z = (L_z - L_{z,0})/L_{z,0}$" in caption_lines(fig)[0]


# ------------------------------------------------------------------------------ captions
def test_caption_sidecar_carries_the_old_title(tmp_path):
    cube_fig10().to_netcdf(tmp_path / "fig10.nc")
    paths = make_figure("fig10", tmp_path, dpi=DPI)
    side = tmp_path / "figures" / "fig10.caption.md"
    assert side in paths
    text = side.read_text(encoding="utf-8")
    assert text.startswith("**fig10.** Fig. 10: strain vs initial distortion")
    assert r"$\eta$ = 0.0083" in text and "$E$ = 250 MV/m" in text
    pdf = (tmp_path / "figures" / "fig10.pdf").read_bytes()
    png = (tmp_path / "figures" / "fig10.png").read_bytes()
    assert b"Fig. 10: strain vs initial distortion" in pdf and b"/Subject" in pdf
    assert b"Description" in png and b"Fig. 10: strain vs initial distortion" in png
    from figure_cubes import cube_fig9
    cube_fig9().to_netcdf(tmp_path / "fig9.nc")     # a vacuum-box-center panel: its warning
    make_figure("fig9", tmp_path, dpi=DPI)
    assert "not the stress of any real sample" in (tmp_path / "figures" / "fig9.caption.md"
                                                    ).read_text(encoding="utf-8")


def test_figure_command_writes_image_and_caption(tmp_path):
    cube_fig7().to_netcdf(tmp_path / "fig7.nc")
    out = subprocess.run([sys.executable, "-m", "pipeline", "figure", "fig7", "--results",
                          str(tmp_path)], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.returncode == 0, out.stderr
    printed = sorted(Path(p).name for p in out.stdout.split())
    assert printed == ["fig7.caption.md", "fig7.pdf", "fig7.png"]
