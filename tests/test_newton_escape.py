"""The quasi-static relaxation's two stalls of the strong regime (issue 17), checked against
closed forms and against constructions whose answer is known without the solver:

- ``escape.escape_rate`` on a one-dimensional energy along a collective direction: the growth of
  the force along a step of a model with curvature k_model on a saddle of curvature -a is
  a / k_model (a minimum's basin gives a negative rate);
- ``escape.extrapolate`` from s1 on the saddle E = -a s^2 / 2 + b s^4 / 4 after a model step of
  rate r lands where the one-dimensional saddle-free Newton step (force / |curvature|) does,
  at 2 s1, whatever r; in a minimum's basin it leaves the step as it was, without a force call;
- ``bracket.bracket`` on a path whose affine images overlap only when mapped more than a strain
  of 0.005 from the state they come from (the false limit of fig6-strong's random seeds 6 and
  12 at 150 MV/m) brackets the root of g; on a path that overlaps beyond a box from every state
  (the structure touches there) it stops clamped at that box.
"""
import numpy as np
import pytest

from kernel import forcefield as ff, lattice
from kernel.solvers import bracket as bk
from kernel.solvers.active import active_set
from kernel.solvers.escape import ESCAPE_RATE, escape_rate, extrapolate
from kernel.solvers.newton import _acceptance
from kernel.solvers.relaxed import AffineOverlap
from kernel.space import wrap

SIGMA = 200e-9


@pytest.fixture(scope="module")
def model():
    s = lattice.make_structure("random", eta=0.0083, sigma=SIGMA, n_particles=64, seed=3)
    return ff.build_model(s, E=50e6, Y=300.0, eps_p=100.0, eps_m=2.0, boundary="tinfoil",
                          accuracy=1e-4)


def _saddle(model, a, b, sign=-1.0, seed=0):
    """A force function with E = sign a s^2 / 2 + b s^4 / 4, s = (x - x0).e along a unit,
    mean-free collective direction e (every particle moves)."""
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(model.positions0.shape)
    e -= e.mean(axis=0)
    e /= np.linalg.norm(e)
    x0 = model.positions0.copy()

    def s_of(x):
        return float(np.sum((x - x0) * e))

    def ffn(x):
        s = s_of(x)
        return sign * 0.5 * a * s * s + 0.25 * b * s ** 4, -(sign * a * s + b * s ** 3) * e, None
    return ffn, x0, e, s_of


def _empty_set(model, f):
    return active_set(model, np.zeros((0, 2), np.int64), np.zeros((0, 3)), np.zeros(0), f)


@pytest.mark.parametrize("k_model", [2.0, 10.0, 100.0])
def test_escape_rate_is_the_true_over_the_model_curvature(model, k_model):
    a = 1e-5
    ffn, x0, e, _ = _saddle(model, a, 0.0)
    x = x0 + 1e-10 * e
    _, f, _ = ffn(x)
    d = f / (k_model * a)                    # the step of a model with curvature k_model a
    _, fn, _ = ffn(x + d)
    assert escape_rate(f, fn, d) == pytest.approx(1.0 / k_model, rel=1e-9)
    ffn, x0, e, _ = _saddle(model, a, 0.0, sign=1.0)
    x = x0 + 1e-10 * e
    _, f, _ = ffn(x)
    _, fn, _ = ffn(x + f / (k_model * a))
    assert escape_rate(f, fn, f / (k_model * a)) == pytest.approx(-1.0 / k_model, rel=1e-9)


@pytest.mark.parametrize("k_model", [5.0, 30.0, 90.0])
def test_a_slow_escape_is_moved_on_to_the_saddle_free_newton_step(model, k_model):
    a, s1 = 1e-5, 1e-10
    b = a / (1e-8) ** 2             # the minimum at s = 1e-8 m, far beyond the step
    ffn, x0, e, s_of = _saddle(model, a, b)
    box = model.box0
    x = x0 + s1 * e
    en0, f, _ = ffn(x)
    xn = x + f / (k_model * a)
    found = (xn, *ffn(xn), 1.0)
    assert 1.0 / k_model < ESCAPE_RATE
    moved, calls = extrapolate(ffn, lambda p: p, model, box, _empty_set(model, f), x, found, f,
                               0.2 * SIGMA, 2.0 * SIGMA, _acceptance(1e-40))
    assert calls == 1
    # one-dimensional saddle-free Newton from s1: s1 + F / |E''| = 2 s1 (b s1^2 / a = 1e-4)
    assert s_of(moved[0]) == pytest.approx(2.0 * s1, rel=1e-3)
    assert moved[1] < en0


def test_a_step_in_a_minimums_basin_is_left_alone(model):
    a = 1e-5
    ffn, x0, e, _ = _saddle(model, a, 0.0, sign=1.0)
    x = x0 + 1e-10 * e
    _, f, _ = ffn(x)
    xn = x + f / (3.0 * a)
    found = (xn, *ffn(xn), 1.0)
    moved, calls = extrapolate(ffn, lambda p: p, model, model.box0, _empty_set(model, f), x,
                               found, f, 0.2 * SIGMA, 2.0 * SIGMA, _acceptance(1e-40))
    assert calls == 0 and moved is found


class _Path:
    """g(lam) = 1 - lam / root [Pa]; the affine image of the nearest state overlaps when it
    is mapped further than ``reach`` or past ``wall`` (the structure touching)."""

    def __init__(self, root, reach, wall=np.inf):
        self.root, self.reach, self.wall, self.states = root, reach, wall, [1.0]

    def g(self, lam):
        near = min(self.states, key=lambda q: abs(q - lam))
        if abs(lam - near) > self.reach or lam > self.wall:
            raise AffineOverlap(lam)
        self.states.append(lam)
        return 1.0 - lam / self.root


def test_an_overlap_of_a_farther_states_image_is_no_limit():
    path = _Path(root=1.03, reach=0.005)
    br = bk.bracket(path, 1.0, path.g(1.0), 0.04, {"lo": 0.9, "hi": 1.1}, 1e-6, 40)
    assert isinstance(br, bk.Bracket), br
    assert br.lo <= 1.03 <= br.hi


def test_a_box_where_every_image_overlaps_is_where_the_structure_touches():
    path = _Path(root=1.03, reach=0.005, wall=1.02)
    st = bk.bracket(path, 1.0, path.g(1.0), 0.04, {"lo": 0.9, "hi": 1.1}, 1e-6, 40)
    assert isinstance(st, bk.Stop) and st.status == "clamped"
    assert 1.02 - 1e-4 < st.lam <= 1.02
