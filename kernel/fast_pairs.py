"""The fast forces of multiple time stepping (r-RESPA): the core and the near field of contacts.

Once pairs touch, the stiffest forces of the model are those of pairs at the core: the core's
curvature ``k(h) = F_c (n+1)/w (w/h)^(n+2)`` (``kernel.core``) is 10-1000 times the spring and
dipolar curvatures. MD integrates them in an inner loop of n velocity-Verlet sub-steps of dt/n
inside each outer step dt of the slow forces (impulse r-RESPA, Tuckerman, Berne and Martyna,
J. Chem. Phys. 97, 1990 (1992); ``kernel.respa``).

Why the near field is fast too: a pair at contact is held by the core against its own dipolar
pull (about F_c / 2). If that pull were a slow force, applied as impulses every dt, the pair
would ring at the core's frequency omega and sample the core force biased by the factor
(omega dt / 2) cot(omega dt / 2) at the outer steps (0.68 at omega dt = 1.9, the core of a
chain under 250 MV/m at dt = 380 ps; an exact property of the impulse map of a harmonic
oscillator under a constant force, checked in tests/test_md_contacts.py), and the extended
energy would jump by about 10 % of the core energy a box step injects. So the fast force of a
listed pair is the core plus the pair's bare dipolar energy
``U_dd = prefactor mu_i mu_j (r^2 - 3 z^2) / r^5`` switched off by a quintic smoothstep S(h)
between the gaps h = w and w + ``near_width``; the slow part is the full dipolar Ewald energy
minus the same term (``near``), so the sum is the model's energy exactly, and only the pull of
the rest of the structure (beyond about 1.1 sigma: the chain's second neighbours, 2 (zeta(4) - 1)
= 16 % of the contact pull) stays in the impulses. Bare dipoles (``model.mu``) are used in both
levels, also with mutual induction (the split is exact for any pair term).

The pressure takes the fast virial as its time average over the sub-steps (trapezoid, the
weights of the impulses the fast force delivers: by momentum balance its mean is the force that
holds the pair, whatever omega dt), the slow virial at the outer step (``virial_mean``).

``propagator`` returns ``init, propagate, near``:

- a Verlet pair list (``kernel.pair_list``) of the pairs within the fast range plus a buffer b,
  rebuilt when a particle may have moved b/2: at the start of an outer step for every particle
  (``stale`` of a straight drift of dt), after every sub-step for the particles of listed pairs;
- no sub-steps when no pair is listed: then the fast force vanishes during the whole step and
  the inner loop is one drift x += dt v (the same map as n sub-steps, to rounding);
- n chosen from the fast forces' stiffness: every sub-step's force loop returns the Gershgorin
  bound omega^2 <= max_i sum_j k_ij (1/m_i + 1/sqrt(m_i m_j)) (k_ij the spectral-norm bound of
  the pair's Hessian block) and the rate |v|/w of its particles (a particle must not cross the
  skin w in one sub-step); a step whose largest rate x dt/n exceeds ``safe_omega_dt`` is
  rejected and redone from its start with more sub-steps, and the next step's n aims at half
  of it, in powers of two. A step that would need more than ``max_inner_steps`` sub-steps
  raises ``InnerStepsExceeded`` naming that parameter.

All loops are Numba and serial (deterministic whatever the number of threads).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from kernel.core import CoreInfo, CoreParams
from kernel.efv import EFV
from kernel.pair_list import PairList, max_speed, stale
from kernel.pair_list import build as _rebuild
from kernel.space import min_image_1d

__all__ = ["FastStep", "InnerStepsExceeded", "propagator", "DEFAULT_MAX_INNER_STEPS",
           "DEFAULT_BUFFER", "DEFAULT_NEAR_WIDTH"]

DEFAULT_MAX_INNER_STEPS = 4096
"""Most sub-steps per outer step (a parameter of ``propagator`` and of ``solve_md``)."""

DEFAULT_BUFFER = 0.05
"""Verlet-list buffer b as a fraction of sigma."""

DEFAULT_NEAR_WIDTH = 1.0
"""Width of the near field's switch beyond the skin, as a fraction of sigma. The switch's own
curvature goes into both levels; at width sigma the slow remainder (1 - S) U_dd has a Hessian
norm below 11.2 prefactor mu^2 / sigma^5 per pair (max over the switch of |1 - S| 24/r^5 +
12 |S'|/r^4 + 2 |S''|/r^3), under the 24 of a pair at contact that ``stability.slow_frequency``
counts (at 0.1 sigma it would be 1110: the slow step would no longer resolve a pair crossing the
switch, measured as a 6 % extended-energy drift on SC at 250 MV/m, Y = 10 Pa)."""

_TARGET = 0.5
"""The next step's n aims at rate dt/n = _TARGET * safe_omega_dt (room to stiffen)."""


class InnerStepsExceeded(RuntimeError):
    """The fast forces need more sub-steps per outer step than ``max_inner_steps`` allows."""


@dataclass(frozen=True)
class FastStep:
    """The fast forces at the end of an outer step: U_core, U_near [J], W_core (3,3) [J] (at the
    end), virial_mean (3,3) [J] (core + near field, time average over the step's sub-steps),
    info (``core.CoreInfo``), n_inner (sub-steps), omega [1/s] (largest rate seen), n_rejected
    (redone attempts), n_pairs (listed pairs), n_close (pairs closer than two skin widths: a
    count of the pairs at the core that does not flicker with the thermal motion of lightly
    loaded pairs across the skin's edge)."""

    U_core: float
    U_near: float
    W_core: np.ndarray
    virial_mean: np.ndarray
    info: CoreInfo
    n_inner: int
    omega: float
    n_rejected: int = 0
    n_pairs: int = 0
    n_close: int = 0


@njit(cache=True)
def _switch(h, w, width):
    """(S, dS/dh, d2S/dh2) of the quintic smoothstep from 1 at h <= w to 0 at h >= w + width."""
    t = (h - w) / width
    if t <= 0.0:
        return 1.0, 0.0, 0.0
    if t >= 1.0:
        return 0.0, 0.0, 0.0
    s = 1.0 - t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
    return (s, -30.0 * t * t * (1.0 - t) * (1.0 - t) / width,
            -60.0 * t * (1.0 - t) * (1.0 - 2.0 * t) / (width * width))


@njit(cache=True)
def _core_pair(h, w, fc, n_exp):
    """(energy [J], force f = -dU/dr [N], curvature [N/m]) of the core at gap 0 < h < w."""
    q = w / h
    qn = q ** n_exp
    return (fc * w / n_exp * (qn - 1.0 - n_exp * (1.0 - h / w)), fc * (qn * q - 1.0),
            fc * (n_exp + 1) / w * qn * q * q)


@njit(cache=True)
def _pair_forces(x, box, radii, w, fc, n_exp, mu, pref, width, pairs, n_pairs, active,
                 n_active, inv_m, sq_inv_m, f, fnear, ksum, out):
    """Core forces into f, near-field forces into fnear (the same array or not) for the listed
    pairs (rows of active particles are zeroed first; others are never touched). Returns the
    Gershgorin bound omega^2 [1/s^2] (inf with an overlap). out = U_core, W_core (9), contacts,
    overlaps, min distance, min gap, max core force, U_near, W_near (9), pairs closer than two
    skin widths."""
    for q in range(n_active):
        a = active[q]
        ksum[a] = 0.0
        for c in range(3):
            f[a, c] = 0.0
            fnear[a, c] = 0.0
    for c in range(26):
        out[c] = 0.0
    out[12] = np.inf
    out[13] = np.inf
    overlap = False
    d = np.empty(3)
    for p in range(n_pairs):
        i = pairs[p, 0]
        j = pairs[p, 1]
        r2 = 0.0
        for c in range(3):
            d[c] = min_image_1d(x[i, c] - x[j, c], box[c])
            r2 += d[c] * d[c]
        contact = radii[i] + radii[j]
        rn = contact + w + width
        if r2 >= rn * rn:
            continue
        r = math.sqrt(r2)
        h = r - contact
        if h <= 0.0:
            overlap = True
            out[0] = np.inf
            out[10] += 1.0
            out[11] += 1.0
            out[12] = min(out[12], r)
            out[13] = min(out[13], h)
            out[14] = np.inf
            out[25] += 1.0
            continue
        k = 0.0
        if h < 2.0 * w:
            out[25] += 1.0
        if h < w:
            e, fp, k = _core_pair(h, w, fc, n_exp)
            fr = fp / r
            out[0] += e
            for a in range(3):
                f[i, a] += fr * d[a]
                f[j, a] -= fr * d[a]
                for b in range(3):
                    out[1 + 3 * a + b] += d[a] * fr * d[b]
            out[10] += 1.0
            out[12] = min(out[12], r)
            out[13] = min(out[13], h)
            out[14] = max(out[14], fp)
        amp = pref * mu[i] * mu[j]
        if amp != 0.0:
            s, ds, dds = _switch(h, w, width)
            g = amp / (r2 * r2 * r)
            u = g * (r2 - 3.0 * d[2] * d[2])
            c5 = 1.0 - 5.0 * d[2] * d[2] / r2
            us = u * ds / r
            out[15] += s * u
            for a in range(3):
                fa = s * 3.0 * g * (d[a] * c5 + (2.0 * d[2] if a == 2 else 0.0)) - us * d[a]
                fnear[i, a] += fa
                fnear[j, a] -= fa
                for b in range(3):
                    out[16 + 3 * b + a] += d[b] * fa
            # spectral norm of the Hessian of S U: |S| |U''| + 2 |S'| |U'| + |S''| |U|, with
            # |grad U_dd| <= 6 |amp| / r^4 and |hess U_dd| <= 24 |amp| / r^5
            k += abs(amp) / (r2 * r) * (24.0 * s / r2 + 12.0 * abs(ds) / r) + abs(dds * u)
        ksum[i] += k * (inv_m[i] + sq_inv_m[i] * sq_inv_m[j])
        ksum[j] += k * (inv_m[j] + sq_inv_m[i] * sq_inv_m[j])
    if overlap:
        return np.inf
    w2 = 0.0
    for q in range(n_active):
        w2 = max(w2, ksum[active[q]])
    return w2


@njit(cache=True)
def _substeps(x, v, f, inv_m, sq_inv_m, box, radii, w, fc, n_exp, mu, pref, width, h, n_sub,
              pairs, counts, active, is_active, x_ref, half_b, ksum, out, vsum):
    """n_sub velocity-Verlet sub-steps of h under the fast forces (x, v, f in place; x not
    wrapped); counts = [n_pairs, n_active, builds]; vsum (9) gets the sum of the fast virial
    over the sub-steps' ends. Returns the largest rate^2 [1/s^2] seen (omega^2, or (|v|/w)^2
    of a particle of a listed pair), or -1 when a rebuild overflowed the pair capacity (the
    caller restores the step's start and retries)."""
    w2max = 0.0
    inv_w2 = 1.0 / (w * w)
    npart = x.shape[0]
    for c in range(9):
        vsum[c] = 0.0
    for s in range(n_sub):
        na = counts[1]
        for q in range(na):
            a = active[q]
            for c in range(3):
                v[a, c] += 0.5 * h * f[a, c] * inv_m[a]
        for i in range(npart):
            for c in range(3):
                x[i, c] += h * v[i, c]
        if stale(x, v, x_ref, box, 0.0, half_b, active, na):
            for q in range(na):
                for c in range(3):
                    f[active[q], c] = 0.0
            n, na = _rebuild(x, box, radii, w + width + 2.0 * half_b, pairs, active, is_active)
            if n > pairs.shape[0]:
                return -1.0
            counts[0] = n
            counts[1] = na
            counts[2] += 1
            for i in range(npart):
                for c in range(3):
                    x_ref[i, c] = x[i, c]
        w2 = _pair_forces(x, box, radii, w, fc, n_exp, mu, pref, width, pairs, counts[0],
                          active, na, inv_m, sq_inv_m, f, f, ksum, out)
        w2max = max(w2max, w2)
        for c in range(9):
            vsum[c] += out[1 + c] + out[16 + c]
        v2 = 0.0
        for q in range(na):
            a = active[q]
            for c in range(3):
                v[a, c] += 0.5 * h * f[a, c] * inv_m[a]
            v2 = max(v2, v[a, 0] * v[a, 0] + v[a, 1] * v[a, 1] + v[a, 2] * v[a, 2])
        w2max = max(w2max, v2 * inv_w2)
    return w2max


@njit(cache=True)
def _drift(x, v, dt):
    for i in range(x.shape[0]):
        for c in range(3):
            x[i, c] += dt * v[i, c]


@njit(cache=True)
def _wrap(x, box):
    """x into [0, L) in place, the same numbers as ``kernel.space.wrap`` (np.mod is fmod with
    the divisor's sign, then L itself folded to 0)."""
    for i in range(x.shape[0]):
        for c in range(3):
            r = np.fmod(x[i, c], box[c])
            if r < 0.0:
                r += box[c]
            if r >= box[c]:
                r -= box[c]
            x[i, c] = r


def _pow2_at_least(r):
    return 1 if r <= 1.0 else 1 << int(math.ceil(math.log2(r)))


def propagator(params: CoreParams, masses, box, *, mu=None, prefactor=0.0,
               safe_omega_dt: float, max_inner_steps: int = DEFAULT_MAX_INNER_STEPS,
               buffer=None, near_width=None):
    """The fast part of r-RESPA for ``kernel.respa`` (module docstring).

    Parameters
    ----------
    params : core.CoreParams (radii included when polydisperse).
    masses : (N,) or scalar [kg].
    box : (3,) [m], fixed for the propagator's life.
    mu : (N,) [C m] bare z-dipoles of the near field (None: no near field); prefactor [m/F]
        1/(4 pi eps0 eps_m).
    safe_omega_dt : largest rate x sub-step accepted [1] (``stability.SAFE_OMEGA_DT``).
    max_inner_steps : most sub-steps per outer step (``InnerStepsExceeded`` beyond).
    buffer : Verlet-list buffer b [m] (default DEFAULT_BUFFER sigma).
    near_width : width of the near field's switch beyond the skin [m] (default
        DEFAULT_NEAR_WIDTH sigma; at most half the shortest box side minus the core's range
        ``params.r_cut``, so that every pair has one image in the near field; no near field
        when that is <= 0).

    Returns
    -------
    init(x) -> (energy [J], forces (N,3) [N], FastStep) at positions x [m];
    propagate(x, v, f, dt) -> (x, v, energy, forces, FastStep): the fast dynamics of one outer
    step dt [s] from x, velocities v [m/s] (after the slow half kick) and the fast forces f at
    x (new arrays; x wrapped into the box as ``kernel.space.wrap`` does, so the integrator
    needs no shift_fn);
    near(x) -> (energy [J], forces (N,3) [N], virial (3,3) [J]) of the near field alone at the
    positions of the last init or propagate (wrapped or not): what the slow part subtracts.
    """
    box = np.ascontiguousarray(box, dtype=np.float64)
    if not (safe_omega_dt > 0 and isinstance(max_inner_steps, (int, np.integer))
            and max_inner_steps >= 1):
        raise ValueError(f"safe_omega_dt must be > 0 and max_inner_steps an integer >= 1, got "
                         f"{safe_omega_dt!r} and {max_inner_steps!r}")
    w = params.skin * params.sigma
    width = DEFAULT_NEAR_WIDTH * params.sigma if near_width is None else float(near_width)
    # the near field must vanish before half the shortest side (one image per pair: the
    # minimum image is continuous there); only tiny boxes (N = 27 flattened below 4.1 sigma)
    # shrink it, and without room for it the dipoles stay entirely slow
    room = 0.5 * float(box.min()) - params.r_cut
    width = min(width, room)
    if width <= 0.0:
        mu, width = None, w
    buffer = DEFAULT_BUFFER * params.sigma if buffer is None else float(buffer)
    fc, n_exp, pref = float(params.force_scale), int(params.exponent), float(prefactor)
    st = {"n": 1, "out": np.empty(26), "vsum": np.empty(9)}

    def setup(n):
        st["radii"] = (np.full(n, 0.5 * float(params.sigma)) if params.radii is None
                       else np.ascontiguousarray(params.radii, dtype=np.float64))
        st["mu"] = (np.zeros(n) if mu is None
                    else np.ascontiguousarray(np.broadcast_to(mu, (n,)), dtype=np.float64))
        m = np.broadcast_to(np.asarray(masses, float), (n,)).astype(float)
        st["inv_m"], st["sq_inv_m"] = 1.0 / m, np.sqrt(1.0 / m)
        st["list"] = PairList(n, st["radii"], w + width, buffer)
        st["ksum"], st["n"] = np.zeros(n), 1

    def forces(x, f, fnear):
        pl = st["list"]
        return _pair_forces(x, box, st["radii"], w, fc, n_exp, st["mu"], pref, width,
                            pl.pairs, pl.counts[0], pl.active, pl.counts[1], st["inv_m"],
                            st["sq_inv_m"], f, fnear, st["ksum"], st["out"])

    def result(f, w_mean, n_inner, w2, n_rejected):
        o = st["out"]
        info = CoreInfo(int(o[10]), int(o[11]), float(o[12]), float(o[13]), float(o[14]))
        st["w_end"] = o[1:10] + o[16:25]
        step = FastStep(float(o[0]), float(o[15]), o[1:10].reshape(3, 3).copy(),
                        w_mean.reshape(3, 3), info, n_inner, math.sqrt(w2), n_rejected,
                        int(st["list"].counts[0]), int(o[25]))
        return float(o[0]) + float(o[15]), f, step

    def init(x):
        x = np.array(x, dtype=np.float64)
        setup(len(x))
        st["list"].build(x, box)
        f = np.zeros_like(x)
        w2 = forces(x, f, f)
        return result(f, st["out"][1:10] + st["out"][16:25], 0, w2, 0)

    def propagate(x, v, f, dt):
        pl = st["list"]
        x, v, f = np.array(x, dtype=np.float64), np.array(v, dtype=np.float64), f.copy()
        if stale(x, v, pl.x_ref, box, dt, pl.half_b, pl.active, -1):
            pl.build(x, box, max_speed(v) * dt)
            forces(x, f, f)
        if pl.counts[0] == 0:               # nothing within reach during the whole step
            _drift(x, v, dt)
            _wrap(x, box)
            forces(x, f, f)
            st["n"] = 1
            e, f, step = result(f, np.zeros(9), 1, 0.0, 0)
            return x, v, e, f, step
        return _resolved(x, v, f, dt)

    def _resolved(x0, v0, f0, dt):
        pl, n, rejected, w_start = st["list"], st["n"], 0, st["w_end"].copy()
        while True:
            x, v, f = x0.copy(), v0.copy(), f0.copy()
            w2 = _substeps(x, v, f, st["inv_m"], st["sq_inv_m"], box, st["radii"], w, fc,
                           n_exp, st["mu"], pref, width, dt / n, n, pl.pairs, pl.counts,
                           pl.active, pl.is_active, pl.x_ref, pl.half_b, st["ksum"],
                           st["out"], st["vsum"])
            rate_h = math.sqrt(w2) * dt / n if w2 >= 0 else 0.0
            if w2 >= 0 and rate_h <= safe_omega_dt:
                break
            if w2 < 0:                       # the pair capacity overflowed: grow, redo
                pl.grow(len(pl.pairs))
            else:
                rejected += 1
                if n >= max_inner_steps:
                    raise InnerStepsExceeded(
                        f"the fast forces need more than max_inner_steps = {max_inner_steps} "
                        f"sub-steps per outer step of {dt:.3e} s (rate x sub-step = "
                        f"{rate_h:.3g} > {safe_omega_dt:g}); raise max_inner_steps or lower dt")
                need = (2 * n if not math.isfinite(rate_h)
                        else max(2 * n, _pow2_at_least(rate_h * n / (_TARGET * safe_omega_dt))))
                n = min(need, max_inner_steps)
            # the list at the step's start again (f0 holds for it: every pair within the fast
            # range at x0 is listed again)
            pl.build(x0, box, max_speed(v0) * dt)
        r = rate_h * n / (_TARGET * safe_omega_dt)    # sub-steps that would hit the target
        st["n"] = min(_pow2_at_least(r), max_inner_steps) if r > n or r < 0.25 * n else n
        o = st["out"]
        w_mean = (st["vsum"] + 0.5 * (w_start - o[1:10] - o[16:25])) / n   # trapezoid
        e, f, step = result(f, w_mean, n, w2, rejected)
        _wrap(x, box)
        return x, v, e, f, step

    def near(x):
        x = np.ascontiguousarray(x, dtype=np.float64)
        pl = st["list"]
        if pl.counts[0] == 0 or not st["mu"].any():
            return 0.0, np.zeros_like(x), np.zeros((3, 3))
        scratch, fnear = np.zeros_like(x), np.zeros_like(x)
        _pair_forces(x, box, st["radii"], w, fc, n_exp, st["mu"], pref, width, pl.pairs,
                     pl.counts[0], pl.active, pl.counts[1], st["inv_m"], st["sq_inv_m"],
                     scratch, fnear, st["ksum"], st["scratch_out"])
        o = st["scratch_out"]
        return float(o[15]), fnear, o[16:25].reshape(3, 3).copy()

    st["scratch_out"] = np.empty(26)
    return init, propagate, near
