"""Campaign parsing and validation: defaults, grid forms, and a table of refused files."""
from __future__ import annotations

import math
import re
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import yaml

from pipeline import cli
from pipeline.campaign import PARAMS, load_campaign, parse_campaign, resolve_path
from pipeline.campaign.checks import ETA_MAX, nearest_neighbour_distance
from pipeline.errors import CampaignError


def test_defaults_are_the_papers():
    c = parse_campaign("scene: energy\nname: d\n")
    f = c.fixed
    assert f["E"] == 250e6 and f["eta"] == 0.0083 and f["Y"] == 0.1e6
    assert f["eps_p"] == 100.0 and f["eps_m"] == 2.0 and f["sigma"] == 200e-9
    assert f["dt"] == 380e-12 and f["delta"] == 0.0 and f["ell"] == 1.0
    assert f["boundary"] == "tinfoil" and f["method"] == "quasistatic"  # docs/boundaries.md
    assert f["induction"] is False and f["accuracy"] == 1e-5 and f["seed"] == 0
    assert c.axes == {} and c.shape == () and c.size == 1
    for spec in PARAMS.values():  # every default passes its own validator
        assert spec.check(spec.default) == spec.default
        assert spec.units and spec.long_name and spec.source


def test_grid_forms_and_order():
    c = parse_campaign("""
        scene: energy
        name: g
        grid:
          lattice: [sc, fcc]
          E: {start: 0, stop: 2.0e8, num: 3}
          ell: {start: 0.5, stop: 1.0, step: 0.25}
        params: {N: 128, boundary: tinfoil}
        seeds: 2
    """.replace("\n        ", "\n"))
    assert c.dims == ("lattice", "E", "ell", "seed")
    assert c.axes["E"] == [0.0, 1e8, 2e8]
    assert c.axes["ell"] == [0.5, 0.75, 1.0]
    assert c.axes["seed"] == [0, 1]
    assert c.shape == (2, 3, 3, 2)
    assert c.fixed["N"] == 128 and c.fixed["boundary"] == "tinfoil"
    assert "E" not in c.fixed


def test_step_range_includes_stop_without_float_drift():
    c = parse_campaign("scene: energy\nname: s\ngrid:\n  eta: {start: 0.1, stop: 0.3, step: 0.1}\n")
    assert c.axes["eta"] == [0.1, 0.2, 0.3]


def test_numbers_written_like_1e_5_are_numbers():
    # PyYAML reads 1e-5 (no dot) as a string; the schema accepts it as the number it means
    c = parse_campaign("scene: energy\nname: s\nparams:\n  accuracy: 1e-4\n  E: 200000000\n")
    assert c.fixed["accuracy"] == 1e-4 and isinstance(c.fixed["E"], float)


def test_bare_names_resolve_in_campaigns_dir():
    assert resolve_path("quickstart.yaml").resolve() == resolve_path("quickstart").resolve()
    assert resolve_path("quickstart").parent.name == "campaigns"
    assert load_campaign("quickstart").name == "quickstart"


@pytest.mark.parametrize("kind,expected", [
    ("sc", 1.0), ("bcc", math.sqrt(3) / 2), ("fcc", 1 / math.sqrt(2))])
def test_nearest_neighbour_distance_undistorted(kind, expected):
    # r_p = (gamma V_p / eta)^(1/3); nn = r_p, sqrt(3)/2 r_p, r_p/sqrt(2)
    sigma, eta = 200e-9, 0.0083
    gamma = {"sc": 1, "bcc": 2, "fcc": 4}[kind]
    r_p = (gamma * math.pi * sigma**3 / 6 / eta) ** (1 / 3)
    np.testing.assert_allclose(nearest_neighbour_distance(kind, eta=eta, sigma=sigma, ell=1.0),
                               expected * r_p, rtol=1e-12)


