"""The paper's MD protocol (Appendix B): NVT cycles with box updates until P_z = P_xy, through
contacts.

One cycle (``md_cycle.run_cycle``): NVT dynamics at the current box, equilibrate for t_equil,
gather P_z, P_xy over t_gather. Then (``_box_step``) change L_z by s L_z0 sign(P_z - P_xy) at
constant volume (positions follow affinely), and repeat.

The repulsive core is a force, and a pair at the core is a state: the run goes on through first
contacts and chain formation. The dynamics is r-RESPA (``md_cycle``): springs and dipoles in the
outer step dt (the paper's 380 ps), the core in sub-steps resolved from its own stiffness
(``kernel.fast_pairs``), the Nose-Hoover chain absorbing the released dipolar energy; the
extended energy is checked instead of the kinetic energy.

Converged (``_converged``) when the box stops drifting: at least ``n_window`` cycles since the
cycle before the first sign change of Delta P = P_z - P_xy, and in the last n_window cycles the
sign changed at least n_window/2 times (a monotonic approach changes it never, a box bouncing
around the balance point every cycle or two). Strain = mean over those cycles; strain_err = half
the range they span (the balance point lies inside the bounce) combined in quadrature with the
statistical error of Delta P (block averages within each gather, then over the window) divided by
the modulus Y_MD. ``refine_s=True`` halves s at each sign change and stops when s < s_min
(resolves strains far below the faithful s); a pair joining or leaving the core restarts the
refinement at s (``_steady``). A balance with pairs inside the core's skin at the end is status
``contact`` (the count, the mean over the window's gathers, and the time of the
first contact in the message and details).

Stops without a balance point: a dt above the slow forces' bound
(``stability.slow_frequency``) is refused with status ``unstable`` unless dt="auto"; the
integration checks of ``md_cycle`` (extended energy, finite state, core sub-steps) end it
``unstable``; a box step that would push a pair through the core is ``unstable`` (lower s);
``clamped`` is the one runaway: the strain would pass ``strain_limit`` with P_z - P_xy still
pulling the same way, so no balance exists on the path up to there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from kernel import core, fast_pairs
from kernel.constants import KB
from kernel.forcefield import EwaldTuner, Model
from kernel.space import stretched_box, wrap
from kernel.spring_laws import BondOverstretched

from .budget import (MIN_OMEGA_DT, Budget, BudgetExceeded, check_count, check_strain_step)
from .md_cycle import DEFAULT_ENERGY_TOL, Protocol, State, Stop, run_cycle
from .path import start_point, stretch
from .result import Recorder, StrainResult, zero_field_result
from .stability import SAFE_OMEGA_DT, slow_frequency

__all__ = ["solve_md", "DEFAULT_DT", "DEFAULT_S"]

DEFAULT_DT = 380e-12
"""The paper's time step h = 380 ps (Section 5)."""

DEFAULT_S = 1e-3
"""Box increment s of Appendix B stage 4 (the paper gives none). Fig. 4/5: 12 % strain reached
well within 100 us of 418 ns cycles (at most 240 cycles), so s >= 5e-4; 1e-3 reaches 10 % in 100
cycles and bounces by 0.1 % at the balance point, the resolution of the faithful protocol."""


@dataclass
class _History:
    """Per-cycle averages: strain, Delta P [Pa], its block s.e.m. [Pa], mean pressure tensor,
    mean pairs at the core and closer than two skin widths over the gather, sign of Delta P, and
    the index of the cycle before its first sign change."""

    strain: list = field(default_factory=list)
    dP: list = field(default_factory=list)
    sem: list = field(default_factory=list)
    P: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    close: list = field(default_factory=list)
    signs: list = field(default_factory=list)
    first_change: int | None = None

    def add(self, lam, gathered, counts) -> tuple[float, bool]:
        """Append one cycle; returns the sign of its Delta P and whether it changed."""
        G = np.array(gathered)
        dps = G[:, 2, 2] - 0.5 * (G[:, 0, 0] + G[:, 1, 1])
        self.strain.append(lam - 1.0)
        self.dP.append(float(dps.mean()))
        self.sem.append(_block_sem(dps))
        self.P.append(G.mean(axis=0))
        self.contacts.append(float(counts[0]))
        self.close.append(float(counts[1]))
        sgn = 1.0 if self.dP[-1] > 0 else -1.0
        changed = bool(self.signs) and sgn != self.signs[-1]
        if changed and self.first_change is None:
            self.first_change = len(self.signs) - 1   # the bounce starts at the cycle before
        self.signs.append(sgn)
        return sgn, changed

    def window_stat(self, n_window, Y):
        """Statistical strain error of the window: block s.e.m. of Delta P over Y [1]."""
        sem = np.array(self.sem[-n_window:], float)
        sem = sem[np.isfinite(sem)]
        if sem.size == 0:
            return 0.0
        return float(math.sqrt(np.sum(sem ** 2)) / sem.size / Y)


