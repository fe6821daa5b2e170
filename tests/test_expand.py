"""Grid expansion: counts, order, coordinates, system size, and shared keys."""
from __future__ import annotations

import itertools

import pytest

from pipeline.campaign import parse_campaign
from pipeline.campaign.expand import expand, resolve_size

TEXT = """\
scene: energy
name: x
grid:
  lattice: [sc, bcc, random]
  E: {start: 0, stop: 2.0e8, num: 3}
  ell: {start: 0.8, stop: 1.2, step: 0.2}
params:
  N: 128
seeds: 2
"""


def test_counts_order_and_coordinates():
    c = parse_campaign(TEXT)
    tasks = expand(c)
    assert c.dims == ("lattice", "E", "ell", "seed")
    assert len(tasks) == 3 * 3 * 3 * 2
    expected = list(itertools.product(["sc", "bcc", "random"], [0.0, 1e8, 2e8],
                                      [0.8, 1.0, 1.2], [0, 1]))
    got = [(t.params["lattice"], t.params["E"], t.params["ell"], t.params["seed"]) for t in tasks]
    assert got == expected
    assert [t.index for t in tasks] == list(itertools.product(range(3), range(3), range(3),
                                                              range(2)))
    # every task holds the full parameter set, defaults included
    assert all(t.params["Y"] == 0.1e6 and t.params["boundary"] == "tinfoil" for t in tasks)
    # perfect lattices do not depend on the seed: their two replicas are one task
    assert len({t.key for t in tasks}) == 2 * 3 * 3 + 3 * 3 * 2


@pytest.mark.parametrize("kind,N,n_cells,N_actual", [
    ("sc", 128, 5, 125), ("bcc", 128, 4, 128), ("fcc", 128, 3, 108), ("bcc", 1024, 8, 1024),
    ("fcc", 1024, 6, 864), ("random", 128, None, 128)])
def test_size_resolution(kind, N, n_cells, N_actual):
    # n_cells = round((N/gamma)^(1/3)), N = gamma n_cells^3; random keeps N
    p = resolve_size({"lattice": kind, "N": N, "n_cells": None})
    assert (p["n_cells"], p["N"]) == (n_cells, N_actual)


def test_explicit_n_cells_wins_for_lattices():
    assert resolve_size({"lattice": "fcc", "N": 1024, "n_cells": 2})["N"] == 32


def test_identical_tasks_in_different_campaigns_share_keys():
    a = expand(parse_campaign("scene: energy\nname: a\ngrid:\n  E: [1.0e8, 2.0e8]\n"
                              "params:\n  lattice: sc\n  N: 125\n"))
    # same physics written differently: n_cells instead of N, an int field, a default spelled out
    b = expand(parse_campaign("scene: energy\nname: b\ngrid:\n  lattice: [sc, fcc]\n"
                              "params:\n  E: 200000000\n  n_cells: 5\n  eta: 0.0083\n"))
    assert a[1].key == b[0].key
    assert a[0].key != b[0].key and b[1].key not in {t.key for t in a}


def test_no_grid_is_one_task():
    (t,) = expand(parse_campaign("scene: energy\nname: one\n"))
    assert t.index == () and t.params["N"] == 1024  # bcc default: 2 * 8^3


def test_a_new_parameter_at_its_default_keeps_every_existing_key(monkeypatch):
    from pipeline.campaign import params
    from pipeline.campaign.validators import _choice
    before = [t.key for t in expand(parse_campaign(TEXT))]
    spec = params.ParamSpec("new_axis", "off", _choice(("off", "on")), "1",
                            "a parameter added later", "test", keyed_at_default=False)
    monkeypatch.setitem(params.PARAMS, "new_axis", spec)
    tasks = expand(parse_campaign(TEXT))
    assert all(t.params["new_axis"] == "off" for t in tasks)
    assert [t.key for t in tasks] == before
    changed = expand(parse_campaign(TEXT.replace("  N: 128\n", "  N: 128\n  new_axis: 'on'\n")))
    assert not set(t.key for t in changed) & set(before)
