"""The campaign bound on the randomness delta (eqn 54) is what the kernel can build.

``kernel.lattice`` moves every site by exactly delta sigma and redraws a direction that brings a
pair closer than CONTACT_GAP sigma; ``campaign_checks.displacement_blocked_fraction`` bounds the
fraction of directions a particle's displaced neighbours can block. Checked here: the blocked
cap of one neighbour against Monte Carlo on the sphere, the kernel building structures the old
worst-case rule (2 delta sigma + sigma <= nearest-neighbour distance) refused, and the refusal
with its reason where the bound reaches 99 %."""
import math

import numpy as np
import pytest

from kernel import lattice
from kernel.space import minimum_image
from pipeline.campaign import load_campaign
from pipeline.campaign.checks import (MAX_BLOCKED_FRACTION, displacement_blocked_fraction,
                                      nearest_neighbour_distance)
from pipeline.errors import CampaignError

SIGMA = 200e-9
ETA = 0.0083


def test_blocked_cap_of_one_neighbour_against_monte_carlo():
    # a neighbour at distance s from the site, its ball of radius g: the fraction of the sphere
    # of radius R (the possible displacements) inside the ball
    rng = np.random.default_rng(0)
    u = rng.normal(size=(400_000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    g = 1.05
    for R, s in ((2.0, 1.8), (3.0, math.sqrt(9 - g * g)), (0.8, 1.5), (4.0, 4.5)):
        mc = np.mean(np.linalg.norm(R * u - np.array([0, 0, s]), axis=1) < g)
        closed = np.clip((g * g - (R - s) ** 2) / (4 * R * s), 0, 1)
        assert mc == pytest.approx(closed, abs=3e-3), (R, s)
    # the largest cap over s is (1 - sqrt(1 - g^2/R^2)) / 2, at s = sqrt(R^2 - g^2)
    R = 3.0
    ss = np.linspace(R - g + 1e-6, R + g - 1e-6, 20001)
    caps = (g * g - (R - ss) ** 2) / (4 * R * ss)
    assert caps.max() == pytest.approx((1 - math.sqrt(1 - (g / R) ** 2)) / 2, rel=1e-8)
    assert ss[np.argmax(caps)] == pytest.approx(math.sqrt(R * R - g * g), abs=1e-3)


@pytest.mark.parametrize("kind", ["sc", "bcc", "fcc"])
def test_kernel_builds_what_the_bound_accepts_beyond_the_old_rule(kind):
    d_nn = nearest_neighbour_distance(kind, eta=ETA, sigma=SIGMA, ell=1.0) / SIGMA
    old_limit = (d_nn - 1) / 2
    for delta in (old_limit + 0.5, 3.0, 4.2):
        assert delta > old_limit
        assert displacement_blocked_fraction(kind, eta=ETA, sigma=SIGMA, ell=1.0,
                                             delta=delta) < MAX_BLOCKED_FRACTION
        for seed in range(3):
            s = lattice.make_structure(kind, eta=ETA, sigma=SIGMA, n_cells=5, delta=delta,
                                       seed=seed)
            moved = np.linalg.norm(minimum_image(s.positions - s.sites, s.box), axis=1)
            assert np.allclose(moved, delta * SIGMA, rtol=1e-9)
            assert lattice.min_distance(s.positions, s.box) >= lattice.CONTACT_GAP * SIGMA


def test_bound_is_zero_within_the_old_rule_and_refuses_with_the_reason(tmp_path):
    # within the old worst case no displaced neighbour can reach the sphere at all
    for kind in ("sc", "bcc", "fcc"):
        d_nn = nearest_neighbour_distance(kind, eta=ETA, sigma=SIGMA, ell=1.0) / SIGMA
        limit = (d_nn - lattice.CONTACT_GAP) / 2
        assert displacement_blocked_fraction(kind, eta=ETA, sigma=SIGMA, ell=1.0,
                                             delta=0.999 * limit) == 0.0
    f = tmp_path / "dense.yaml"
    f.write_text("name: dense\nscene: energy\nparams:\n  lattice: sc\n  eta: 0.3\n"
                 "  delta: 0.1\n  N: 125\n")
    with pytest.raises(CampaignError, match=r"params\.delta: delta = 0\.1 sigma on sc at eta = "
                                            r"0\.3.*block up to 128 %"):
        load_campaign(f)
