"""Strain solvers: the paper's MD protocol (Appendix B) and a temperature-zero quasistatic solver.

Both find the box L_z = lam L_z0, L_x = L_y = L_0 / sqrt(lam) (constant volume) at which the
pressure components balance, P_z = P_xy (eqn 46), and report the strain Sigma_z = lam - 1 in a
``StrainResult``. The pressure is (kinetic +) spring + dipolar + core virial over V (eqns 43-45).

- ``solve_md``: NVT velocity Verlet with a Nose-Hoover chain; equilibrate for t_equil, gather
  P_z, P_xy over t_gather, change L_z by s L_z0 sign(P_z - P_xy) at constant volume (positions
  follow affinely), repeat.
  Converged when the box stops drifting: at least ``n_window`` cycles since the cycle before the
  first sign change of Delta P = P_z - P_xy, and in the last n_window cycles the sign changed at
  least n_window/2 times (a monotonic approach changes it never, a box bouncing around the
  balance point every cycle or two). Strain = mean over those cycles;
  strain_err = half the range they span (the balance point lies inside the bounce) combined in
  quadrature with the statistical error of Delta P (block averages within each gather, then
  over the window) divided by the modulus Y_MD. ``refine_s=True`` halves s at each sign change
  and stops when s < s_min (resolves strains far below the faithful s).
- ``solve_quasistatic``: positions relaxed with FIRE at each box (skipped when the max force is
  already below tolerance, as on a perfect lattice), lam found by Brent's method on
  g(lam) = P_zz - P_xy of the relaxed state (-dE/dlam = V g / lam: the stationary point of the
  relaxed energy under the stretch), started from lam_1 = 1 + g(1)/Y_MD (the elastic part of g
  has slope -Y_MD at lam = 1).

Stability and status (never a silent NaN or overlap):
- the time step is checked against a bound on the stiffest mode, omega_max^2 = 2 max_i (sum of
  spring constants at i)/m + 2 (24 prefactor mu^2 / r_min^5)/m (head-to-tail curvature at the
  closest pair; factor 2: reduced mass) + 2 k_core(r_min)/m if a pair is inside the core skin
  (factor 2 in the spring part: Gershgorin bound of the network Hessian). Safe: omega_max dt <=
  0.5 (about 13 steps per shortest period). A larger dt is refused (status ``unstable``, the
  message gives the largest safe step) unless dt="auto" (then dt = min(380 ps, safe step)).
- dipolar clamping (Appendix A; pairs pulled into contact, irreversible): any pair inside the
  core's skin in MD, or in the relaxed quasistatic state, or no balance point before the lattice
  touches, gives status ``clamped`` with the strain at that point.
- non-finite energies or forces give status ``unstable`` (MD) or ``failed``; exceptions from the
  kernel give ``failed`` with the error text.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from kernel import core, integrators, lattice, springs
from kernel.constants import KB
from kernel.constants import SOLVER_STATUSES as STATUSES
from kernel.forcefield import EwaldTuner, Model, evaluate, force_function, pressure_tensor
from kernel.space import minimum_image, stretched_box, wrap

__all__ = ["StrainResult", "STATUSES", "solve_md", "solve_quasistatic", "solve_strain",
           "stiffest_frequency", "safe_time_step", "DEFAULT_DT", "DEFAULT_S", "SAFE_OMEGA_DT"]

DEFAULT_DT = 380e-12
"""The paper's time step h = 380 ps (Section 5)."""

DEFAULT_S = 1e-3
"""Box increment s of Appendix B stage 4 (the paper gives none). Fig. 4/5: 12 % strain reached
well within 100 us of 418 ns cycles (at most 240 cycles), so s >= 5e-4; 1e-3 reaches 10 % in 100
cycles and bounces by 0.1 % at the balance point, the resolution of the faithful protocol."""

SAFE_OMEGA_DT = 0.5
"""Largest omega_max dt accepted (velocity Verlet is stable below 2; 0.5 keeps the energy error
of the fastest mode around 3 %)."""


