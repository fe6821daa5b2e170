"""Task keys: canonical JSON + SHA-256, pinned by golden hashes."""
from __future__ import annotations

import hashlib

import numpy as np
import pytest

from pipeline.campaign.keys import PHYSICS_VERSION, SCHEMA_VERSION, canonical, canonical_json, task_key


def test_key_is_sha256_of_the_documented_canonical_json():
    # written out by hand: sorted keys, no spaces, every number a float, schema + physics tags
    params = {"lattice": "bcc", "E": 250000000, "induction": False, "n_cells": None}
    text = ('{"params":{"E":250000000.0,"induction":false,"lattice":"bcc","n_cells":null},'
            '"physics":"physics-2","scene":"energy","schema":"electrostriction-task-1"}')
    assert canonical_json("energy", params) == text
    assert task_key("energy", params) == hashlib.sha256(text.encode()).hexdigest()


def test_golden_hash_of_a_full_default_task():
    from pipeline.campaign import parse_campaign
    from pipeline.campaign.expand import expand
    (task,) = expand(parse_campaign("scene: energy\nname: g\n"))
    # pinned: changing any default, the key recipe or a version tag changes this on purpose
    assert (SCHEMA_VERSION, PHYSICS_VERSION) == ("electrostriction-task-1", "physics-2")
    assert task.key == GOLDEN_DEFAULT_ENERGY_KEY


# physics-2 (the quasi-static solver through contacts, md through contacts: 2026-12-22); under
# physics-1 it was c006a9e2152d92015ba4c44321adf40935dc924a48e6bbaf0052c5f0d9010d5e (default
# boundary tinfoil; with boundary: vacuum-box 2b3873f1ae3c01859e6ce167fa54a38db906e71378262d901c0634cafec4b632)
GOLDEN_DEFAULT_ENERGY_KEY = "b4c50d184fd478b49ff641b61ac29fff450c9ee07c31342b3952e5c0ce2880cf"


def test_key_order_and_number_types_do_not_matter():
    a = {"E": 2.5e8, "eta": 0.0083, "N": 1024, "lattice": "sc"}
    b = {"lattice": "sc", "N": 1024.0, "eta": np.float64(0.0083), "E": np.int64(250000000)}
    assert task_key("strain", a) == task_key("strain", b)
    assert canonical({"x": -0.0, "y": (1, 2), "z": np.array([1.5])}) == {
        "x": 0.0, "y": [1.0, 2.0], "z": [1.5]}


@pytest.mark.parametrize("change", [
    {"E": 2.5e8 * (1 + 1e-15)}, {"eta": 0.0084}, {"N": 1025}, {"lattice": "fcc"},
    {"induction": True}, {"extra": 0.0}])
def test_any_changed_parameter_changes_the_key(change):
    base = {"E": 2.5e8, "eta": 0.0083, "N": 1024, "lattice": "sc", "induction": False}
    assert task_key("strain", {**base, **change}) != task_key("strain", base)


def test_scene_is_part_of_the_key():
    p = {"E": 1.0}
    assert task_key("energy", p) != task_key("strain", p)


def test_non_finite_and_unknown_types_are_refused():
    with pytest.raises(ValueError, match="non-finite"):
        task_key("energy", {"E": float("nan")})
    with pytest.raises(TypeError, match="cannot hash a value of type object"):
        task_key("energy", {"E": object()})