def _block_sem(x, n_blocks=5):
    """Standard error of the mean of a correlated series from n_blocks block means."""
    x = np.asarray(x, float)
    nb = min(n_blocks, len(x))
    if nb < 2:
        return float("nan")
    b = np.array([c.mean() for c in np.array_split(x, nb)])
    return float(b.std(ddof=1) / math.sqrt(nb))


def _time_step(dt, omega, parts):
    """(dt, dt_safe, refusal): dt [s] resolved ("auto": min(380 ps, safe step)); refusal is the
    message for a dt above the safe step (None otherwise). omega: the slow forces' bound."""
    dt_safe = SAFE_OMEGA_DT / omega
    if isinstance(dt, str):
        if dt != "auto":
            raise ValueError(f"dt must be a time step [s] or 'auto', got {dt!r}")
        return min(DEFAULT_DT, dt_safe), dt_safe, None
    if not (isinstance(dt, (int, float, np.integer, np.floating)) and math.isfinite(dt)
            and dt > 0):
        raise ValueError(f"dt must be a positive time step [s] or 'auto', got {dt!r}")
    if omega * dt < MIN_OMEGA_DT:
        raise ValueError(f"dt = {dt:g} s is below what double precision can use: omega_max dt = "
                         f"{omega * dt:.1e} < {MIN_OMEGA_DT:g} (omega_max = {omega:.3e} rad/s), "
                         f"where rounding over a period outgrows the Verlet error; use dt >= "
                         f"{MIN_OMEGA_DT / omega:.3e} s (largest safe step {dt_safe:.3e} s)")
    if dt > dt_safe:
        return dt, dt_safe, (f"refused: dt = {dt:.3e} s exceeds the largest safe step "
                             f"{dt_safe:.3e} s (omega_max = {omega:.3e} rad/s: springs "
                             f"{parts['springs']:.2e}, dipoles at contact "
                             f"{parts['dipoles']:.2e}; the core has its own sub-steps); pass "
                             f"dt <= {dt_safe:.3e} or dt='auto'")
    return dt, dt_safe, None