def test_nearest_neighbour_distance_distorted_sc():
    # SC at c/a = ell, a^2 c = r_p^3: nn = min(a, c) = r_p * min(ell^(-1/3), ell^(2/3))
    r_p = (math.pi * 1.0 / 6 / 0.1) ** (1 / 3)
    for ell in (0.4, 2.5):
        np.testing.assert_allclose(nearest_neighbour_distance("sc", eta=0.1, sigma=1.0, ell=ell),
                                   r_p * min(ell ** (-1 / 3), ell ** (2 / 3)), rtol=1e-12)


BASE = "scene: energy\nname: bad\n"
BAD = [
    ("top-level typo", BASE + "grdi:\n  E: [1.0]\n",
     r"grdi: unknown key \(did you mean 'grid'\?\); valid keys are: name, scene"),
    ("params typo", BASE + "params:\n  Ee: 1.0\n",
     r"params\.Ee: unknown key \(did you mean 'E'\?\); valid keys are: lattice, E, eta"),
    ("grid typo", BASE + "grid:\n  latice: [sc]\n",
     r"grid\.latice: unknown key \(did you mean 'lattice'\?\)"),
    ("negative ell", BASE + "grid:\n  ell: [0.5, 1.0, 2.0, -0.5]\n",
     r"grid\.ell\[3\]: expected a number at least 0\.01 and at most 100, got -0\.5$"),
    ("wrong type", BASE + "params:\n  E: strong\n",
     r"params\.E: expected a number zero or more and at most 1e\+11, got 'strong'"),
    ("negative field", BASE + "params:\n  E: -1.0\n", r"params\.E: expected a number zero or more"),
    ("zero eta", BASE + "grid:\n  eta: [0.01, 0]\n",
     r"grid\.eta\[1\]: expected a number greater than zero and less than 1, got 0"),
    ("unknown lattice", BASE + "grid:\n  lattice: [sc, bbc]\n",
     r"grid\.lattice\[1\]: expected one of sc, bcc, fcc, random, got 'bbc' \(did you mean 'bcc'\?\)"),
    ("lattice in capitals", BASE + "grid:\n  lattice: [sc, BCC]\n",
     r"grid\.lattice\[1\]: expected one of sc, bcc, fcc, random, got 'BCC' \(did you mean 'bcc'\?\)"),
    ("key in capitals", BASE + "GRID:\n  E: [1.0]\n", r"GRID: unknown key \(did you mean 'grid'\?\)"),
    ("tab-indented", BASE + "grid:\n\tE: [1.0]\n",
     r"not valid YAML \(line 4 is indented with a tab: YAML indents with spaces only"),
    ("unknown boundary", BASE + "params:\n  boundary: tin-foil\n",
     r"params\.boundary: expected one of tinfoil, vacuum-box, .*\(did you mean 'tinfoil'\?\)"),
    ("max_extension without a chain law", "scene: strain\nname: bad\nparams:\n  max_extension: 3\n",
     r"params\.max_extension: max_extension is the contour length of fene and langevin chains"),
    ("orthorhombic md", "scene: strain\nname: bad\nparams:\n  method: md\n  relax: orthorhombic\n",
     r"params\.relax: relax: orthorhombic needs method: quasistatic"),
    ("unknown method", BASE + "params:\n  method: mdd\n",
     r"params\.method: expected one of quasistatic, md, linear, got 'mdd'"),
    ("unknown scene", "scene: energie\nname: bad\n",
     r"scene: expected one of .*energy, .*strain, .*got 'energie' \(did you mean 'energy'\?\)"),
    ("missing scene", "name: bad\n", r"scene: missing; expected one of .*energy"),
    ("bool as int", BASE + "params:\n  induction: 1\n",
     r"params\.induction: expected true or false, got 1"),
    ("float N", BASE + "params:\n  N: 100.5\n", r"params\.N: expected an integer of at least 2"),
    ("eta above sc packing", BASE + "params:\n  lattice: sc\n  eta: 0.6\n",
     r"params\.eta: eta = 0\.6 is more than a sc structure can hold \(eta must stay below pi/6"),
    ("eta above random limit", BASE + "grid:\n  lattice: [sc, random]\n  eta: [0.1, 0.35]\n",
     r"grid\.eta\[1\]: eta = 0\.35 is more than a random structure can hold"),
    ("eta above bcc packing with default eta on grid lattice",
     BASE + "grid:\n  eta: [0.01, 0.69]\n  lattice: [bcc]\n", r"grid\.eta\[1\]: .*bcc"),
    ("delta too large", BASE + "params:\n  lattice: bcc\n  delta: 6.0\n",
     r"params\.delta: delta = 6 sigma on bcc .*block up to 103 % of a particle's directions"),
    ("ell overlaps", BASE + "params:\n  lattice: sc\n  eta: 0.5\n  ell: 0.5\n",
     r"params\.ell: ell = 0\.5 makes sc neighbours overlap"),
    ("seeds zero", BASE + "seeds: 0\n", r"seeds: expected an integer of at least 1, got 0"),
    ("seeds and seed", BASE + "seeds: 3\nparams:\n  seed: 2\n", r"seeds: contradicts params\.seed"),
    ("grid and params", BASE + "grid:\n  E: [1.0]\nparams:\n  E: 2.0\n",
     r"grid\.E: also fixed in params\.E"),
    ("N and n_cells", BASE + "params:\n  N: 128\n  n_cells: 4\n",
     r"params\.n_cells: contradicts params\.N"),
    ("range without num", BASE + "grid:\n  E: {start: 0, stop: 1.0}\n",
     r"grid\.E: a range needs exactly \{start, stop, num\} or \{start, stop, step\}"),
    ("range typo", BASE + "grid:\n  E: {start: 0, stop: 1.0, nmu: 3}\n",
     r"grid\.E: nmu: unknown key \(did you mean 'num'\?\)"),
    ("range backwards", BASE + "grid:\n  E: {start: 1.0, stop: 0, step: 0.5}\n",
     r"grid\.E: stop \(0\) is below start"),
    ("empty axis", BASE + "grid:\n  E: []\n", r"grid\.E: expected a non-empty list"),
    ("duplicate value", BASE + "grid:\n  E: [1.0, 2.0, 1.0]\n", r"grid\.E\[2\]: duplicate value"),
    ("sweep under params", BASE + "params:\n  E: [1.0, 2.0]\n",
     r"params\.E: expected a single value \(sweeps go under grid\)"),
    ("bad name", "scene: energy\nname: a/b\n", r"name: expected a file-name-safe string"),
    ("not a mapping", "- scene\n- energy\n", r"expected a mapping with keys name, scene"),
    ("yaml syntax", "scene: [energy\n", r"not valid YAML"),
    ("strain needs 3 cells", "scene: strain\nname: bad\ngrid:\n  lattice: [sc, fcc]\n"
     "params:\n  N: 27\n",
     r"params\.N: the strain scene needs at least 3 cells per edge on fcc \(N >= 108\), got 2"),
    ("scene-only parameter", BASE + "params:\n  reference_accuracy: 1.0e-9\n",
     r"params\.reference_accuracy: unknown key"),
]


