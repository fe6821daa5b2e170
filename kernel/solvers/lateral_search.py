"""Balances at fixed lateral ratios, and the search along w = ln r of ``orthorhombic``.

A ``Balance`` is the relaxed state at (lam, r) with g = P_zz - P_xy = 0 (``lateral``): the
tetragonal balance of the box family at that r. ``Balances.balance`` finds it with the
tetragonal machinery itself (``quasistatic``: bracket, Brent, equilibrium and saddle checks,
restarts); ``Balances.balance_near`` with a few Newton steps in u = ln lam from a nearby
balance (the axial stiffness K_uu known), falling back to the former.

``search_lateral``: the root of q(w) = (P_xx - P_yy)/2 at the balance, along a direction
d = +-1 from the start balance. s = d (w - w0) and f = d q (the force along s; dE*/ds = -V f).
Steps out from the start (the given first step, then secant extrapolation or doubling, never
past the lateral contact limit) until f < 0, then Brent's method (scipy ``brentq``) in the
bracket; where the start is locally unstable (f rises from 0 before it falls) the bracket is
first bisected until its lower end is not the start. Every evaluation is a balance. A balance
is accepted as soon as its secant step |f / (df/ds)| with df/ds < 0 is below the tolerance,
and the accepted one is re-solved with ``Balances.balance`` (the tetragonal solver's checks at
that box) unless it came from there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from kernel.forcefield import EwaldTuner, Model, pressure_tensor

from .lateral import generalised_forces, lateral_factors, lateral_limits, lateral_model
from .path import stretch
from .bracket import Stop as _Stop
from .quasistatic import SearchLimits, _brent_iterations, _search
from .relaxed import AffineOverlap, RelaxedIntoContact, RelaxedPath
from .result import Recorder

__all__ = ["Balance", "Balances", "Unbalanced", "Outcome", "search_lateral",
           "FIRST_UNSTABLE_STEP", "NEWTON_STEPS"]

FIRST_UNSTABLE_STEP = 1e-2
"""First step in w from a soft or unstable tetragonal balance [1] (then doubled)."""

NEWTON_STEPS = 3
"""Newton steps with a fixed stiffness (in u for ``balance_near``, in (u, w) for the
orthorhombic fast path) before the robust solve takes over: they converge linearly at the
rate of the stiffness's error, ~1e-3, so one is usually enough."""


class Unbalanced(Exception):
    """No balance at a lateral ratio: args (r, _Stop or None (the start overlaps), path)."""


@dataclass
class Balance:
    """The relaxed state with g = 0 at the lateral ratio r (w = ln r): its stop (status, lam,
    message, strain error), its RelaxedPath, g and q [Pa]; ``robust``: from ``balance``."""

    r: float
    stop: _Stop
    path: RelaxedPath
    g: float
    q: float
    robust: bool = True

    @property
    def w(self) -> float:
        return math.log(self.r)

    @property
    def lam(self) -> float:
        return self.stop.lam

    @property
    def state(self):
        return self.path.state(self.stop.lam)


@dataclass
class Balances:
    """What the balances of one solve share: model, recorder, tuner, tolerances, the user's
    stability check; ``paths`` every RelaxedPath built (in order)."""

    model: Model
    rec: Recorder
    tuner: EwaldTuner
    f_tol: float
    max_steps: int
    strain_tol: float
    limits: SearchLimits
    stability_check: object
    paths: list = field(default_factory=list)

    def new_path(self, r, lam, x, warm=None):
        path = RelaxedPath(lateral_model(self.model, r), lam_start=lam, x_start=x,
                           tuner=self.tuner, rec=self.rec, f_tol=self.f_tol,
                           max_steps=self.max_steps, initial_displacement=warm)
        self.paths.append(path)
        return path

    def balance(self, r, lam, x, warm=None) -> Balance:
        """The balance at r by the tetragonal solver from (lam, positions x); raises
        Unbalanced when there is none (touching, clamping, budget, tolerance)."""
        path = self.new_path(r, lam, x, warm)
        try:
            stop, path, notes = _search(path, path.model, lam, self.strain_tol, self.limits,
                                        self.stability_check)
        except AffineOverlap:
            raise Unbalanced(r, None, path) from None
        if path not in self.paths:       # a saddle restart built a new path
            self.paths.append(path)
        if stop is None or stop.status != "converged":
            raise Unbalanced(r, stop if stop is not None else _Stop(
                "not-converged", notes, lam, np.nan), path)
        g, q = generalised_forces(pressure_tensor(path.state(stop.lam).ev, path.box(stop.lam)))
        return Balance(r, stop, path, g, q)

    def state_at(self, near, lam, r):
        """(path, relaxed state, g, q) at the box (lam, r), from the balance ``near`` mapped
        affinely."""
        x = near.state.positions * lateral_factors(r / near.r) * stretch(lam / near.lam)
        path = self.new_path(r, lam, x)
        st = path.state(lam)
        return (path, st) + generalised_forces(pressure_tensor(st.ev, path.box(lam)))

    def balance_near(self, near, r, lam, kuu, tol_u) -> Balance:
        """The balance at r by Newton steps lam <- lam exp(g / kuu) from the balance ``near``
        (kuu = K_uu [Pa]); ``balance`` from the last state when they touch or do not
        converge in NEWTON_STEPS."""
        try:
            cur = near
            for _ in range(NEWTON_STEPS):
                path, _, g, q = self.state_at(cur, lam, r)
                cur = Balance(r, _Stop("converged", "", lam, np.nan), path, g, q, robust=False)
                du = g / kuu
                if abs(du) < tol_u:
                    cur.stop.strain_err = math.hypot(tol_u, abs(g) / self.model.Y_MD)
                    return cur
                lam *= math.exp(du)
        except (AffineOverlap, RelaxedIntoContact):
            cur = near
        x = cur.state.positions * lateral_factors(r / cur.r) * stretch(lam / cur.lam)
        return self.balance(r, lam, x)