@dataclass(frozen=True, eq=False)
class StrainResult:
    """Outcome of a strain solve (SI).

    strain : Sigma_z = L_z / L_z0 - 1 [1]; strain_err [1] (md: bounce range and block-average
    statistics; quasistatic: bracket tolerance and the pressure residual over Y_MD).
    P_z, P_xy [Pa] at the result (md: window averages, kinetic part included).
    U_el [J] electrostatic energy per particle; chi [N/m]; Y_MD [Pa]; mu [C m] (RMS dipole).
    force_rms_error [N] (Ewald estimate; 0 without electrostatics); n_force_evals; wall_time [s].
    status : one of STATUSES; message : what happened, in words.
    box (3,) [m] and positions (N,3) [m] at the end; method ("md" or "quasistatic").
    series : dict of arrays or None (md with record=True: per step "time" [s], "P_z", "P_xy" [Pa],
    "strain"; per cycle "cycle_time", "cycle_strain", "cycle_dP"); details : extra diagnostics.
    """

    strain: float
    strain_err: float
    P_z: float
    P_xy: float
    U_el: float
    chi: float
    Y_MD: float
    mu: float
    force_rms_error: float
    n_force_evals: int
    wall_time: float
    status: str
    message: str
    box: np.ndarray
    positions: np.ndarray
    method: str
    series: dict | None = None
    details: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------------------------
# stability

def stiffest_frequency(model: Model, positions, box) -> tuple[float, dict]:
    """Upper bound omega_max [rad/s] of the fastest mode at this configuration, and its parts."""
    m = model.mass
    nb = springs.bonds_per_particle(model.bonds, model.n)
    w2 = {"springs": 2.0 * model.chi * float(nb.max()) / m, "dipoles": 0.0, "core": 0.0}
    r_min = lattice.min_distance(positions, box) if model.n > 1 else math.inf
    if model.electrostatics:
        mu2 = float(np.max(model.mu ** 2))
        w2["dipoles"] = 2.0 * 24.0 * model.prefactor * mu2 / r_min ** 5 / m
    if r_min < model.core.r_cut:
        w2["core"] = 2.0 * float(core.contact_stiffness(r_min, params=model.core)) / m
    omega = math.sqrt(sum(w2.values()))
    return omega, {k: math.sqrt(v) for k, v in w2.items()} | {"r_min": r_min}


def safe_time_step(model: Model, positions=None, box=None) -> float:
    """Largest accepted time step [s]: SAFE_OMEGA_DT / omega_max (``stiffest_frequency``)."""
    positions = model.positions0 if positions is None else positions
    box = model.box0 if box is None else box
    return SAFE_OMEGA_DT / stiffest_frequency(model, positions, box)[0]


# ----------------------------------------------------------------------------------------------
# helpers

def _result(model, *, strain, strain_err, P, ev, n_evals, t0, status, message, box, positions,
            method, series=None, details=None, params=None):
    P = np.full((3, 3), np.nan) if P is None else P
    u_el = ev.U_el / model.n if ev is not None else 0.0
    fre = 0.0
    if model.electrostatics:
        fre = float(getattr(params, "est_force_error", np.nan)) if params is not None else np.nan
    return StrainResult(strain=float(strain), strain_err=float(strain_err), P_z=float(P[2, 2]),
                        P_xy=float(0.5 * (P[0, 0] + P[1, 1])), U_el=float(u_el),
                        chi=model.chi, Y_MD=model.Y_MD, mu=model.mu_rms, force_rms_error=fre,
                        n_force_evals=int(n_evals), wall_time=time.perf_counter() - t0,
                        status=status, message=message, box=np.array(box, float),
                        positions=np.array(positions, float), method=method, series=series,
                        details=details or {})


def _dP(P):
    return float(P[2, 2] - 0.5 * (P[0, 0] + P[1, 1]))


def _zero_field(model, t0, method):
    """E = 0: the stress-free start is the balance point; one spring+core call confirms it."""
    ev = evaluate(model, model.positions0, model.box0, None)
    P = pressure_tensor(ev, model.box0)
    resid = abs(_dP(P))
    return _result(model, strain=0.0, strain_err=resid / model.Y_MD, P=P, ev=ev, n_evals=1,
                   t0=t0, status="converged",
                   message=f"E = 0: no electrostatics; the stress-free start balances "
                           f"(|P_z - P_xy| = {resid:.2e} Pa)", box=model.box0,
                   positions=model.positions0, method=method)


def _block_sem(x, n_blocks=5):
    """Standard error of the mean of a correlated series from n_blocks block means."""
    x = np.asarray(x, float)
    nb = min(n_blocks, len(x))
    if nb < 2:
        return float("nan")
    b = np.array([c.mean() for c in np.array_split(x, nb)])
    return float(b.std(ddof=1) / math.sqrt(nb))


# ----------------------------------------------------------------------------------------------
# MD protocol (Appendix B)