def _protocol(*, dt, dt_safe, temperature, t_equil, t_gather, s, max_cycles, refine_s, s_min,
              n_window, seed, record, tau, chain_length, strain_limit, max_inner_steps,
              energy_tol) -> Protocol:
    if not (math.isfinite(temperature) and temperature > 0):
        raise ValueError(f"temperature must be > 0 K for md (use quasistatic at T = 0), "
                         f"got {temperature!r}")
    for name, value in (("t_equil", t_equil), ("t_gather", t_gather)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite time > 0 [s], got {value!r}")
    if not 0 < strain_limit < 1:
        raise ValueError(f"strain_limit must be in (0, 1), got {strain_limit!r}")
    if not (isinstance(energy_tol, (int, float, np.integer, np.floating)) and energy_tol > 0
            and math.isfinite(energy_tol)):
        raise ValueError(f"energy_tol must be a finite number > 0 [1], got {energy_tol!r}")
    s = check_strain_step("s", s)
    if refine_s:
        s_min = check_strain_step("s_min", s_min)
    n_window = check_count("n_window", n_window, minimum=2)
    max_cycles = check_count("max_cycles", max_cycles)
    max_inner_steps = check_count("max_inner_steps", max_inner_steps)
    return Protocol(dt=dt, dt_safe=dt_safe, n_equil=max(1, int(round(t_equil / dt))),
                    n_gather=max(1, int(round(t_gather / dt))), kT=KB * temperature,
                    tau=100.0 * dt if tau is None else tau, chain_length=chain_length,
                    s=float(s), refine_s=refine_s, s_min=s_min, n_window=n_window,
                    max_cycles=max_cycles, strain_limit=strain_limit, seed=seed, record=record,
                    max_inner_steps=max_inner_steps, energy_tol=float(energy_tol))


def _converged(model, proto, hist, state, changed, cycle) -> Stop | None:
    """Bounce convergence (faithful s) or refinement below s_min (refine_s); updates state.s."""
    n_window = proto.n_window
    if proto.refine_s:
        if not _steady(hist, 2):     # a pair joined or left the core: the balance moved
            state.s = proto.s
        elif changed:
            state.s *= 0.5
        if state.s < proto.s_min:
            strain = 0.5 * (hist.strain[-1] + hist.strain[-2])
            stat = hist.window_stat(n_window, model.Y_MD)
            err = math.hypot(0.5 * abs(hist.strain[-1] - hist.strain[-2]), stat)
            return _balance(state, hist, 2, Stop(
                "converged", f"refined: s = {state.s:.2e} after {cycle + 1} cycles", strain,
                err, np.mean(hist.P[-2:], axis=0)))
    elif hist.first_change is not None and len(hist.signs) - hist.first_change >= n_window:
        ws = hist.signs[-n_window:]
        n_changes = sum(1 for a, b in zip(ws[:-1], ws[1:]) if a != b)
        if n_changes >= n_window // 2:
            xs = np.array(hist.strain[-n_window:])
            stat = hist.window_stat(n_window, model.Y_MD)
            err = math.hypot(0.5 * float(np.ptp(xs)), stat)
            return _balance(state, hist, n_window, Stop(
                "converged", f"box bounces around the balance point: {n_changes} sign changes "
                f"of P_z - P_xy in the last {n_window} cycles ({cycle + 1} cycles)",
                float(xs.mean()), err, np.mean(hist.P[-n_window:], axis=0)))
    return None


def _steady(hist, window) -> bool:
    """The pairs at the core did not change over the last ``window`` cycles: the range of the
    cycles' mean counts of pairs closer than two skin widths is below half a pair (or 1 % of
    them); the count in the skin itself flickers with lightly loaded pairs at its edge, at 30 K
    already (``FastStep.n_close``). While pairs still fall into the core, for microseconds at
    25-50 MV/m on random N = 64-128, the balance point moves with them, and the refinement,
    which ends after a few halvings, would stop on a passing state (random N = 128, 25 MV/m,
    30 K, 19 ns cycles: 1 pair held and strain -2e-5, where 38 ns cycles reach 6 pairs and
    +2.2e-3, quasistatic 7 pairs and +2.17e-3)."""
    c = hist.close[-window:]
    return len(c) < 2 or float(np.ptp(c)) < max(0.5, 0.01 * float(np.mean(c)))


def _balance(state, hist, window, stop: Stop) -> Stop:
    """A balance point: status contact when pairs are held at the core (at the end, or on
    average over the window's gathers: a lightly loaded pair may be just outside the skin at
    the last step)."""
    n_end = state.ev.core_info.n_contacts
    c = hist.close[-window:]
    mean = float(np.mean(hist.contacts[-window:]))
    # pairs still joining at the end (a slow coarsening): the balance belongs to that window
    stop.details.update(n_contacts_window_mean=mean, n_close_window_change=c[-1] - c[0])
    if n_end > 0 or mean > 0:
        stop.status = "contact"
        stop.message += (f"; {n_end} pair(s) held at the core at the end ({mean:.1f} on "
                         f"average over the last {window} gathers; pairs within two skin "
                         f"widths {c[-1] - c[0]:+.1f} from the first to the last), first "
                         f"contact at t = "
                         f"{state.t_first_contact:.3e} s (strain "
                         f"{state.strain_first_contact:.4e})")
    return stop


def _box_step(model, proto, hist, state, sgn) -> Stop | None:
    """Appendix B stage 4: L_z -> L_z + delta, delta = s L_z0 sign(dP) ("a tiny fraction s of
    L_z^0"; additive, so the bounce does not drift by s^2 per cycle), L_x = L_y follow at
    constant volume. Refuses a step beyond strain_limit (the runaway: clamped) or one that
    would push a pair through the core (unstable: s too large for the core's skin)."""
    lam = state.lam
    new_lam = lam + state.s * sgn
    if abs(new_lam - 1.0) > proto.strain_limit:
        return Stop("clamped", f"strain running away: |strain| would exceed strain_limit = "
                    f"{proto.strain_limit} with P_z - P_xy still of sign {sgn:+.0f} after "
                    f"{len(hist.strain)} cycles: no balance on the path up to there (the "
                    f"dipolar stress outgrows the springs and the core)", lam - 1.0, np.nan,
                    hist.P[-1])
    new_box = stretched_box(model.box0, new_lam)
    x_new = wrap(state.x * stretch(new_lam / lam), new_box)
    _, cinfo = core.repulsion_with_info(x_new, new_box, params=model.core)
    if cinfo.n_overlaps > 0:
        return Stop("unstable", f"the box step to strain {new_lam - 1:.4e} would push "
                    f"{cinfo.n_overlaps} pair(s) through the core (r_min = "
                    f"{cinfo.min_distance / model.sigma:.4f} sigma): lower s", lam - 1.0,
                    np.nan, hist.P[-1])
    state.x = x_new
    state.lam = new_lam
    return None


def _not_converged(model, proto, hist, state, why) -> Stop:
    """No balance: the strain is NaN (the box where it stopped is details["strain_at_stop"]);
    the last window's mean strain and its spread go to details, its mean pressure to P_z,
    P_xy."""
    w = min(proto.n_window, len(hist.strain))
    if w == 0:
        return Stop("not-converged", why, state.lam - 1.0, np.nan, None)
    xs = np.array(hist.strain[-w:])
    stat = hist.window_stat(proto.n_window, model.Y_MD)
    return Stop("not-converged", why, state.lam - 1.0, np.nan, np.mean(hist.P[-w:], axis=0),
                {"strain_window_mean": float(xs.mean()),
                 "strain_window_err": math.hypot(0.5 * float(np.ptp(xs)), stat)})


def _series(proto, hist, state):
    series = {k: np.array(vv) for k, vv in state.series.items()}
    series["dP"] = series["P_z"] - series["P_xy"]
    series["cycle_strain"] = np.array(hist.strain)
    series["cycle_dP"] = np.array(hist.dP)
    series["cycle_n_contacts"] = np.array(hist.contacts)
    series["cycle_n_close"] = np.array(hist.close)
    series["cycle_time"] = (np.arange(1, len(hist.strain) + 1)
                            * (proto.n_equil + proto.n_gather) * proto.dt)
    return series


def _record(rec, proto, hist, state, tuner, stop: Stop) -> StrainResult:
    """The StrainResult of a run that ended with ``stop``."""
    model = rec.model
    series = _series(proto, hist, state) if proto.record else None
    n_steps = max(1, int(round(state.t_sim / proto.dt)))
    det = {"dt": proto.dt, "dt_safe": proto.dt_safe, "n_cycles": len(hist.strain),
           "s_final": state.s, "n_equil": proto.n_equil, "n_gather": proto.n_gather,
           "tau": proto.tau, "n_tunes": tuner.n_tunes, "cycle_strain": np.array(hist.strain),
           "cycle_dP": np.array(hist.dP), "cycle_dP_sem": np.array(hist.sem),
           "cycle_n_contacts": np.array(hist.contacts), "cycle_n_close": np.array(hist.close),
           "t_sim": state.t_sim,
           "t_first_contact": state.t_first_contact,
           "strain_first_contact": state.strain_first_contact,
           "inner_steps_mean": state.n_inner / n_steps, "inner_steps_max": state.max_inner,
           "inner_rejected": state.n_rejected, "energy_drift_max": state.max_drift
           } | stop.details
    # regression of Delta P on strain over the window: a sharper estimate of the root
    if len(hist.strain) >= 3:
        w = slice(-proto.n_window, None)
        xs, ys = np.array(hist.strain[w]), np.array(hist.dP[w])
        if np.ptp(xs) > 0:
            slope, icpt = np.polyfit(xs, ys, 1)
            if slope < 0:
                det["strain_regression"] = float(-icpt / slope)
    e_first = model.E if math.isfinite(state.t_first_contact) else math.nan
    return rec.result(status=stop.status, message=stop.message, strain=stop.strain,
                      strain_err=stop.strain_err, P=stop.P, ev=state.ev, params=state.params,
                      box=model.box0 * stretch(state.lam), positions=state.x, series=series,
                      details=det, E_first_contact=e_first)


def _cycles(model, proto, hist, state, tuner, rec) -> Stop:
    """The Appendix-B loop: cycles, convergence test, box steps, until a stop."""
    for cycle in range(proto.max_cycles):
        gathered, counts, stop = run_cycle(model, proto, state, tuner, rec, cycle)
        if stop is not None:
            return stop
        sgn, changed = hist.add(state.lam, gathered, counts)
        stop = (_converged(model, proto, hist, state, changed, cycle)
                or _box_step(model, proto, hist, state, sgn))
        if stop is not None:
            return stop
    return _not_converged(model, proto, hist, state,
                          f"no balance within max_cycles = {proto.max_cycles} cycles")


def solve_md(model: Model, *, dt=DEFAULT_DT, temperature=300.0, t_equil=380e-9, t_gather=38e-9,
             s=DEFAULT_S, max_cycles=400, refine_s=False, s_min=1e-6, n_window=8, seed=0,
             record=False, tau=None, chain_length=3, strain_limit=0.9,
             max_inner_steps=fast_pairs.DEFAULT_MAX_INNER_STEPS, energy_tol=DEFAULT_ENERGY_TOL,
             max_force_evals=None, max_seconds=None, start=None) -> StrainResult:
    """The paper's Appendix B protocol (NVT MD with box updates) through contacts, see the
    module docstring.

    Parameters
    ----------
    model : forcefield.Model.
    dt : outer time step [s] of the springs and dipoles (default the paper's 380 ps) or "auto"
        (min(380 ps, safe step)); checked against ``stability.slow_frequency`` (the dipoles at
        contact). The core is integrated in sub-steps chosen from its stiffness at every step
        (``kernel.fast_pairs``), at most ``max_inner_steps`` per step (default 4096).
    temperature : [K] (default 300); t_equil (Delta tau, default 380 ns) and t_gather (Delta t,
        default 38 ns) [s] as in Section 5.
    s : box increment as a fraction of L_z0 (default 1e-3, see DEFAULT_S): each cycle the strain
        moves by +-s; refine_s halves s at every sign change of Delta P and stops when it drops
        below s_min (default 1e-6).
    max_cycles : cycles before giving up (status not-converged; default 400).
    n_window : cycles of the convergence test and of the final average (default 8).
    seed : Maxwell-Boltzmann velocities. record : keep the time series (paper Fig. 5).
    tau : thermostat time [s] (default 100 dt, jax-md's default). chain_length : default 3.
    strain_limit : |strain| beyond which the run is stopped as a runaway (status clamped).
    energy_tol : largest drift of the extended energy per cycle (``md_cycle``; default 0.05)
        before the run is stopped as unstable.
    max_force_evals, max_seconds : the budget (``budget.Budget``; None: no limit): the run stops
        with status not-converged (strain NaN) before a force call beyond either; a force call
        is one evaluation of the springs and dipoles (the core's sub-steps are counted in
        details["inner_steps_mean"]).
    start : (positions (N,3) [m], box (3,) [m]) on the tetragonal path to start from instead of
        the model's stress-free start (e.g. a previous result, to switch the field off again).

    Returns
    -------
    StrainResult; status converged, or contact when pairs are held at the core at the balance.
    E_first_contact is the model's field when a pair reached the core during the run (NaN
    otherwise); details add t_first_contact [s], strain_first_contact, n_contacts_window_mean,
    the core's sub-steps (inner_steps_mean, inner_steps_max, inner_rejected) and
    energy_drift_max. With record, series adds per step "n_contacts", "dP" [Pa] and
    "extended_energy" [J], per cycle "cycle_n_contacts".
    """
    rec = Recorder(model, "md", Budget(max_force_evals=max_force_evals, max_seconds=max_seconds))
    if not model.electrostatics and start is None:
        return zero_field_result(rec)
    lam_start, x_start = start_point(model, start)
    omega, parts = slow_frequency(model, model.positions0, model.box0)
    dt, dt_safe, refusal = _time_step(dt, omega, parts)
    if refusal is not None:
        return rec.result(strain=np.nan, strain_err=np.nan, status="unstable", message=refusal,
                          box=model.box0, positions=model.positions0,
                          details={"dt_safe": dt_safe})
    proto = _protocol(dt=dt, dt_safe=dt_safe, temperature=temperature, t_equil=t_equil,
                      t_gather=t_gather, s=s, max_cycles=max_cycles, refine_s=refine_s,
                      s_min=s_min, n_window=n_window, seed=seed, record=record, tau=tau,
                      chain_length=chain_length, strain_limit=strain_limit,
                      max_inner_steps=max_inner_steps, energy_tol=energy_tol)
    tuner = EwaldTuner(model)
    state = State(lam=lam_start, x=x_start, s=proto.s, series={
        k: [] for k in ("time", "P_z", "P_xy", "strain", "n_contacts", "extended_energy")
    } if record else None)
    hist = _History()
    try:
        stop = _cycles(model, proto, hist, state, tuner, rec)
    except BudgetExceeded as exc:
        stop = _not_converged(model, proto, hist, state, str(exc))
    except BondOverstretched as exc:  # a step carried a chain past its contour length
        stop = Stop("unstable", f"{exc} (at t = {state.t_sim:.3e} s: lower dt)", np.nan,
                    np.nan, None)
    except Exception as exc:  # kernel errors become a status, never a crash of the campaign
        stop = Stop("failed", f"{type(exc).__name__}: {exc}", np.nan, np.nan, None)
    return _record(rec, proto, hist, state, tuner, stop)