@pytest.mark.parametrize("label,text,match", BAD, ids=[b[0] for b in BAD])
def test_bad_campaigns_are_refused(label, text, match, write_campaign, results, capsys):
    path = write_campaign(text, name="bad")
    with pytest.raises(CampaignError, match="^" + re.escape(str(path)) + ": " + match):
        load_campaign(path)
    # the CLI refuses with the same one-line message, a non-zero status, and writes nothing
    assert cli.main(["campaign", str(path)]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err) and err.count("\n") == 1
    assert cli.main(["status", str(path)]) == 2
    assert not results.exists()


def test_a_directory_given_as_the_campaign_file(tmp_path, results, capsys):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "sweep.yaml").write_text("scene: energy\n")
    with pytest.raises(CampaignError, match=r"mine: is a directory, not a campaign file; it "
                                            r"holds sweep\.yaml: give one of them, e\.g\. .*"
                                            r"mine/sweep\.yaml$"):
        load_campaign(tmp_path / "mine")
    (tmp_path / "empty").mkdir()
    assert cli.main(["status", str(tmp_path / "empty")]) == 2
    assert "is a directory, not a campaign file" in capsys.readouterr().err
    assert not results.exists()


def test_missing_file_is_refused(results):
    with pytest.raises(CampaignError, match="nope.yaml: no such campaign file"):
        load_campaign("nope.yaml")
    assert cli.main(["campaign", "nope.yaml"]) == 2
    assert not results.exists()


