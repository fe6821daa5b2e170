"""The paper's MD protocol (Appendix B): NVT cycles with box updates until P_z = P_xy.

One cycle (``_run_cycle``): NVT velocity Verlet with a Nose-Hoover chain at the current box,
equilibrate for t_equil, gather P_z, P_xy over t_gather. Then (``_box_step``) change L_z by
s L_z0 sign(P_z - P_xy) at constant volume (positions follow affinely), and repeat.

Converged (``_converged``) when the box stops drifting: at least ``n_window`` cycles since the
cycle before the first sign change of Delta P = P_z - P_xy, and in the last n_window cycles the
sign changed at least n_window/2 times (a monotonic approach changes it never, a box bouncing
around the balance point every cycle or two). Strain = mean over those cycles; strain_err = half
the range they span (the balance point lies inside the bounce) combined in quadrature with the
statistical error of Delta P (block averages within each gather, then over the window) divided by
the modulus Y_MD. ``refine_s=True`` halves s at each sign change and stops when s < s_min
(resolves strains far below the faithful s).

Stops without a balance point: the time step is checked against the stiffest mode of the start
(``stability.stiffest_frequency``; a larger dt is refused with status ``unstable`` unless
dt="auto"); any pair inside the core's skin is dipolar clamping (Appendix A), status
``clamped``; a blow-up (kinetic energy above 50 times thermal, or non-finite) is classified by
``_classify_blowup`` as clamping (dipolar energy released, pairs close) or ``unstable``; a box
step that would bring pairs into contact, or a strain beyond ``strain_limit``, is ``clamped``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from kernel import core, integrators, lattice
from kernel.constants import KB
from kernel.forcefield import EwaldTuner, Model, pressure_tensor
from kernel.space import stretched_box, wrap
from kernel.spring_laws import BondOverstretched

from .budget import (MIN_OMEGA_DT, Budget, BudgetExceeded, check_count, check_strain_step)
from .path import start_point, stretch
from .result import Recorder, StrainResult, zero_field_result
from .stability import SAFE_OMEGA_DT, stiffest_frequency

__all__ = ["solve_md", "DEFAULT_DT", "DEFAULT_S"]

DEFAULT_DT = 380e-12
"""The paper's time step h = 380 ps (Section 5)."""

DEFAULT_S = 1e-3
"""Box increment s of Appendix B stage 4 (the paper gives none). Fig. 4/5: 12 % strain reached
well within 100 us of 418 ns cycles (at most 240 cycles), so s >= 5e-4; 1e-3 reaches 10 % in 100
cycles and bounces by 0.1 % at the balance point, the resolution of the faithful protocol."""

BLOWUP_KINETIC_FACTOR = 50.0
"""A run whose kinetic energy exceeds this many times its thermal value 3N kT/2 is blowing up."""


@dataclass(frozen=True)
class _Protocol:
    """Resolved settings of one run (SI)."""

    dt: float
    dt_safe: float
    n_equil: int
    n_gather: int
    kT: float
    tau: float
    chain_length: int
    s: float
    refine_s: bool
    s_min: float
    n_window: int
    max_cycles: int
    strain_limit: float
    seed: int
    record: bool
    ke_alarm: float


@dataclass
class _Stop:
    """How a run ends: status, message, strain [1], strain_err [1], pressure tensor [Pa] or None
    (strain NaN in the result unless converged), and extra details."""

    status: str
    message: str
    strain: float
    strain_err: float
    P: np.ndarray | None
    details: dict = field(default_factory=dict)


@dataclass
class _History:
    """Per-cycle averages: strain, Delta P [Pa], its block s.e.m. [Pa], mean pressure tensor,
    sign of Delta P, and the index of the cycle before its first sign change."""

    strain: list = field(default_factory=list)
    dP: list = field(default_factory=list)
    sem: list = field(default_factory=list)
    P: list = field(default_factory=list)
    signs: list = field(default_factory=list)
    first_change: int | None = None

    def add(self, lam, gathered) -> tuple[float, bool]:
        """Append one cycle; returns the sign of its Delta P and whether it changed."""
        G = np.array(gathered)
        dps = G[:, 2, 2] - 0.5 * (G[:, 0, 0] + G[:, 1, 1])
        self.strain.append(lam - 1.0)
        self.dP.append(float(dps.mean()))
        self.sem.append(_block_sem(dps))
        self.P.append(G.mean(axis=0))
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


