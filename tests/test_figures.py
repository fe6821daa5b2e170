"""Figures from stored cubes: synthetic cubes with the store schema, analytic helper checks."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import matplotlib
import numpy as np
import pytest
import xarray as xr
from matplotlib.text import Text
from numpy.testing import assert_allclose

from pipeline import cli
from pipeline import figures
from pipeline.campaign import load_campaign
from pipeline.figures.style import DOUBLE, MIN_FONT_PT, SINGLE, caption_lines, style
from pipeline.figures.make import make_figure
from pipeline.analysis.cubes import locate_extrema, seed_mean, zero_crossings

from figure_cubes import (BND, CUBES, _ds, cube_fig4, cube_fig6, cube_fig7, cube_fig8, cube_fig10,
                          cube_fig11, cube_solver_convergence)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DPI = 50  # small PNGs keep the suite fast; the layout is the same at any dpi


# ------------------------------------------------------------------------------ helpers
def test_zero_crossings_sine():
    # sin(pi x) on [0.05, 3.95] crosses at 1, 2, 3; linear interpolation error is O(h^2).
    x = np.linspace(0.05, 3.95, 400)
    assert_allclose(zero_crossings(x, np.sin(np.pi * x)), [1, 2, 3], atol=1e-3)


def test_zero_crossings_linear_exact_and_touching():
    x = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    assert_allclose(zero_crossings(x, 2 * x - 3), [1.5], atol=1e-12)  # exact for a line
    # (x-2)^2 touches zero at a sample without a sign change: no crossing.
    assert zero_crossings(x, (x - 2) ** 2).size == 0
    # an exact zero sample between opposite signs counts once.
    assert_allclose(zero_crossings(x, x - 2), [2.0])
    # NaNs are skipped.
    y = np.array([-1.0, np.nan, 1.0, 1.0, 1.0])
    assert_allclose(zero_crossings(x, y), [1.0])


def test_locate_extrema_cubic_product():
    # U = (l-0.8)(l-1.6)(l-2): U' = 3l^2 - 8.8l + 6.08, stationary points (8.8 -+ sqrt(4.48))/6
    ell = np.linspace(0.4, 2.5, 43)
    U = (ell - 0.8) * (ell - 1.6) * (ell - 2.0)
    mx, mn = locate_extrema(ell, U)
    lmax, lmin = (8.8 - np.sqrt(4.48)) / 6, (8.8 + np.sqrt(4.48)) / 6
    assert mx.shape == (1, 2) and mn.shape == (1, 2)
    assert_allclose(mx[0, 0], lmax, atol=1e-3)
    assert_allclose(mn[0, 0], lmin, atol=1e-3)
    Uf = lambda l: (l - 0.8) * (l - 1.6) * (l - 2.0)  # noqa: E731
    assert_allclose([mx[0, 1], mn[0, 1]], [Uf(lmax), Uf(lmin)], atol=1e-6)


def test_locate_extrema_non_polynomial():
    # U = -exp(-(l-0.7664)^2/0.05) + 0.5 exp(-(l-1.6565)^2/0.1) ... a smooth non-cubic curve
    # with a minimum near 0.7664 and a maximum near 1.6565 (the paper's BCC values, swapped
    # role); the stationary points are computed independently by bisection on U'.
    def U(l):
        return -np.exp(-((l - 0.7664) ** 2) / 0.05) + 0.5 * np.exp(-((l - 1.6565) ** 2) / 0.1)

    def dU(l, h=1e-6):
        return (U(l + h) - U(l - h)) / (2 * h)

    def bisect(a, b):
        for _ in range(80):
            m = 0.5 * (a + b)
            a, b = (m, b) if np.sign(dU(m)) == np.sign(dU(a)) else (a, m)
        return 0.5 * (a + b)

    ell = np.linspace(0.4, 2.5, 43)
    mx, mn = locate_extrema(ell, U(ell))
    assert_allclose(mn[:, 0], [bisect(0.6, 0.9)], atol=1e-3)
    assert_allclose(mx[:, 0], [bisect(1.4, 1.9)], atol=1e-3)


def test_locate_extrema_monotonic_has_none():
    mx, mn = locate_extrema(np.linspace(0, 1, 11), np.linspace(0, 1, 11) ** 2)
    assert mx.shape == (0, 2) and mn.shape == (0, 2)


def test_seed_mean_standard_error():
    da = xr.DataArray([[1.0, 3.0], [2.0, np.nan]], dims=("E", "seed"))
    m, e = seed_mean(da)
    assert_allclose(m.values, [2.0, 2.0])
    # std(ddof=1) of (1, 3) is sqrt(2); over sqrt(2) gives 1. One seed: 0.
    assert_allclose(e.values, [1.0, 0.0])
    err = xr.DataArray([[0.3, 0.4], [0.1, 0.1]], dims=("E", "seed"))
    m, e = seed_mean(da, err)
    assert_allclose(e.values[0], np.sqrt(1.0 + (0.09 + 0.16) / 4))


# ------------------------------------------------------------------------------ cubes
def _check_outputs(paths, results, name):
    assert {Path(p) for p in paths} == {results / "figures" / f"{name}.png",
                                        results / "figures" / f"{name}.pdf",
                                        results / "figures" / f"{name}.caption.md"}
    png = (results / "figures" / f"{name}.png").read_bytes()
    pdf = (results / "figures" / f"{name}.pdf").read_bytes()
    assert png.startswith(PNG_MAGIC) and len(png) > 2000
    assert pdf.startswith(b"%PDF") and len(pdf) > 1000


@pytest.mark.parametrize("name", sorted(CUBES))
def test_make_figure_from_synthetic_cube(tmp_path, name):
    CUBES[name]().to_netcdf(tmp_path / f"{name}.nc")
    _check_outputs(make_figure(name, tmp_path, dpi=DPI), tmp_path, name)


def test_convergence_with_solver_settings(tmp_path):
    cube_solver_convergence().to_netcdf(tmp_path / "convergence.nc")
    _check_outputs(make_figure("convergence", tmp_path, dpi=DPI), tmp_path, "convergence")


def test_fig10_from_stored_energy_when_no_strain_pd(tmp_path):
    cube_fig10(with_pd=False).to_netcdf(tmp_path / "fig10.nc")
    _check_outputs(make_figure("fig10", tmp_path, dpi=DPI), tmp_path, "fig10")


def test_fig6_labels_and_legend():
    fig = figures.fig6(cube_fig6())
    ax = fig.axes[0]
    # strain in % or, for strains under 0.01 %, in a power of ten (one scaling, no offset)
    assert ax.get_xlabel() == "$E$ [MV/m]"
    assert re.fullmatch(r"strain \$\\Sigma_z\$ \[(%|\$10\^\{-\d+\}\$)\]", ax.get_ylabel())
    labels = [t.get_text() for t in fig.legends[0].get_texts()]  # one legend under the panels
    assert labels[:4] == ["SC", "BCC", "FCC", "random"]
    # the Maxwell strain: a line when comparable, else its value (tests/test_figure_rules.py)
    assert "Maxwell" in fig.legends[0].get_title().get_text() + " ".join(labels)
    assert any("no equilibrium" in t for t in labels)  # the clamped point is flagged


def test_fig4_states_exaggeration():
    fig = figures.fig4(cube_fig4())
    # the factor beside the panel, the word in the caption
    assert any("displacements \u00d7" in ax.get_title(loc="left") for ax in fig.axes)
    assert any("exaggerated" in line for line in caption_lines(fig))


def test_missing_store_message(tmp_path):
    with pytest.raises(FileNotFoundError) as info:
        make_figure("fig10", tmp_path)
    assert "no stored results for fig10: run `python -m pipeline campaign fig10.yaml` first" \
        in str(info.value)


def test_all_skips_missing(tmp_path, capsys):
    cube_fig7().to_netcdf(tmp_path / "fig7.nc")
    cube_fig11().to_netcdf(tmp_path / "fig11.nc")
    paths = make_figure("all", tmp_path, dpi=DPI)
    assert sorted(Path(p).name for p in paths) == ["fig11.caption.md", "fig11.pdf", "fig11.png",
                                                   "fig7.caption.md", "fig7.pdf", "fig7.png"]
    err = capsys.readouterr().err
    assert "skipped" in err and "fig10" in err and "fig6" in err


def test_unknown_cube_gets_generic_figure(tmp_path):
    cube_fig7().to_netcdf(tmp_path / "quickstart.nc")
    _check_outputs(make_figure("quickstart", tmp_path, dpi=DPI), tmp_path, "quickstart")


CAMPAIGNS = sorted((Path(__file__).resolve().parents[1] / "campaigns").glob("*.yaml"))


@pytest.mark.parametrize("path", CAMPAIGNS, ids=[p.name for p in CAMPAIGNS])
def test_campaign_files_validate(path):
    c = load_campaign(path)
    assert c.name == path.stem  # the cube (and figure) name is the file's stem


def test_every_figure_has_a_campaign():
    stems = {p.stem for p in CAMPAIGNS}
    assert set(figures.FIGURES) <= stems


# ------------------------------------------------------------------------------ print quality
def _figure(name):
    with style():
        return figures.figure_function(name)(CUBES[name]())


def _texts(fig):
    return [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]


@pytest.mark.parametrize("name", sorted(CUBES))
def test_print_size_and_legible_fonts(name):
    fig = _figure(name)
    assert fig.get_figwidth() in (SINGLE, DOUBLE)  # a journal column or the full page
    small = [(t.get_text()[:30], t.get_fontsize()) for t in _texts(fig)
             if t.get_fontsize() < MIN_FONT_PT]
    assert not small  # every text >= 7 pt at print size


@pytest.mark.parametrize("name", sorted(CUBES))
def test_panel_letters_are_unique(name):
    fig = _figure(name)
    letters = [m.group(1) for ax in fig.axes
               for m in [re.match(r"\((\w)\) ", ax.get_title(loc="left"))] if m]
    assert len(letters) == len(set(letters))
    assert letters == sorted(letters)  # (a), (b), ... in drawing order


def test_fig10_letters_run_over_every_panel():
    fig = _figure("fig10")  # 2 boundaries x 3 lattices
    letters = [ax.get_title(loc="left")[:3] for ax in fig.axes if ax.get_title(loc="left")]
    assert letters == [f"({c})" for c in "abcdef"]


def _all_text(fig):
    """The caption (where the old in-figure title went) and the panel titles."""
    return " ".join(caption_lines(fig) + [ax.get_title(loc="left") for ax in fig.axes])


@pytest.mark.parametrize("name", ["fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10",
                                  "paper-scale"])
def test_boundary_convention_is_named(name):
    text = _all_text(_figure(name))
    # the fixed convention of the cube (attr) or each value of its boundary axis
    cube = CUBES[name]()
    wanted = (list(cube["boundary"].values) if "boundary" in cube.dims
              else [cube.attrs["boundary"]])
    for b in wanted:
        assert f"boundary {b}" in text or f"boundary: {b}" in text or f", {b}" in text


def test_vacuum_box_center_carries_its_warning():
    text = _all_text(_figure("fig9"))  # fig9's cube has a vacuum-box-center panel
    assert "not the stress of any real sample" in text
    assert "not the stress" not in _all_text(_figure("fig7"))  # vacuum-box only


def test_parameters_in_math_text():
    title = _all_text(_figure("fig6"))
    assert r"$\eta$ = 0.0083" in title and r"$\varepsilon_p$ = 100" in title
    assert "$Y$ = 0.1 MPa" in title


def test_fig7_uses_log_axes_so_the_small_eta_curve_is_visible():
    fig = _figure("fig7")
    ax = fig.axes[0]
    assert ax.get_yscale() == "log" and ax.get_xscale() == "log"
    # the eta = 0.0083 curve spans a decade and a half of the axis, not a sliver at zero
    lo, hi = ax.get_ylim()
    small = 1e-4 * 100 * (np.array([50e6, 250e6]) / 250e6) ** 2  # cube_fig7, eta = 0.0083, %
    assert np.log10(small[1] / small[0]) / np.log10(hi / lo) > 0.3


def test_fig10_crossings_are_one_list_per_panel():
    fig = _figure("fig10")
    for ax in fig.axes:
        lists = [t.get_text() for t in ax.texts if "= 0 at" in t.get_text()]
        # cube_fig10: BCC and FCC have two crossings each, SC none (d/dl of -1/l^3 + ...)
        assert len(lists) <= 1


def test_note_where_error_bars_hide_behind_symbols():
    cube = cube_fig8()
    cube["strain_err"][:] = 1e-12  # far below a symbol's height
    fig = figures.fig8(cube.isel(seed=[0]))  # one seed: only the stored errors
    assert "error bars smaller than the symbols" in fig.axes[0].get_legend().get_title().get_text()
    big = cube_fig8()
    big["strain_err"][:] = 5e-5  # a quarter of the plotted range
    fig = figures.fig8(big.isel(seed=[0]))
    assert "smaller than the symbols" not in fig.axes[0].get_legend().get_title().get_text()


def _has_type3(pdf: bytes) -> bool:
    return re.search(rb"/Subtype\s*/Type3", pdf) is not None


def test_pdfs_embed_truetype_not_type3(tmp_path):
    for name in ("fig6", "fig9", "fig11"):
        CUBES[name]().to_netcdf(tmp_path / f"{name}.nc")
        make_figure(name, tmp_path, formats=("pdf",), dpi=DPI)
        pdf = (tmp_path / "figures" / f"{name}.pdf").read_bytes()
        assert not _has_type3(pdf) and b"/FontFile2" in pdf  # embedded TrueType
        if shutil.which("pdffonts"):
            out = subprocess.run(["pdffonts", str(tmp_path / "figures" / f"{name}.pdf")],
                                 capture_output=True, text=True, check=True).stdout
            types = [line.split()[1:3] for line in out.splitlines()[2:]]
            assert types and all(t == ["CID", "TrueType"] for t in types), out
    # the detector detects: the same figure with matplotlib's default Type 3 fonts
    fig = _figure("fig6")
    with matplotlib.rc_context({"pdf.fonttype": 3}):
        fig.savefig(tmp_path / "type3.pdf")
    assert _has_type3((tmp_path / "type3.pdf").read_bytes())


# ------------------------------------------------------------------------------ figure all
def test_all_draws_the_rest_past_a_cube_it_cannot_draw(tmp_path, capsys):
    cube_fig7().to_netcdf(tmp_path / "fig7.nc")
    (tmp_path / "fig8.nc").write_bytes(b"not a netCDF file")          # unreadable
    xr.Dataset({"x": ("i", [1.0])}).to_netcdf(tmp_path / "odd.nc")    # nothing to plot
    written, failed, skipped = figures.make_all(tmp_path, dpi=DPI)
    assert sorted(p.name for p in written) == ["fig7.caption.md", "fig7.pdf", "fig7.png"]
    assert set(failed) == {"fig8", "odd"}
    assert "cannot read the cube" in failed["fig8"] and "fig6" in skipped
    assert cli.main(["figure", "all", "--results", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "figure fig8:" in err and "figure odd:" in err and "2 figure(s) failed" in err


def test_unknown_name_lists_the_figures(tmp_path):
    cube_fig7().to_netcdf(tmp_path / "mine.nc")
    with pytest.raises(FileNotFoundError) as info:
        make_figure("fgi7", tmp_path)
    msg = str(info.value)
    assert "no figure or stored cube named 'fgi7'" in msg
    assert "fig4, fig5, fig6" in msg and "mine" in msg


def test_figure_help_lists_the_names(capsys):
    with pytest.raises(SystemExit):
        cli.main(["figure", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert all(n in out for n in figures.FIGURES)


def test_the_light_name_list_is_the_registry():
    # the parser lists figure_names.FIGURE_NAMES so as not to import matplotlib on every call
    from pipeline.figures.names import FIGURE_NAMES
    assert FIGURE_NAMES == tuple(figures.FIGURES)


def test_the_command_line_parser_imports_no_plotting_or_pandas():
    code = ("import sys; from pipeline import cli; cli.build_parser(); "
            "print(sorted(m for m in ('matplotlib', 'pandas', 'xarray', 'numba', 'dask') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[1], check=True).stdout.strip()
    assert out == "[]"


def test_generic_figure_facets_every_remaining_dim():
    ell = np.array([0.8, 1.0, 1.25])
    E = np.array([50e6, 150e6, 250e6])
    lat = (["sc", "bcc"], "", "lattice")
    U = np.arange(2 * 2 * 3 * 3, dtype=float).reshape(2, 2, 3, 3) * 1e-20
    cube = _ds({"lattice": lat, "boundary": BND, "E": (E, "V/m", "field"),
                "ell": (ell, "", "c/a")}, {"U_el": (("lattice", "boundary", "E", "ell"), U, "J")},
               campaign="quickstart")
    fig = figures.fig_generic(cube)
    titles = [ax.get_title(loc="left") for ax in fig.axes if ax.get_title(loc="left")]
    assert len(titles) == 2 * 3  # one panel per boundary x ell, lines per lattice
    assert titles[0] == r"(a) tinfoil, $\ell$ = 0.8"
    assert titles[-1] == r"(f) vacuum-box, $\ell$ = 1.25"
    cap = " ".join(caption_lines(fig))
    assert "electrostatic energy per particle" in cap and "one line per lattice" in cap
    assert r"boundary x $\ell$" in cap


# ------------------------------------------------------------------------------ symlinks
def test_figures_never_write_through_a_planted_link(tmp_path):
    cube_fig7().to_netcdf(tmp_path / "fig7.nc")
    (tmp_path / "figures").mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    for fmt in ("png", "pdf"):
        os.symlink(victim, tmp_path / "figures" / f"fig7.{fmt}")
    make_figure("fig7", tmp_path, dpi=DPI)
    assert victim.read_text() == "keep me"
    for fmt in ("png", "pdf"):
        out = tmp_path / "figures" / f"fig7.{fmt}"
        assert not out.is_symlink() and out.stat().st_size > 1000
    # a planted figures/ directory link is refused, not followed
    other = tmp_path / "elsewhere"
    other.mkdir()
    shutil.rmtree(tmp_path / "figures")
    os.symlink(other, tmp_path / "figures")
    with pytest.raises(OSError, match="symbolic link"):
        make_figure("fig7", tmp_path, dpi=DPI)
    assert not any(other.iterdir())