SHIPPED = sorted((Path(__file__).resolve().parents[1] / "campaigns").glob("*.yaml"))


def _exact(spec):
    """The grid values a user means, from the decimals written in the file (exact rationals,
    computed independently of the validator)."""
    if isinstance(spec, list):
        return [Fraction(str(v)) for v in spec]
    start, stop = Fraction(str(spec["start"])), Fraction(str(spec["stop"]))
    if "num" in spec:
        n = int(spec["num"])
        return [start + (stop - start) * i / (n - 1) for i in range(n)] if n > 1 else [start]
    step = Fraction(str(spec["step"]))
    out, x = [], start
    while x <= stop:
        out.append(x)
        x += step
    return out


@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_sel_by_literal_grid_value_on_every_numeric_axis(path):
    c = load_campaign(path)
    grid = yaml.safe_load(path.read_text()).get("grid") or {}
    for name, spec in grid.items():
        if not all(isinstance(v, float) for v in c.axes[name]):
            continue  # names, not numbers
        coord = xr.DataArray(np.arange(len(c.axes[name])), dims=name,
                             coords={name: c.axes[name]})
        for i, exact in enumerate(_exact(spec)):
            literal = float(str(float(exact)))  # as a user types it: 0.6, 1.05, 2.5e8
            assert coord.sel({name: literal}).item() == i  # KeyError if stored as 0.60...01


def test_range_values_are_the_decimals_written():
    c = parse_campaign("scene: energy\nname: r\ngrid:\n  ell: {start: 0.4, stop: 2.5, num: 22}\n"
                       "  eta: {start: 0.001, stop: 0.003, step: 0.0005}\n")
    assert c.axes["ell"][2] == 0.6 and c.axes["ell"][-1] == 2.5  # linspace: 0.6000000000000001
    assert c.axes["eta"] == [0.001, 0.0015, 0.002, 0.0025, 0.003]


def test_docs_describe_every_parameter_and_limit():
    from pipeline.campaign.limits import ENV, FLAGS, Limits
    root = Path(__file__).resolve().parents[1]
    text = (root / "docs" / "campaigns.md").read_text()
    for name in PARAMS:
        assert f"| `{name}` |" in text, name
    d = Limits()
    for value in (f"{d.tasks:,}", f"{d.particles:,}", f"{d.memory_gb:g} GB"):
        assert value in text
    for name in ENV:
        assert ENV[name] in text and FLAGS[name] in text
    for doc in ("physics.md", "decisions.md", "boundaries.md"):
        body = (root / "docs" / doc).read_text()
        assert "../shared" not in body and "DESIGN.md" not in body
    assert "doi:10.1039/C5CP05518A" in (root / "docs" / "physics.md").read_text()
    readme = (root / "README.md").read_text()
    assert "../shared" not in readme and "docs/physics.md" in readme


def test_default_boundary_is_the_kernels():
    from kernel.constants import DEFAULT_BOUNDARY
    assert PARAMS["boundary"].default == DEFAULT_BOUNDARY == "tinfoil"
    assert "docs/boundaries.md" in PARAMS["boundary"].source