def solve_md(model: Model, *, dt=DEFAULT_DT, temperature=300.0, t_equil=380e-9, t_gather=38e-9,
             s=DEFAULT_S, max_cycles=400, refine_s=False, s_min=1e-6, n_window=8, seed=0,
             record=False, tau=None, chain_length=3, strain_limit=0.9,
             max_force_evals=None, start=None) -> StrainResult:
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
    max_force_evals : stop (not-converged) after this many force calls (None: no limit).
    start : (positions (N,3) [m], box (3,) [m]) on the tetragonal path to start from instead of
        the model's stress-free start (e.g. a previous result, to switch the field off again).
    """
    t0 = time.perf_counter()
    if not model.electrostatics and start is None:
        return _zero_field(model, t0, "md")
    lam_start, x_start = _start(model, start)
    omega, parts = stiffest_frequency(model, model.positions0, model.box0)
    dt_safe = SAFE_OMEGA_DT / omega
    if isinstance(dt, str):
        if dt != "auto":
            raise ValueError(f"dt must be a time step [s] or 'auto', got {dt!r}")
        dt = min(DEFAULT_DT, dt_safe)
    elif not (dt > 0):
        raise ValueError(f"dt must be positive [s], got {dt!r}")
    elif dt > dt_safe:
        return _result(model, strain=np.nan, strain_err=np.nan, P=None, ev=None, n_evals=0, t0=t0,
                       status="unstable",
                       message=f"refused: dt = {dt:.3e} s exceeds the largest safe step "
                               f"{dt_safe:.3e} s (omega_max = {omega:.3e} rad/s: springs "
                               f"{parts['springs']:.2e}, dipoles {parts['dipoles']:.2e}, core "
                               f"{parts['core']:.2e}); pass dt <= {dt_safe:.3e} or dt='auto'",
                       box=model.box0, positions=model.positions0, method="md",
                       details={"dt_safe": dt_safe})
    if not temperature > 0:
        raise ValueError(f"temperature must be > 0 K for md (use quasistatic at T = 0), "
                         f"got {temperature!r}")
    n_equil = max(1, int(round(t_equil / dt)))
    n_gather = max(1, int(round(t_gather / dt)))
    kT = KB * temperature
    tau = 100.0 * dt if tau is None else tau
    tuner = EwaldTuner(model)
    counter = [0]
    box0 = model.box0
    # a run whose kinetic energy exceeds 50 times its thermal value is blowing up
    ke_alarm = 50.0 * 1.5 * model.n * kT
    lam = lam_start
    x = x_start
    v = None
    chain = None
    s_cur = float(s)
    cyc_strain, cyc_dP, cyc_sem, cyc_P, signs = [], [], [], [], []
    first_change = None
    ser = {"time": [], "P_z": [], "P_xy": [], "strain": []} if record else None
    t_sim = 0.0
    ev = None
    params = None
    status, message = "not-converged", f"no balance within {max_cycles} cycles"
    strain_est, err_est = np.nan, np.nan

    def finish(status, message, strain, err, P):
        series = None
        if record:
            series = {k: np.array(vv) for k, vv in ser.items()}
            series["cycle_strain"] = np.array(cyc_strain)
            series["cycle_dP"] = np.array(cyc_dP)
            series["cycle_time"] = (np.arange(1, len(cyc_strain) + 1)
                                    * (n_equil + n_gather) * dt)
        det = {"dt": dt, "dt_safe": dt_safe, "n_cycles": len(cyc_strain), "s_final": s_cur,
               "n_equil": n_equil, "n_gather": n_gather, "tau": tau, "n_tunes": tuner.n_tunes,
               "cycle_strain": np.array(cyc_strain), "cycle_dP": np.array(cyc_dP),
               "cycle_dP_sem": np.array(cyc_sem)}
        # regression of Delta P on strain over the window: a sharper estimate of the root
        if len(cyc_strain) >= 3:
            w = slice(-n_window, None)
            xs, ys = np.array(cyc_strain[w]), np.array(cyc_dP[w])
            if np.ptp(xs) > 0:
                slope, icpt = np.polyfit(xs, ys, 1)
                if slope < 0:
                    det["strain_regression"] = float(-icpt / slope)
        return _result(model, strain=strain, strain_err=err, P=P, ev=ev, n_evals=counter[0],
                       t0=t0, status=status, message=message, box=box0 * _stretch(lam),
                       positions=x, method="md", series=series, details=det, params=params)

    try:
        for cycle in range(max_cycles):
            box = stretched_box(box0, lam)
            params = tuner.params(box)
            ffn = force_function(model, box, params, counter)
            init, step = integrators.nvt_nose_hoover(
                ffn, dt=dt, kT=kT, masses=model.mass, tau=tau, chain_length=chain_length,
                shift_fn=lambda p, b=box: wrap(p, b))
            st = init(x, velocities=v, seed=seed, chain=chain)
            u_el_cycle = st.aux.U_el
            gathered = []
            for k in range(n_equil + n_gather):
                st = step(st)
                t_sim += dt
                ev = st.aux
                if ev.core_info.n_contacts > 0:
                    x = st.positions
                    return finish("clamped", f"dipolar clamping: {ev.core_info.n_contacts} pair(s) "
                                  f"reached the core (r_min = {ev.core_info.min_distance:.4e} m = "
                                  f"{ev.core_info.min_distance / model.sigma:.4f} sigma) at t = "
                                  f"{t_sim:.3e} s, strain {lam - 1:.4e}", lam - 1.0, np.nan,
                                  pressure_tensor(ev, box))
                ke = st.kinetic
                if not (math.isfinite(st.energy) and math.isfinite(ke)) or ke > ke_alarm:
                    # a blow-up: pairs collapsing faster than dt resolves (the dipolar curvature
                    # grows as r^-5 on the way to contact), or a genuinely unstable step
                    x = st.positions
                    ok = np.all(np.isfinite(x))
                    r_min = lattice.min_distance(wrap(x, box), box) if ok else float("nan")
                    what = (f"kinetic energy {ke / (1.5 * model.n * kT):.3g} times 3N kT/2"
                            if math.isfinite(ke) else "non-finite energy or velocities")
                    released = u_el_cycle - ev.U_el     # dipolar energy given up [J]
                    if ok and (r_min < 2.0 * model.sigma or (math.isfinite(ke)
                                                             and released > 0.5 * ke)):
                        return finish("clamped", f"dipolar clamping: the structure collapses "
                                      f"(dipolar energy released {released:.3e} J, r_min = "
                                      f"{r_min / model.sigma:.3f} sigma, {what}) at t = "
                                      f"{t_sim:.3e} s, strain {lam - 1:.4e}", lam - 1.0, np.nan,
                                      None)
                    return finish("unstable", f"{what} at t = {t_sim:.3e} s (cycle {cycle}); "
                                  f"r_min = {r_min / model.sigma:.3f} sigma", np.nan, np.nan, None)
                if k >= n_equil or record:
                    P = pressure_tensor(ev, box, integrators.kinetic_virial(st.velocities,
                                                                          model.mass))
                    if k >= n_equil:
                        gathered.append(P)
                    if record:
                        ser["time"].append(t_sim)
                        ser["P_z"].append(P[2, 2])
                        ser["P_xy"].append(0.5 * (P[0, 0] + P[1, 1]))
                        ser["strain"].append(lam - 1.0)
            x, v, chain = st.positions, st.velocities, st.chain
            G = np.array(gathered)
            dps = G[:, 2, 2] - 0.5 * (G[:, 0, 0] + G[:, 1, 1])
            cyc_strain.append(lam - 1.0)
            cyc_dP.append(float(dps.mean()))
            cyc_sem.append(_block_sem(dps))
            cyc_P.append(G.mean(axis=0))
            sgn = 1.0 if cyc_dP[-1] > 0 else -1.0
            changed = bool(signs) and sgn != signs[-1]
            if changed and first_change is None:
                first_change = len(signs) - 1   # the bounce starts at the cycle before the flip
            signs.append(sgn)
            # convergence
            if refine_s:
                if changed:
                    s_cur *= 0.5
                if s_cur < s_min:
                    strain_est = 0.5 * (cyc_strain[-1] + cyc_strain[-2])
                    stat = _window_stat(cyc_sem, n_window, model.Y_MD)
                    err_est = math.hypot(0.5 * abs(cyc_strain[-1] - cyc_strain[-2]), stat)
                    return finish("converged", f"refined: s = {s_cur:.2e} after {cycle + 1} "
                                  f"cycles", strain_est, err_est, np.mean(cyc_P[-2:], axis=0))
            elif first_change is not None and len(signs) - first_change >= n_window:
                ws = signs[-n_window:]
                n_changes = sum(1 for a, b in zip(ws[:-1], ws[1:]) if a != b)
                if n_changes >= n_window // 2:
                    xs = np.array(cyc_strain[-n_window:])
                    strain_est = float(xs.mean())
                    stat = _window_stat(cyc_sem, n_window, model.Y_MD)
                    err_est = math.hypot(0.5 * float(np.ptp(xs)), stat)
                    return finish("converged", f"box bounces around the balance point: "
                                  f"{n_changes} sign changes of P_z - P_xy in the last "
                                  f"{n_window} cycles ({cycle + 1} cycles)", strain_est, err_est,
                                  np.mean(cyc_P[-n_window:], axis=0))
            if max_force_evals is not None and counter[0] >= max_force_evals:
                break
            # Appendix B stage 4: L_z -> L_z + delta, delta = s L_z0 sign(dP) ("a tiny fraction s
            # of L_z^0"; additive, so the bounce does not drift by s^2 per cycle), L_x = L_y
            # follow at constant volume
            new_lam = lam + s_cur * sgn
            if abs(new_lam - 1.0) > strain_limit:
                return finish("clamped", f"strain running away: |strain| would exceed "
                              f"{strain_limit} (P_z - P_xy keeps sign {sgn:+.0f})",
                              lam - 1.0, np.nan, cyc_P[-1])
            new_box = stretched_box(box0, new_lam)
            x_new = wrap(x * _stretch(new_lam / lam), new_box)
            _, cinfo = core.repulsion_with_info(x_new, new_box, params=model.core)
            if cinfo.n_contacts > 0:
                return finish("clamped", f"the box step to strain {new_lam - 1:.4e} would bring "
                              f"{cinfo.n_contacts} pair(s) into contact (r_min = "
                              f"{cinfo.min_distance / model.sigma:.4f} sigma): P_z - P_xy keeps "
                              f"pulling towards contact", lam - 1.0, np.nan, cyc_P[-1])
            x = x_new
            lam = new_lam
    except Exception as exc:  # kernel errors become a status, never a crash of the campaign
        return finish("failed", f"{type(exc).__name__}: {exc}", np.nan, np.nan, None)
    w = min(n_window, len(cyc_strain))
    xs = np.array(cyc_strain[-w:])
    stat = _window_stat(cyc_sem, n_window, model.Y_MD)
    why = (f"stopped after {counter[0]} force evaluations (max_force_evals)"
           if max_force_evals is not None and counter[0] >= max_force_evals else message)
    return finish("not-converged", why, float(xs.mean()),
                  math.hypot(0.5 * float(np.ptp(xs)), stat), np.mean(cyc_P[-w:], axis=0))


def _stretch(lam):
    return np.array([lam ** -0.5, lam ** -0.5, lam])


def _window_stat(cyc_sem, n_window, Y):
    sem = np.array(cyc_sem[-n_window:], float)
    sem = sem[np.isfinite(sem)]
    if sem.size == 0:
        return 0.0
    return float(math.sqrt(np.sum(sem ** 2)) / sem.size / Y)


# ----------------------------------------------------------------------------------------------
# quasistatic

def _contact_stop(state):
    ci = state.aux.core_info
    if ci.n_contacts > 0:
        return f"{ci.n_contacts} pair(s) reached the core"
    return None


class _RelaxClamped(Exception):
    """Relaxation at a box pulled pairs into the core: dipolar clamping."""


class _Contact(Exception):
    """The affinely stretched configuration overlaps: a box beyond contact."""


def solve_quasistatic(model: Model, *, strain_tol=1e-6, f_tol=None, max_fire_steps=20000,
                      max_evals=2000, max_expansions=40, record=False,
                      start=None, stability_check="auto") -> StrainResult:
    """Temperature-zero balance point of P_z and P_xy (see module docstring).

    Parameters
    ----------
    model : forcefield.Model.
    strain_tol : absolute tolerance of the strain [1] (Brent's xtol on lam; default 1e-6);
        tightened to 1e-3 of the linear first guess when the strain is smaller than that.
    f_tol : FIRE force tolerance [N]; default strain_tol * chi * median rest length (the
        remaining displacement error is then about strain_tol / n_b of a bond).
    max_fire_steps : per relaxation. max_evals : force calls before giving up (not-converged).
    max_expansions : bracket expansions before giving up.
    record : keep the (lam, P_z - P_xy) pairs of every box visited in ``series``.
    start : (positions, box) on the tetragonal path to start from (see ``solve_md``).
    stability_check : True, False or "auto" (default: when no relaxation was needed, i.e. a
        perfect lattice, which is balanced by symmetry even where it is a saddle). Lowest
        curvature of the energy at the balance point from about 20-60 force calls (Lanczos on
        finite-difference Hessian-vector products, translations projected out); if negative,
        the lattice is displaced along that mode and relaxed with FIRE: pairs reaching the core
        give status ``clamped`` (dipolar clamping, Appendix A), another structure gives
        ``unstable``. Either way the message says what was found.
    """
    t0 = time.perf_counter()
    if not model.electrostatics and start is None:
        return _zero_field(model, t0, "quasistatic")
    lam_start, x_start = _start(model, start)
    if not strain_tol > 0:
        raise ValueError(f"strain_tol must be > 0, got {strain_tol!r}")
    f_tol = strain_tol * model.chi * float(np.median(model.rest)) if f_tol is None else f_tol
    tuner = EwaldTuner(model)
    counter = [0]
    box0 = model.box0
    relaxed = {}          # lam -> (positions, evaluation)
    visited = []
    n_fire = [0]
    last = {}
    omega = stiffest_frequency(model, model.positions0, box0)[0]

    def relaxed_state(lam):
        if lam in relaxed:
            return relaxed[lam]
        box = stretched_box(box0, lam)
        if relaxed:
            near = min(relaxed, key=lambda q: abs(q - lam))
            x0 = relaxed[near][0] * _stretch(lam / near)
        else:
            x0 = x_start * _stretch(lam / lam_start)
        x0 = wrap(x0, box)
        params = tuner.params(box)
        ffn = force_function(model, box, params, counter)
        e, f, ev = ffn(x0)
        fmax = float(np.sqrt(np.max(np.sum(f * f, axis=1))))
        if ev.core_info.n_overlaps > 0:
            raise _Contact(lam)     # the affine map of the nearest relaxed state overlaps
        if not (math.isfinite(e) and math.isfinite(fmax)):
            raise FloatingPointError(f"non-finite energy or force at lam = {lam!r}")
        x = x0
        if fmax >= f_tol:   # a perfect lattice is balanced by symmetry: no relaxation needed
            res = integrators.fire_minimize(ffn, x0, dt0=0.1 / omega, f_tol=f_tol,
                                            max_steps=max_fire_steps, masses=model.mass,
                                            shift_fn=lambda p: wrap(p, box), stop_fn=_contact_stop)
            counter[0] -= 1  # fire_minimize re-evaluates x0 (counted twice otherwise)
            n_fire[0] += res.n_steps
            if res.aux.core_info.n_contacts > 0:
                relaxed[lam] = (res.positions, res.aux, _dP(pressure_tensor(res.aux, box)), params)
                visited.append((lam, relaxed[lam][2], res.aux.core_info.n_contacts))
                raise _RelaxClamped(lam, res.aux.core_info)
            if not res.converged and not math.isfinite(res.max_force):
                raise FloatingPointError(f"relaxation at lam = {lam!r}: {res.message}")
            x, ev = res.positions, res.aux
            last["fire"] = res
        dp = _dP(pressure_tensor(ev, box))
        relaxed[lam] = (x, ev, dp, params)
        visited.append((lam, dp, ev.core_info.n_contacts))
        if counter[0] > max_evals:
            raise RuntimeError(f"more than {max_evals} force evaluations")
        return relaxed[lam]

    def g(lam):
        return relaxed_state(lam)[2]

    def finish(status, message, lam, err):
        x, ev, dp, params = relaxed_state(lam)
        box = stretched_box(box0, lam)
        det = {"lam": lam, "residual_dP": dp, "f_tol": f_tol, "n_fire_steps": n_fire[0],
               "n_boxes": len(visited), "n_tunes": tuner.n_tunes}
        series = None
        if record:
            arr = np.array([(a, b) for a, b, _ in visited])
            series = {"lam": arr[:, 0], "strain": arr[:, 0] - 1.0, "dP": arr[:, 1]}
        if ev.core_info.n_contacts > 0 and status == "converged":
            status = "clamped"
            message = (f"balance found with {ev.core_info.n_contacts} pair(s) held by the core "
                       f"(r_min = {ev.core_info.min_distance / model.sigma:.4f} sigma): dipolar "
                       f"clamping")
        return _result(model, strain=lam - 1.0, strain_err=err, P=pressure_tensor(ev, box), ev=ev,
                       n_evals=counter[0], t0=t0, status=status, message=message, box=box,
                       positions=x, method="quasistatic", series=series, details=det,
                       params=params)

    try:
        g0 = g(lam_start)
        if g0 == 0.0:
            return finish("converged", "P_z = P_xy at the start", lam_start, 0.0)
        # first guess from the elastic slope -Y_MD (exact in the linear regime)
        step = g0 / model.Y_MD
        lo_lam, hi_lam = _contact_limits(model)
        step = float(np.clip(step, 0.5 * (lo_lam - lam_start), 0.5 * (hi_lam - lam_start)))
        # strains below the absolute tolerance are still resolved to 0.1 % of themselves
        # (Y = 3 GPa gives strains of 1e-9): the working tolerance is relative there
        strain_tol = min(strain_tol, max(1e-3 * abs(step), 1e-14))
        if abs(step) < strain_tol:
            step = math.copysign(strain_tol, step)
        a, ga = lam_start, g0
        limits = {"lo": lo_lam, "hi": hi_lam}

        def probe(frm, cand):
            """g at cand; a box whose affine start overlaps moves the contact limit there and
            the probe halves back towards frm. Returns (cand, g) or None at the limit."""
            while True:
                try:
                    return cand, g(cand)
                except _Contact:
                    limits["hi" if cand > frm else "lo"] = cand
                    cand = 0.5 * (frm + cand)
                    if abs(cand - frm) < max(strain_tol, 1e-3 * abs(cand - lam_start)):
                        return None

        def touching(b, lim):
            return finish("clamped", f"no balance of P_z and P_xy before the structure "
                          f"touches (lam -> {lim:.4f}): the dipolar attraction wins over the "
                          f"springs (E beyond the clamping field)", b, np.nan)

        pr = probe(a, lam_start + step)
        if pr is None:
            return touching(a, lam_start + step)
        b, gb = pr
        n_exp = 0
        while np.sign(gb) == np.sign(ga):
            # secant extrapolation, at least doubling the step, never past contact
            n_exp += 1
            if n_exp > max_expansions:
                return finish("not-converged", f"no sign change of P_z - P_xy found after "
                              f"{max_expansions} bracket expansions", b, abs(b - a))
            d = b - a
            est = b - gb * d / (gb - ga) if gb != ga else math.inf
            if math.isfinite(est) and (est - b) * d > 0:
                nxt = b + math.copysign(max(2.0 * abs(est - b), strain_tol), d)
            else:            # secant points back (non-linear, or softening): double the step
                nxt = b + 2.0 * d
            lim = limits["hi"] if d > 0 else limits["lo"]
            if (nxt - lim) * np.sign(d) >= 0:
                nxt = 0.5 * (b + lim)
                # within 0.1 % of the touching box (or the tolerance): no balance before contact
                if abs(lim - b) < max(strain_tol, 1e-3 * abs(lim - lam_start)):
                    return touching(b, lim)
            pr = probe(b, nxt)
            if pr is None:
                return touching(b, limits["hi"] if d > 0 else limits["lo"])
            a, ga = b, gb
            b, gb = pr
        lo, hi = (a, b) if a < b else (b, a)
        root = brentq(g, lo, hi, xtol=strain_tol, rtol=4 * np.finfo(float).eps, maxiter=200)
        # report the visited box closest to the root (its relaxed state is the one returned)
        x, ev, dp, _ = relaxed_state(root)
        err = math.hypot(strain_tol, abs(dp) / model.Y_MD)
        msg = (f"Brent root of P_z - P_xy in [{lo - 1:.6e}, {hi - 1:.6e}] to {strain_tol:g}; "
               f"residual {dp:.3e} Pa; {n_fire[0]} FIRE steps")
        if "fire" in last and not last["fire"].converged:
            return finish("not-converged", msg + f"; relaxation: {last['fire'].message}", root, err)
        if stability_check is True or (stability_check == "auto" and n_fire[0] == 0
                                        and model.electrostatics):
            box = stretched_box(box0, root)
            params = tuner.params(box)
            ffn = force_function(model, box, params, counter)
            kmin, vec = _lowest_curvature(ffn, x, ev.forces, model)
            msg += f"; lowest curvature {kmin:.3e} N/m"
            if kmin < -1e-6 * model.chi:
                amp = 0.05 * model.sigma * math.sqrt(model.n)     # 0.05 sigma per particle (RMS)
                res = integrators.fire_minimize(
                    ffn, wrap(x + amp * vec.reshape(-1, 3), box), dt0=0.1 / omega, f_tol=f_tol,
                    max_steps=max_fire_steps, masses=model.mass, shift_fn=lambda p: wrap(p, box),
                    stop_fn=_contact_stop)
                n_fire[0] += res.n_steps
                ci = res.aux.core_info
                dmax = float(np.max(np.abs(minimum_image(res.positions - x, box))))
                relaxed[root] = (res.positions, res.aux,
                                 _dP(pressure_tensor(res.aux, box)), params)
                if ci.n_contacts > 0:
                    return finish("clamped", msg + f": the lattice is a saddle; displaced along "
                                  f"the soft mode it collapses into contact ({ci.n_contacts} "
                                  f"pair(s), r_min = {ci.min_distance / model.sigma:.4f} sigma): "
                                  f"dipolar clamping", root, np.nan)
                return finish("unstable", msg + f": the lattice is a saddle; displaced along the "
                              f"soft mode it relaxes to another structure (max displacement "
                              f"{dmax / model.sigma:.3f} sigma) at this box; strain not "
                              f"re-balanced", root, np.nan)
        return finish("converged", msg, root, err)
    except _RelaxClamped as exc:
        lam, ci = exc.args
        return finish("clamped", f"dipolar clamping: relaxing at strain {lam - 1:.4e} pulled "
                      f"{ci.n_contacts} pair(s) into the core (r_min = "
                      f"{ci.min_distance / model.sigma:.4f} sigma); the strain is that of the box "
                      f"where it happened", lam, np.nan)
    except Exception as exc:
        if not relaxed:
            return _result(model, strain=np.nan, strain_err=np.nan, P=None, ev=None,
                           n_evals=counter[0], t0=t0, status="failed",
                           message=f"{type(exc).__name__}: {exc}", box=box0,
                           positions=model.positions0, method="quasistatic")
        lam = visited[-1][0]
        return finish("failed", f"{type(exc).__name__}: {exc}", lam, np.nan)


def _lowest_curvature(ffn, x, f0, model, tol=1e-3):
    """Lowest eigenvalue [N/m] (and unit eigenvector, (3N,)) of the energy Hessian at x,
    translations projected out; Lanczos (scipy eigsh) on forward-difference products
    H v = -(F(x + h v) - F(x)) / h with h = 1e-4 sigma."""
    from scipy.sparse.linalg import LinearOperator, eigsh
    n3 = x.size
    h = 1e-4 * model.sigma

    def proj(v):
        v = v.reshape(-1, 3)
        return (v - v.mean(axis=0)).reshape(-1)

    def mv(v):
        v = proj(np.asarray(v, float).reshape(-1))
        nv = float(np.linalg.norm(v))
        if nv == 0.0:
            return np.zeros(n3)
        _, f1, _ = ffn(x + (h / nv) * v.reshape(-1, 3))
        return proj(-(f1 - f0).reshape(-1) * (nv / h))

    op = LinearOperator((n3, n3), matvec=mv, dtype=float)
    v0 = proj(np.random.default_rng(0).normal(size=n3))
    vals, vecs = eigsh(op, k=1, which="SA", tol=tol, v0=v0, maxiter=max(300, n3), ncv=min(n3, 20))
    v = vecs[:, 0]
    return float(vals[0]), v / np.linalg.norm(v)


def _start(model, start):
    """(lam, positions) of a start given as (positions, box) on the constant-volume path."""
    if start is None:
        return 1.0, model.positions0.copy()
    positions, box = (start.positions, start.box) if isinstance(start, StrainResult) else start
    box = np.asarray(box, float)
    lam = float(box[2] / model.box0[2])
    if not np.allclose(box, stretched_box(model.box0, lam), rtol=1e-9):
        raise ValueError(f"start box {box} is not on the constant-volume tetragonal path of the "
                         f"model's box {model.box0} (L_x = L_y = L_0 / sqrt(lam), L_z = lam L_z0)")
    positions = np.asarray(positions, float)
    if positions.shape != model.positions0.shape:
        raise ValueError(f"start positions must have shape {model.positions0.shape}, got "
                         f"{positions.shape}")
    return lam, wrap(positions, box)


def _contact_limits(model):
    """lam range in which the affinely stretched start keeps every pair outside the core skin."""
    def ok(lam):
        b = stretched_box(model.box0, lam)
        return lattice.min_distance(wrap(model.positions0 * _stretch(lam), b), b) > model.core.r_cut
    lims = []
    for far in (1e-3, 1e3):
        near = 1.0
        if ok(far):
            lims.append(far)
            continue
        for _ in range(24):   # bisection in log(lam): 2^-24 relative in log is plenty
            mid = math.sqrt(near * far)
            if ok(mid):
                near = mid
            else:
                far = mid
        lims.append(near)
    return lims[0], lims[1]


def solve_strain(model: Model, *, method="quasistatic", **options) -> StrainResult:
    """Strain of ``model`` with ``method`` "quasistatic" (default: the fast path, T = 0) or "md"
    (the paper's protocol); options go to ``solve_quasistatic`` / ``solve_md``."""
    if method == "quasistatic":
        return solve_quasistatic(model, **options)
    if method == "md":
        return solve_md(model, **options)
    raise ValueError(f"unknown method {method!r}: allowed are 'quasistatic', 'md'")