@dataclass
class _State:
    """The run between cycles: box parameter lam, positions [m], velocities [m/s], thermostat
    chain, simulated time [s], last evaluation and Ewald parameters, s of the box step."""

    lam: float
    x: np.ndarray
    s: float
    v: np.ndarray | None = None
    chain: object = None
    t_sim: float = 0.0
    ev: object = None
    params: object = None
    series: dict | None = None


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
    message for a dt above the safe step (None otherwise)."""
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
                             f"{parts['springs']:.2e}, dipoles {parts['dipoles']:.2e}, core "
                             f"{parts['core']:.2e}); pass dt <= {dt_safe:.3e} or dt='auto'")
    return dt, dt_safe, None


def _protocol(model, *, dt, dt_safe, temperature, t_equil, t_gather, s, max_cycles, refine_s,
              s_min, n_window, seed, record, tau, chain_length, strain_limit) -> _Protocol:
    if not (math.isfinite(temperature) and temperature > 0):
        raise ValueError(f"temperature must be > 0 K for md (use quasistatic at T = 0), "
                         f"got {temperature!r}")
    for name, value in (("t_equil", t_equil), ("t_gather", t_gather)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite time > 0 [s], got {value!r}")
    if not 0 < strain_limit < 1:
        raise ValueError(f"strain_limit must be in (0, 1), got {strain_limit!r}")
    s = check_strain_step("s", s)
    if refine_s:
        s_min = check_strain_step("s_min", s_min)
    n_window = check_count("n_window", n_window, minimum=2)
    max_cycles = check_count("max_cycles", max_cycles)
    kT = KB * temperature
    return _Protocol(dt=dt, dt_safe=dt_safe, n_equil=max(1, int(round(t_equil / dt))),
                     n_gather=max(1, int(round(t_gather / dt))), kT=kT,
                     tau=100.0 * dt if tau is None else tau, chain_length=chain_length,
                     s=float(s), refine_s=refine_s, s_min=s_min, n_window=n_window,
                     max_cycles=max_cycles, strain_limit=strain_limit, seed=seed, record=record,
                     ke_alarm=BLOWUP_KINETIC_FACTOR * 1.5 * model.n * kT)


def _classify_blowup(model, proto, st, box, u_el_cycle, state, cycle) -> _Stop:
    """A blow-up: pairs collapsing faster than dt resolves (the dipolar curvature grows as r^-5
    on the way to contact) is clamping; otherwise a genuinely unstable step."""
    x = st.positions
    ok = np.all(np.isfinite(x))
    r_min = lattice.min_distance(wrap(x, box), box) if ok else float("nan")
    ke = st.kinetic
    kT = proto.kT
    what = (f"kinetic energy {ke / (1.5 * model.n * kT):.3g} times 3N kT/2"
            if math.isfinite(ke) else "non-finite energy or velocities")
    released = u_el_cycle - state.ev.U_el     # dipolar energy given up [J]
    if ok and (r_min < 2.0 * model.sigma or (math.isfinite(ke) and released > 0.5 * ke)):
        return _Stop("clamped", f"dipolar clamping: the structure collapses (dipolar energy "
                     f"released {released:.3e} J, r_min = {r_min / model.sigma:.3f} sigma, "
                     f"{what}) at t = {state.t_sim:.3e} s, strain {state.lam - 1:.4e}",
                     state.lam - 1.0, np.nan, None)
    return _Stop("unstable", f"{what} at t = {state.t_sim:.3e} s (cycle {cycle}); r_min = "
                 f"{r_min / model.sigma:.3f} sigma", np.nan, np.nan, None)


def _run_cycle(model, proto, state, tuner, rec, cycle):
    """One Appendix-B cycle at the current box; returns (gathered pressure tensors, None) or
    (None, _Stop) when pairs reach the core or the run blows up. Updates ``state``."""
    box = stretched_box(model.box0, state.lam)
    state.params = tuner.params(box)
    ffn = rec.force_function(box, state.params)
    init, step = integrators.nvt_nose_hoover(
        ffn, dt=proto.dt, kT=proto.kT, masses=model.mass, tau=proto.tau,
        chain_length=proto.chain_length, shift_fn=lambda p, b=box: wrap(p, b))
    st = init(state.x, velocities=state.v, seed=proto.seed, chain=state.chain)
    u_el_cycle = st.aux.U_el
    gathered = []
    ser = state.series
    for k in range(proto.n_equil + proto.n_gather):
        st = step(st)
        state.t_sim += proto.dt
        ev = state.ev = st.aux
        if ev.core_info.n_contacts > 0:
            state.x = st.positions
            ci = ev.core_info
            return None, _Stop("clamped", f"dipolar clamping: {ci.n_contacts} pair(s) reached "
                               f"the core (r_min = {ci.min_distance:.4e} m = "
                               f"{ci.min_distance / model.sigma:.4f} sigma) at t = "
                               f"{state.t_sim:.3e} s, strain {state.lam - 1:.4e}",
                               state.lam - 1.0, np.nan, pressure_tensor(ev, box))
        ke = st.kinetic
        if not (math.isfinite(st.energy) and math.isfinite(ke)) or ke > proto.ke_alarm:
            state.x = st.positions
            return None, _classify_blowup(model, proto, st, box, u_el_cycle, state, cycle)
        if k >= proto.n_equil or proto.record:
            P = pressure_tensor(ev, box, integrators.kinetic_virial(st.velocities, model.mass))
            if k >= proto.n_equil:
                gathered.append(P)
            if proto.record:
                ser["time"].append(state.t_sim)
                ser["P_z"].append(P[2, 2])
                ser["P_xy"].append(0.5 * (P[0, 0] + P[1, 1]))
                ser["strain"].append(state.lam - 1.0)
    state.x, state.v, state.chain = st.positions, st.velocities, st.chain
    return gathered, None


def _converged(model, proto, hist, state, changed, cycle) -> _Stop | None:
    """Bounce convergence (faithful s) or refinement below s_min (refine_s); updates state.s."""
    n_window = proto.n_window
    if proto.refine_s:
        if changed:
            state.s *= 0.5
        if state.s < proto.s_min:
            strain = 0.5 * (hist.strain[-1] + hist.strain[-2])
            stat = hist.window_stat(n_window, model.Y_MD)
            err = math.hypot(0.5 * abs(hist.strain[-1] - hist.strain[-2]), stat)
            return _Stop("converged", f"refined: s = {state.s:.2e} after {cycle + 1} cycles",
                         strain, err, np.mean(hist.P[-2:], axis=0))
    elif hist.first_change is not None and len(hist.signs) - hist.first_change >= n_window:
        ws = hist.signs[-n_window:]
        n_changes = sum(1 for a, b in zip(ws[:-1], ws[1:]) if a != b)
        if n_changes >= n_window // 2:
            xs = np.array(hist.strain[-n_window:])
            stat = hist.window_stat(n_window, model.Y_MD)
            err = math.hypot(0.5 * float(np.ptp(xs)), stat)
            return _Stop("converged", f"box bounces around the balance point: {n_changes} sign "
                         f"changes of P_z - P_xy in the last {n_window} cycles ({cycle + 1} "
                         f"cycles)", float(xs.mean()), err, np.mean(hist.P[-n_window:], axis=0))
    return None


def _box_step(model, proto, hist, state, sgn) -> _Stop | None:
    """Appendix B stage 4: L_z -> L_z + delta, delta = s L_z0 sign(dP) ("a tiny fraction s of
    L_z^0"; additive, so the bounce does not drift by s^2 per cycle), L_x = L_y follow at
    constant volume. Refuses a step beyond strain_limit or into contact (clamping)."""
    lam = state.lam
    new_lam = lam + state.s * sgn
    if abs(new_lam - 1.0) > proto.strain_limit:
        return _Stop("clamped", f"strain running away: |strain| would exceed "
                     f"{proto.strain_limit} (P_z - P_xy keeps sign {sgn:+.0f})", lam - 1.0,
                     np.nan, hist.P[-1])
    new_box = stretched_box(model.box0, new_lam)
    x_new = wrap(state.x * stretch(new_lam / lam), new_box)
    _, cinfo = core.repulsion_with_info(x_new, new_box, params=model.core)
    if cinfo.n_contacts > 0:
        return _Stop("clamped", f"the box step to strain {new_lam - 1:.4e} would bring "
                     f"{cinfo.n_contacts} pair(s) into contact (r_min = "
                     f"{cinfo.min_distance / model.sigma:.4f} sigma): P_z - P_xy keeps "
                     f"pulling towards contact", lam - 1.0, np.nan, hist.P[-1])
    state.x = x_new
    state.lam = new_lam
    return None


def _not_converged(model, proto, hist, state, why) -> _Stop:
    """No balance: the strain is NaN (the box where it stopped is details["strain_at_stop"]);
    the last window's mean strain and its spread go to details, its mean pressure to P_z,
    P_xy."""
    w = min(proto.n_window, len(hist.strain))
    if w == 0:
        return _Stop("not-converged", why, state.lam - 1.0, np.nan, None)
    xs = np.array(hist.strain[-w:])
    stat = hist.window_stat(proto.n_window, model.Y_MD)
    return _Stop("not-converged", why, state.lam - 1.0, np.nan, np.mean(hist.P[-w:], axis=0),
                 {"strain_window_mean": float(xs.mean()),
                  "strain_window_err": math.hypot(0.5 * float(np.ptp(xs)), stat)})


def _record(rec, proto, hist, state, tuner, stop: _Stop) -> StrainResult:
    """The StrainResult of a run that ended with ``stop``."""
    model = rec.model
    series = None
    if proto.record:
        series = {k: np.array(vv) for k, vv in state.series.items()}
        series["cycle_strain"] = np.array(hist.strain)
        series["cycle_dP"] = np.array(hist.dP)
        series["cycle_time"] = (np.arange(1, len(hist.strain) + 1)
                                * (proto.n_equil + proto.n_gather) * proto.dt)
    det = {"dt": proto.dt, "dt_safe": proto.dt_safe, "n_cycles": len(hist.strain),
           "s_final": state.s, "n_equil": proto.n_equil, "n_gather": proto.n_gather,
           "tau": proto.tau, "n_tunes": tuner.n_tunes, "cycle_strain": np.array(hist.strain),
           "cycle_dP": np.array(hist.dP), "cycle_dP_sem": np.array(hist.sem)} | stop.details
    # regression of Delta P on strain over the window: a sharper estimate of the root
    if len(hist.strain) >= 3:
        w = slice(-proto.n_window, None)
        xs, ys = np.array(hist.strain[w]), np.array(hist.dP[w])
        if np.ptp(xs) > 0:
            slope, icpt = np.polyfit(xs, ys, 1)
            if slope < 0:
                det["strain_regression"] = float(-icpt / slope)
    return rec.result(status=stop.status, message=stop.message, strain=stop.strain,
                      strain_err=stop.strain_err, P=stop.P, ev=state.ev, params=state.params,
                      box=model.box0 * stretch(state.lam), positions=state.x, series=series,
                      details=det)


def solve_md(model: Model, *, dt=DEFAULT_DT, temperature=300.0, t_equil=380e-9, t_gather=38e-9,
             s=DEFAULT_S, max_cycles=400, refine_s=False, s_min=1e-6, n_window=8, seed=0,
             record=False, tau=None, chain_length=3, strain_limit=0.9,
             max_force_evals=None, max_seconds=None, start=None) -> StrainResult:
    """The paper's Appendix B protocol (NVT MD with box updates), see the module docstring.

    Parameters
    ----------
    model : forcefield.Model.
    dt : time step [s] (default the paper's 380 ps) or "auto" (min(380 ps, safe step)).
    temperature : [K] (default 300); t_equil (Delta tau, default 380 ns) and t_gather (Delta t,
        default 38 ns) [s] as in Section 5.
    s : box increment as a fraction of L_z0 (default 1e-3, see DEFAULT_S): each cycle the strain
        moves by +-s; refine_s halves s at every sign change of Delta P and stops when it drops
        below s_min (default 1e-6). The time step is checked against the stiffest mode of the
        start; later stiffening on the way to clamping shows up as a blow-up (kinetic energy
        above 50 times thermal), classified as clamped when dipolar energy was released.
    max_cycles : cycles before giving up (status not-converged; default 400).
    n_window : cycles of the convergence test and of the final average (default 8).
    seed : Maxwell-Boltzmann velocities. record : keep the time series (paper Fig. 5).
    tau : thermostat time [s] (default 100 dt, jax-md's default). chain_length : default 3.
    strain_limit : |strain| beyond which the run is stopped as a runaway (status clamped).
    max_force_evals, max_seconds : the budget (``budget.Budget``; None: no limit): the run stops
        with status not-converged (strain NaN) before a force call beyond either.
    start : (positions (N,3) [m], box (3,) [m]) on the tetragonal path to start from instead of
        the model's stress-free start (e.g. a previous result, to switch the field off again).
    """
    rec = Recorder(model, "md", Budget(max_force_evals=max_force_evals, max_seconds=max_seconds))
    if not model.electrostatics and start is None:
        return zero_field_result(rec)
    lam_start, x_start = start_point(model, start)
    omega, parts = stiffest_frequency(model, model.positions0, model.box0)
    dt, dt_safe, refusal = _time_step(dt, omega, parts)
    if refusal is not None:
        return rec.result(strain=np.nan, strain_err=np.nan, status="unstable", message=refusal,
                          box=model.box0, positions=model.positions0,
                          details={"dt_safe": dt_safe})
    proto = _protocol(model, dt=dt, dt_safe=dt_safe, temperature=temperature, t_equil=t_equil,
                      t_gather=t_gather, s=s, max_cycles=max_cycles, refine_s=refine_s,
                      s_min=s_min, n_window=n_window, seed=seed, record=record, tau=tau,
                      chain_length=chain_length, strain_limit=strain_limit)
    tuner = EwaldTuner(model)
    state = _State(lam=lam_start, x=x_start, s=proto.s,
                   series={"time": [], "P_z": [], "P_xy": [], "strain": []} if record else None)
    hist = _History()
    try:
        for cycle in range(proto.max_cycles):
            gathered, stop = _run_cycle(model, proto, state, tuner, rec, cycle)
            if stop is not None:
                return _record(rec, proto, hist, state, tuner, stop)
            sgn, changed = hist.add(state.lam, gathered)
            stop = _converged(model, proto, hist, state, changed, cycle)
            if stop is not None:
                return _record(rec, proto, hist, state, tuner, stop)
            stop = _box_step(model, proto, hist, state, sgn)
            if stop is not None:
                return _record(rec, proto, hist, state, tuner, stop)
    except BudgetExceeded as exc:
        return _record(rec, proto, hist, state, tuner,
                       _not_converged(model, proto, hist, state, str(exc)))
    except BondOverstretched as exc:  # a step carried a chain past its contour length
        return _record(rec, proto, hist, state, tuner,
                       _Stop("unstable", f"{exc} (at t = {state.t_sim:.3e} s: lower dt)", np.nan,
                             np.nan, None))
    except Exception as exc:  # kernel errors become a status, never a crash of the campaign
        return _record(rec, proto, hist, state, tuner,
                       _Stop("failed", f"{type(exc).__name__}: {exc}", np.nan, np.nan, None))
    return _record(rec, proto, hist, state, tuner, _not_converged(
        model, proto, hist, state, f"no balance within {proto.max_cycles} cycles"))
