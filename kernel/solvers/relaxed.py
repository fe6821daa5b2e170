"""Relaxed states along the tetragonal path, cached by the box parameter lam.

``RelaxedPath.state(lam)`` relaxes the positions at the box lam (``newton``; skipped when the max
force is already below tolerance, as on a perfect lattice, which is balanced by symmetry) and
returns the relaxed positions, the evaluation, g(lam) = P_z - P_xy [Pa], the Ewald parameters
and the pairs held in the core's skin. Pairs pulled into contact are held by the repulsive core:
the relaxed state is then the constrained equilibrium (``ev.core_info.n_contacts`` > 0). Only a
pair pressed beyond CORE_FORCE_LIMIT (the range the core was built for) raises
``RelaxedIntoContact``: the collapse runs away (dipolar clamping, Appendix A). A relaxation that
ends above UNRELAXED_LIMIT f_tol raises ``RelaxationFailed``: its g would be that of an
unrelaxed structure.

The states are a continuation along the path, and the pairs in contact are part of a state
(contacts form and release with hysteresis, so two relaxed states can exist at one box). Each
relaxation starts from a cached state mapped affinely to the new box: the nearest one, unless
its contacts differ from those of the nearest state on the start side (between lam_start and
lam), which is then taken: the box reaches lam from the start, so the state there is the one
continued from that side (``_source``). Without contacts every source is the nearest state.
A state with pairs held at the core is mapped with its contacts kept (``contact_stretch``): the
affine map would press the z-aligned pairs of a collapsed structure into the core at the first
shorter box (the BCC saddle at 8 E_c, collapsed into 46 pairs at lam = 1.157, overlapped at every
lam below 1.127, which the bracket read as "the structure touches").

Warm start: ``initial_displacement`` (N,3) [m] is added to the first relaxation's start; a
callable ``initial_displacement(box) -> (N,3)`` is added to the first start and its change
u(box) - u(box_source) to every later one (e.g. the linear response u = K^+ (F_dip - eps f),
whose eps-dependence is the non-affine relaxation under the stretch).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.sparse as sparse
from scipy.sparse.csgraph import breadth_first_order, connected_components

from kernel.forcefield import pressure_tensor
from kernel.space import minimum_image, stretched_box, wrap
from kernel.spring_laws import BondOverstretched

from .active import CORE_FORCE_LIMIT
from .hessian import close_pairs
from .newton import gap_scale, newton_minimize
from .path import stretch
from .result import pressure_difference

__all__ = ["RelaxedState", "RelaxedPath", "AffineOverlap", "RelaxedIntoContact",
           "RelaxationFailed", "contact_stop", "contact_pairs", "contact_stretch",
           "CORE_FORCE_LIMIT"]

UNRELAXED_LIMIT = 10.0
"""A relaxation that stops above f_tol (at the force field's precision floor, say) still gives
a state of the path when its max force is at most this many times f_tol: g is then off by a
strain of order 10 strain_tol, which moves the bracket, not the root (the state at the root
must pass f_tol itself, ``quasistatic._equilibrium_check``). Above it: RelaxationFailed."""


class AffineOverlap(Exception):
    """The affinely stretched configuration overlaps, or stretches a finitely extensible bond
    past its contour length: a box beyond reach. args: (lam,)."""

    def __str__(self):
        return (f"the start of the relaxation at strain {self.args[0] - 1:.4e} overlaps pairs "
                "or stretches a bond past its contour length")


class RelaxedIntoContact(Exception):
    """Relaxation at a box pulled pairs into the core: dipolar clamping. args: (lam, CoreInfo)."""


class RelaxationFailed(RuntimeError):
    """A relaxation ended with its max force above f_tol (Newton steps used up, no descent
    direction, line search): no relaxed state at that box. args: (lam, message)."""


class RelaxedState(NamedTuple):
    """positions (N,3) [m], evaluation, dP = P_z - P_xy [Pa], Ewald parameters, contacts: the
    pairs (i, j), i < j, held inside the core's skin."""

    positions: np.ndarray
    ev: object
    dP: float
    params: object
    contacts: frozenset = frozenset()


def contact_pairs(model, positions, box, ev) -> frozenset:
    """The pairs (i, j), i < j, inside the core's skin (r < sigma (1 + skin))."""
    if ev.core_info.n_contacts == 0:
        return frozenset()
    pairs, _ = close_pairs(positions, box, model.core.r_cut)
    return frozenset(map(tuple, pairs.tolist()))


def contact_stretch(x, box, new_box, contacts):
    """Positions (N,3) [m] at ``new_box`` from x at ``box`` (same volume or not): free particles
    map affinely; in each cluster of ``contacts`` (pairs (i, j) held at the core) every contact
    bond of a breadth-first tree keeps its length and turns with the stretch (direction of the
    affinely mapped bond), and the cluster's centre maps affinely. A loop of contacts keeps its
    tree bonds only (the relaxation that follows restores the rest); a cluster that closes on
    itself through the periodic box (a chain spanning it) maps affinely: its length is the
    box's (keeping its bonds would press the bond that closes it: on a collapsed SC lattice,
    whose columns span the box, that broke the symmetry that balances it)."""
    factors = np.asarray(new_box, float) / np.asarray(box, float)
    y = x * factors
    if not contacts:
        return y
    n = x.shape[0]
    pairs = np.array(sorted(contacts), dtype=np.int64)
    g = sparse.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()
    n_comp, labels = connected_components(g, directed=False)
    sizes = np.bincount(labels, minlength=n_comp)
    for c in np.flatnonzero(sizes > 1):
        root = int(np.flatnonzero(labels == c)[0])
        order, pred = breadth_first_order(g, root, directed=False)
        old = np.zeros((len(order), 3))
        new = np.zeros((len(order), 3))
        where = {int(k): t for t, k in enumerate(order)}
        for t, k in enumerate(order[1:], start=1):
            p = where[int(pred[k])]
            d = minimum_image(x[k] - x[order[p]], box)
            e = d * factors
            old[t] = old[p] + d
            new[t] = new[p] + e * (np.linalg.norm(d) / np.linalg.norm(e))
        members = pairs[np.isin(pairs[:, 0], order)]
        a = np.array([where[int(i)] for i in members[:, 0]])
        b = np.array([where[int(j)] for j in members[:, 1]])
        closes = old[a] - old[b] - minimum_image(x[members[:, 0]] - x[members[:, 1]], box)
        if np.max(np.abs(closes)) > 0.25 * float(np.min(box)):
            continue    # spans the box: affine (docstring)
        centre = (x[root] + old.mean(axis=0)) * factors
        y[order] = centre + new - new.mean(axis=0)
    return y


def contact_stop(x, aux):
    """Relaxation stop function: ends it when a pair is inside the core's skin."""
    ci = aux.core_info
    if ci.n_contacts > 0:
        return f"{ci.n_contacts} pair(s) reached the core"
    return None


def core_overloaded(model, ci):
    """The largest core pair force over F_c when it exceeds CORE_FORCE_LIMIT, else None."""
    if ci.n_contacts == 0 or ci.n_overlaps > 0:
        return math.inf if ci.n_overlaps > 0 else None
    # the most loaded pair (with polydisperse radii it need not be the closest one)
    ratio = ci.max_force / model.core.force_scale
    return ratio if ratio > CORE_FORCE_LIMIT else None


class RelaxedPath:
    """Relaxed states of ``model`` along the path (see module docstring).

    lam_start, x_start : the start (positions [m] at the box lam_start); tuner : EwaldTuner;
    rec : the solve's Recorder (counted, budget-checked force functions); f_tol [N],
    max_steps : Newton steps per relaxation (None: no limit of its own, the recorder's budget
    bounds it); initial_displacement : the warm start (module doc).
    ``states`` lam -> RelaxedState; ``visited`` (lam, dP, n_contacts) in the order computed;
    ``n_relax`` Newton steps in all; ``last_relax`` the last relaxation (None if none ran);
    ``unrelaxed`` lam -> the relaxation that failed there (RelaxationFailed).
    ``origin``: the first path of the solve (a restart continues from a state of an earlier
    path; the first contact belongs to the solve's start); ``earlier``: the boxes the earlier
    paths visited.
    """

    def __init__(self, model, *, lam_start, x_start, tuner, rec, f_tol, max_steps,
                 initial_displacement=None, after=None):
        self.model = model
        self.lam_start = lam_start
        self.x_start = x_start
        self.tuner = tuner
        self.rec = rec
        self.f_tol = f_tol
        self.max_steps = max_steps
        self.initial_displacement = initial_displacement
        self.states: dict[float, RelaxedState] = {}
        self.visited: list[tuple[float, float, int]] = []
        self.n_relax = 0
        self.last_relax = None
        self.check_calls = 0     # force calls of the stability check
        self.unrelaxed = {}      # lam -> NewtonResult of a relaxation that failed there
        self.origin = self if after is None else after.origin
        self.earlier = [] if after is None else after.earlier + after.visited
        if after is not None:
            self.n_relax, self.check_calls = after.n_relax, after.check_calls

    def _warm(self, box):
        u = self.initial_displacement
        if u is None:
            return 0.0
        u = np.asarray(u(box) if callable(u) else u, float)
        if u.shape != self.x_start.shape:
            raise ValueError(f"initial_displacement must have shape {self.x_start.shape} [m], "
                             f"got {u.shape}")
        return u

    def box(self, lam):
        return stretched_box(self.model.box0, lam)

    def _source(self, lam):
        """The cached lam to continue from (module docstring)."""
        near = min(self.states, key=lambda q: abs(q - lam))
        side = [q for q in self.states if (q - self.lam_start) * (lam - q) >= 0]
        if side:
            back = min(side, key=lambda q: abs(q - lam))
            if self.states[back].contacts != self.states[near].contacts:
                return back
        return near

    def _affine_start(self, lam, box):
        if self.states:
            near = self._source(lam)
            src = self.states[near]
            x0 = contact_stretch(src.positions, self.box(near), box, src.contacts)
            if callable(self.initial_displacement):
                x0 = self._capped(x0, self._warm(box) - self._warm(self.box(near)), box)
        else:
            x0 = self._capped(self.x_start * stretch(lam / self.lam_start), self._warm(box), box)
        return wrap(x0, box)

    def _capped(self, x, u, box):
        """x + s u with s <= 1 halved until no close pair comes closer than half the core's
        skin (a linear displacement beyond the first-contact field would overlap pairs)."""
        if np.isscalar(u):
            return x
        m = self.model
        big = float(np.sqrt(np.max(np.sum(u * u, axis=1))))
        if big > m.sigma:
            # linear response beyond a diameter per particle says nothing about the state (far
            # above the first contact), and the gap check needs the start's minimum images
            u = u * (m.sigma / big)
        reach = 2.0 * min(big, m.sigma) + m.core.r_cut - m.sigma
        return x + gap_scale(wrap(x, box), u, box, m.sigma, reach, floor=m.core.width,
                             radii=m.core.radii) * u

    def relax(self, ffn, x0, box, stop_fn=None, model=None):
        """Newton relaxation from x0 at ``box`` until max |F| < f_tol (pairs in contact are
        held by the core)."""
        res = newton_minimize(ffn, x0, model=self.model if model is None else model, box=box,
                              f_tol=self.f_tol, max_iter=self.max_steps,
                              shift_fn=lambda p: wrap(p, box), stop_fn=stop_fn)
        self.n_relax += res.n_iter
        return res

    def state(self, lam) -> RelaxedState:
        if lam in self.states:
            return self.states[lam]
        box = self.box(lam)
        x0 = self._affine_start(lam, box)
        params = self.tuner.params(box)
        ffn = self.rec.force_function(box, params)
        try:
            e, f, ev = ffn(x0)
        except BondOverstretched as exc:   # the box is beyond the network's reach
            raise AffineOverlap(lam) from exc
        fmax = float(np.sqrt(np.max(np.sum(f * f, axis=1))))
        if ev.core_info.n_overlaps > 0:
            raise AffineOverlap(lam)     # the affine map of the nearest relaxed state overlaps
        if not (math.isfinite(e) and math.isfinite(fmax)):
            raise FloatingPointError(f"non-finite energy or force at lam = {lam!r}")
        x = x0
        if fmax >= self.f_tol:   # a perfect lattice is balanced by symmetry: no relaxation
            res = self.relax(ffn, x0, box)
            self.rec.counter[0] -= 1  # the relaxation re-evaluates x0 (counted twice otherwise)
            self.last_relax = res
            if core_overloaded(self.model, res.aux.core_info) is not None:
                self._keep(lam, res.positions, res.aux, box, params)
                raise RelaxedIntoContact(lam, res.aux.core_info)
            if not res.converged:
                if not math.isfinite(res.max_force):
                    raise FloatingPointError(f"relaxation at lam = {lam!r}: {res.message}")
                if not res.max_force <= UNRELAXED_LIMIT * self.f_tol:
                    self.unrelaxed[lam] = res
                    raise RelaxationFailed(lam, res.message)
            x, ev = res.positions, res.aux
        return self._keep(lam, x, ev, box, params)

    def _keep(self, lam, x, ev, box, params) -> RelaxedState:
        st = RelaxedState(x, ev, pressure_difference(pressure_tensor(ev, box)), params,
                          contact_pairs(self.model, x, box, ev))
        self.states[lam] = st
        self.visited.append((lam, st.dP, ev.core_info.n_contacts))
        return st

    def reached_core(self, lam) -> bool:
        """Whether relaxing at lam pulled pairs into the core (a kept state with contacts, or a
        failed relaxation that ended with pairs inside the skin)."""
        if lam in self.states:
            return bool(self.states[lam].contacts)
        res = self.unrelaxed.get(lam)
        return res is not None and res.aux.core_info.n_contacts > 0

    def g(self, lam) -> float:
        """P_z - P_xy [Pa] of the relaxed state at lam."""
        return self.state(lam).dP