@dataclass
class _Search:
    """The search along s = d (w - w0) (module docstring): lo (f > 0: the root lies beyond),
    hi (f < 0), the balances in order. first_ok: the start may be accepted (not where it is
    locally unstable); s_max: the lateral contact limit, found when a step first goes beyond
    FIRST_UNSTABLE_STEP."""

    d: float
    first: Balance
    first_ok: bool
    model: Model
    pts: list = field(default_factory=list)
    lo: Balance | None = None
    hi: Balance | None = None
    s_max: float | None = None

    def __post_init__(self):
        self.pts = [self.first]
        self.lo = self.first

    def s(self, bal):
        return self.d * (bal.w - self.first.w)

    def f(self, bal):
        return self.d * bal.q

    def limit(self) -> float:
        if self.s_max is None:
            r_lo, r_hi = lateral_limits(self.model, self.first.lam, self.first.r)
            self.s_max = math.log(r_hi if self.d > 0 else 1.0 / r_lo)
        return self.s_max

    def slope(self, bal):
        """Secant df/ds (= dq/dw) at ``bal`` with the balance nearest to it."""
        o = min((p for p in self.pts if p is not bal), key=lambda p: abs(self.s(p) - self.s(bal)))
        ds = self.s(bal) - self.s(o)
        return (self.f(bal) - self.f(o)) / ds if ds != 0.0 else math.nan

    def step(self, bal):
        """|secant step| to the root from ``bal`` where f falls through it (else inf)."""
        sl = self.slope(bal)
        return abs(self.f(bal) / sl) if math.isfinite(sl) and sl < 0 else math.inf

    def add(self, bal):
        self.pts.append(bal)
        if self.f(bal) > 0:
            if self.s(bal) > self.s(self.lo):
                self.lo = bal
        elif self.hi is None or self.s(bal) < self.s(self.hi):
            self.hi = bal

    def accepted(self, tol):
        """The balance with the smallest secant step if below tol, else None."""
        cands = [p for p in self.pts if p is not self.first or self.first_ok]
        best = min(cands, key=self.step)
        return best if self.step(best) < tol else None

    def expand(self, bal):
        """The next s outside a bracket: the secant towards the root (at most 4 times the last
        step) where f falls, else double the last step; never past the lateral limit (None
        when there)."""
        s, sl = self.s(bal), self.slope(bal)
        prev = max((self.s(p) for p in self.pts if self.s(p) < s), default=0.0)
        step = 2.0 * (s - prev)
        if math.isfinite(sl) and sl < 0:
            step = min(-self.f(bal) / sl, 4.0 * (s - prev))
        nxt = s + step
        if nxt > FIRST_UNSTABLE_STEP and nxt >= self.limit():
            if self.s_max - s < max(1e-3 * self.s_max, 1e-12):
                return None
            nxt = 0.5 * (s + self.s_max)
        return nxt

    def lam_at(self, s):
        """lam at s: interpolated in log between the two nearest balances."""
        two = sorted(self.pts, key=lambda p: abs(self.s(p) - s))[:2]
        if len(two) < 2 or two[0].w == two[1].w:
            return two[0].lam
        t = (self.first.w + self.d * s - two[0].w) / (two[1].w - two[0].w)
        return math.exp(math.log(two[0].lam) + t * (math.log(two[1].lam) - math.log(two[0].lam)))


class _Accepted(Exception):
    """Ends Brent's iteration at an accepted balance: args (Balance,)."""


@dataclass
class Outcome:
    """The search's end: the accepted balance (None: no lateral balance before contact, why
    says so), the secant df/ds = dq/dw [Pa] and step |f / (df/ds)| [1] there, the balances
    evaluated."""

    balance: Balance | None
    slope: float
    step: float
    n_balances: int
    why: str = ""


def search_lateral(bals, first, *, d, first_step, first_ok, kuu, tol, tol_u) -> Outcome:
    """The lateral balance from ``first`` along d (module docstring). Raises Unbalanced when a
    balance ends without one (budget, tolerance) or after limits.max_expansions steps out
    (the option of the tetragonal bracket: this is the lateral one). first_step:
    (du, dw) of the first step; kuu: K_uu [Pa]; tol, tol_u: tolerances in w and u."""
    srch = _Search(d, first, first_ok, bals.model)
    du, dw = first_step
    s_new, lam_new = abs(dw), first.lam * math.exp(du)
    if s_new > FIRST_UNSTABLE_STEP and s_new >= srch.limit():
        s_new = 0.5 * srch.s_max

    def evaluate(s, lam):
        near = min(srch.pts, key=lambda p: abs(srch.s(p) - s))
        bal = bals.balance_near(near, first.r * math.exp(d * s), lam, kuu, tol_u)
        srch.add(bal)
        return bal

    def touching(why):
        return Outcome(None, math.nan, math.nan, len(srch.pts), why)

    for _ in range(bals.limits.max_expansions):
        try:
            bal = evaluate(s_new, lam_new)
        except Unbalanced as exc:
            stop = exc.args[1]
            if stop is not None and stop.status == "not-converged":
                raise
            # no balance at this ratio (touching or clamping): the lateral limit is here
            srch.s_max = s_new
            base = srch.s(srch.lo)
            if s_new - base < max(1e-3 * s_new, tol):
                return touching(f"no lateral balance before the structure touches at lateral "
                                f"ratio {first.r * math.exp(d * s_new) - 1:.4e}")
            s_new = 0.5 * (base + s_new)
            lam_new = srch.lam_at(s_new)
            continue
        best = srch.accepted(tol)
        if best is not None:
            return _robust(bals, srch, best, tol)
        if srch.hi is not None:
            break
        s_new = srch.expand(bal)
        if s_new is None:
            return touching(f"P_xx - P_yy keeps pushing L_x / L_y until the structure touches "
                            f"(lateral ratio {bal.r - 1:.4e}): no orthorhombic balance before "
                            f"contact")
        lam_new = srch.lam_at(s_new)
    else:
        raise Unbalanced(srch.pts[-1].r, _Stop(
            "not-converged", f"no sign change of P_xx - P_yy after {bals.limits.max_expansions} "
            f"steps (raise max_expansions) "
            f"in L_x / L_y", srch.pts[-1].lam, np.nan), srch.pts[-1].path)
    cache = {srch.s(p): p for p in srch.pts}

    def F(s):
        if s not in cache:
            cache[s] = evaluate(s, srch.lam_at(s))
            best = srch.accepted(tol)
            if best is not None:
                raise _Accepted(best)
        return srch.f(cache[s])

    try:
        # where f rises from the start before it falls, bisect until the start is not the
        # bracket's lower end (within tol of the start: its upper end is the balance)
        while srch.lo is first and not first_ok and srch.s(srch.hi) > tol:
            F(0.5 * srch.s(srch.hi))
        if srch.lo is first and not first_ok:
            raise _Accepted(srch.hi)
        root = brentq(F, srch.s(srch.lo), srch.s(srch.hi), xtol=tol,
                      rtol=4 * np.finfo(float).eps,
                      maxiter=_brent_iterations(srch.s(srch.lo), srch.s(srch.hi), tol))
        F(root)
        best = cache[root]
    except _Accepted as acc:
        best = acc.args[0]
    except RuntimeError as exc:      # brentq's maxiter
        raise Unbalanced(srch.pts[-1].r, _Stop("not-converged", str(exc), srch.pts[-1].lam,
                                               np.nan), srch.pts[-1].path) from None
    return _robust(bals, srch, best, tol)


def _robust(bals, srch, bal, tol) -> Outcome:
    """The Outcome at ``bal``, re-solved by the tetragonal solver at its ratio (its checks at
    that box) unless it came from there; its step (with the secant of ``bal``) must stay below
    10 tol (a saddle restart there may move it to another structure: Unbalanced)."""
    sl = srch.slope(bal)
    step = srch.step(bal)
    if not math.isfinite(step):          # the bracket closed below tol
        step = srch.s(srch.hi) - srch.s(srch.lo)
    if not bal.robust:
        new = bals.balance(bal.r, bal.lam, bal.state.positions)
        step = abs(srch.f(new) / sl) if sl < 0 else math.inf
        if not step < 10 * tol:
            raise Unbalanced(new.r, _Stop("not-converged", f"the tetragonal solver at the "
                                          f"lateral balance moved it ({new.stop.message})",
                                          new.lam, np.nan), new.path)
        bal = new
    return Outcome(bal, sl, max(step, tol), len(srch.pts))
