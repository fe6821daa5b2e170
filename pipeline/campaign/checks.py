"""Checks of a whole campaign before it is expanded: its size (:mod:`pipeline.campaign.limits`: tasks,
particles and memory per task) and the contradictions no task could run (eta above what the
structure holds, overlapping neighbours, too few cells for the spring network, md cycles of
too many steps). Each refusal is a CampaignError naming the file, the key and the reason."""
from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING

import numpy as np

from kernel.constants import CLOSE_PACKING, GAMMA, RANDOM_ETA_MAX
from kernel.sizes import cells_per_edge, particles

from pipeline.campaign.limits import Limits, task_memory
from pipeline.campaign.validators import _describe, _fail, _Invalid
from pipeline.scenes import SCENES

if TYPE_CHECKING:
    from pipeline.campaign.document import Campaign

# Largest volume fraction each structure can hold (the kernel's close packing and random limit).
ETA_MAX = {**CLOSE_PACKING, "random": RANDOM_ETA_MAX}
ETA_MAX_TEXT = {"sc": "pi/6 = 0.5236", "bcc": "sqrt(3) pi/8 = 0.6802",
                "fcc": "pi/(3 sqrt 2) = 0.7405", "random": "0.3 (random insertion)"}

MIN_CELLS_SPRINGS = 3   # kernel.springs: every bond needs a unique minimum image
MIN_N_RANDOM_SPRINGS = 32  # 14 nearest neighbours each, with room to spare

_TASKS_WHY = ("each task is expanded and hashed before anything runs and stored as a 10-30 kB "
              "record; at a second per task that is more than a day on 2 cores")


def too_many(n: int, limits: Limits, what: str) -> _Invalid:
    return _Invalid(f"{what} {n:,} values, more than the {limits.tasks:,} tasks a campaign may "
                    f"have ({_TASKS_WHY}); {limits.how_to_raise('tasks')}")



def check_task_count(source: str, axes: dict, limits: Limits) -> None:
    """Refuse a grid whose product of axis lengths exceeds the task limit (before the next
    axis is even built)."""
    lengths = [len(v) for v in axes.values()]
    total = math.prod(lengths)
    if total > limits.tasks:
        shape = " x ".join(f"{n:,} ({d})" for d, n in zip(axes, lengths))
        _fail(source, "grid", f"{shape} = {total:,} tasks, more than the {limits.tasks:,} a "
                              f"campaign may have ({_TASKS_WHY}); split the campaign, or "
                              + limits.how_to_raise("tasks"))


def _combinations(c: Campaign, names):
    """(values, location of each) over the grid combinations of the parameters ``names``."""
    values = [c.axes.get(p, [c.fixed.get(p)]) for p in names]
    for idx in itertools.product(*[range(len(v)) for v in values]):
        point = {name: values[k][i] for k, (name, i) in enumerate(zip(names, idx))}
        loc = {name: (f"{c.where[name]}[{i}]" if name in c.axes else c.where[name])
               for name, i in zip(names, idx)}
        yield point, loc


def _count(n: int) -> str:
    """An integer for a message: with thousands separators, or its order of magnitude when it
    has more than 40 digits (a message never repeats a whole input)."""
    digits = len(str(n))
    return f"{n:,}" if digits <= 40 else f"about 10^{digits - 1}"


def _check_particles(c: Campaign, limits: Limits) -> None:
    """Refuse tasks with more particles than the limit, or an estimated memory above it."""
    if not SCENES[c.scene].particles:  # closed forms: no particles
        return
    for point, loc in _combinations(c, ("lattice", "N", "n_cells")):
        n = particles(point["lattice"], point["N"], point["n_cells"])
        where = loc["n_cells"] if point["n_cells"] is not None else loc["N"]
        if n > limits.particles:
            _fail(c.source, where, f"{_count(n)} particles in one task ({point['lattice']}), more than "
                                   f"the limit of {limits.particles:,} (a task that size cannot "
                                   "relax within its time budget on a few cores); "
                                   + limits.how_to_raise("particles"))
        need = task_memory(c.scene, n) / 1e9
        if need > limits.memory_gb:
            _fail(c.source, where, f"{n:,} particles in one {c.scene} task need about "
                                   f"{need:.3g} GB (estimated from measured runs, "
                                   f"docs/campaigns.md), more than the limit of "
                                   f"{limits.memory_gb:g} GB per task; "
                                   + limits.how_to_raise("memory_gb"))


MAX_STEPS_PER_CYCLE = 1_000_000
"""Most md time steps one protocol cycle may take (t_equil + t_gather)/dt: about 1000 times the
paper's 1100 (380 ns + 38 ns at 380 ps); more is hours per cycle even for N = 108."""


def _check_md_steps(c: Campaign) -> None:
    if not SCENES[c.scene].springs:
        return
    for p, loc in _combinations(c, ("method", "dt", "t_equil", "t_gather")):
        if p["method"] != "md" or p["dt"] == "auto":
            continue
        steps = (p["t_equil"] + p["t_gather"]) / p["dt"]
        if steps > MAX_STEPS_PER_CYCLE:
            _fail(c.source, loc["dt"], f"dt = {p['dt']:g} s makes one md cycle "
                                       f"(t_equil + t_gather = {p['t_equil'] + p['t_gather']:g} s) "
                                       f"{steps:.3g} steps, more than {MAX_STEPS_PER_CYCLE:,} "
                                       "(hours per cycle); use a larger dt, dt: auto, or "
                                       "shorter t_equil/t_gather")


def nearest_neighbour_distance(kind: str, *, eta: float, sigma: float, ell: float) -> float:
    """Nearest-neighbour distance [m] of an SC/BCC/FCC lattice at volume fraction eta,
    distorted to c/a = ell at constant volume (a^2 c = r_p^3, r_p = (gamma V_p/eta)^(1/3)).

    Geometry only (docs/physics.md), used to refuse impossible requests before running.
    """
    v_p = math.pi * sigma**3 / 6
    r_p = (GAMMA[kind] * v_p / eta) ** (1 / 3)
    a = r_p * ell ** (-1 / 3)
    c = r_p * ell ** (2 / 3)
    basis = {"sc": [(0, 0, 0)], "bcc": [(0, 0, 0), (0.5, 0.5, 0.5)],
             "fcc": [(0, 0, 0), (0.5, 0.5, 0), (0.5, 0, 0.5), (0, 0.5, 0.5)]}[kind]
    best = math.inf
    for bx, by, bz in basis:
        for i in (-1, 0, 1):
            for j in (-1, 0, 1):
                for k in (-1, 0, 1):
                    if (bx, by, bz) == (0, 0, 0) and (i, j, k) == (0, 0, 0):
                        continue
                    d = math.sqrt(((bx + i) * a) ** 2 + ((by + j) * a) ** 2 + ((bz + k) * c) ** 2)
                    best = min(best, d)
    return best


MAX_BLOCKED_FRACTION = 0.99
"""Refuse a displacement delta when a particle's placed neighbours can block this fraction of
its directions or more: below it each draw finds a free direction with probability >= 1 %, and
the kernel's 2000 draws per particle fail with probability <= 0.99^2000 = 2e-9."""

_BASIS = {"sc": [(0, 0, 0)], "bcc": [(0, 0, 0), (0.5, 0.5, 0.5)],
          "fcc": [(0, 0, 0), (0.5, 0.5, 0), (0.5, 0, 0.5), (0, 0.5, 0.5)]}


def _gap() -> float:
    """The closest approach [sigma] the kernel's delta redraw keeps (kernel.lattice), imported
    only when a displacement is checked (kernel.lattice compiles Numba code)."""
    from kernel.lattice import CONTACT_GAP
    return CONTACT_GAP


def displacement_blocked_fraction(kind: str, *, eta: float, sigma: float, ell: float,
                                  delta: float) -> float:
    """Worst-case fraction [1] of the directions in which a site of an SC/BCC/FCC lattice (at
    volume fraction eta, distorted to c/a = ell) cannot be displaced by delta sigma without
    coming closer than the kernel's gap g (``kernel.lattice.CONTACT_GAP``) to a neighbour that
    was displaced by delta sigma in any direction.

    A neighbour at distance d, moved to distance s in [d - R, d + R] (R = delta sigma), blocks
    the cap of the sphere of radius R inside its ball of radius g: the solid-angle fraction
    (g^2 - (R - s)^2) / (4 R s), at most (1 - sqrt(1 - g^2/R^2)) / 2 at s = sqrt(R^2 - g^2), and
    all of it when s + R <= g. Summed over every site within 2 R + g (the lattices are Bravais:
    every site sees the same neighbours), the bound holds whatever the neighbours drew; below
    1 every particle has a free direction. Geometry only (no Numba: see ``_gap``)."""
    v_p = math.pi * sigma**3 / 6
    r_p = (GAMMA[kind] * v_p / eta) ** (1 / 3)
    a, c = r_p * ell ** (-1 / 3), r_p * ell ** (2 / 3)
    R, g = delta * sigma, _gap() * sigma
    reach = 2 * R + g
    ni, nk = int(math.ceil(reach / a)) + 1, int(math.ceil(reach / c)) + 1
    grid = np.stack(np.meshgrid(np.arange(-ni, ni + 1), np.arange(-ni, ni + 1),
                                np.arange(-nk, nk + 1), indexing="ij"), axis=-1).reshape(-1, 3)
    scale = np.array([a, a, c])
    d = np.concatenate([np.linalg.norm((grid + np.array(b)) * scale, axis=1)
                        for b in _BASIS[kind]])
    d = d[(d > 0) & (d < reach)]

    def cap(s):
        s = np.maximum(s, 1e-300 * sigma)
        out = np.where(s + R <= g, 1.0, (g * g - (R - s) ** 2) / (4 * R * s))
        return np.clip(out, 0.0, 1.0)

    lo, hi = np.maximum(d - R, 0.0), d + R
    worst = np.maximum(cap(lo), cap(hi))          # the cap is unimodal in s
    if R > g:
        s_star = math.sqrt(R * R - g * g)
        peak = (1 - math.sqrt(1 - (g / R) ** 2)) / 2
        worst = np.where((lo <= s_star) & (s_star <= hi), np.maximum(worst, peak), worst)
    return float(np.sum(worst))


def _check_cells(c: Campaign) -> None:
    """Spring scenes need n_cells >= 3 on lattices (kernel.springs refuses smaller boxes)."""
    if not SCENES[c.scene].springs:
        return
    for point, loc in _combinations(c, ("lattice", "N", "n_cells")):
        kind, n, cells = point["lattice"], point["N"], point["n_cells"]
        if kind in GAMMA:
            resolved = cells_per_edge(kind, n, cells)
            if resolved < MIN_CELLS_SPRINGS:
                where = loc["n_cells"] if cells is not None else loc["N"]
                _fail(c.source, where, f"the {c.scene} scene needs at least "
                      f"{MIN_CELLS_SPRINGS} cells per edge on {kind} (N >= "
                      f"{GAMMA[kind] * MIN_CELLS_SPRINGS**3}), got {resolved}")
        elif n < MIN_N_RANDOM_SPRINGS:
            _fail(c.source, loc["N"], f"the {c.scene} scene needs N >= "
                  f"{MIN_N_RANDOM_SPRINGS} for a random network (14 bonds each), got {n}")


def _check_contradictions(c: Campaign) -> None:
    """Refuse parameter combinations no task could run: eta above what the structure holds,
    displacements delta the kernel's redraw is not sure to place
    (``displacement_blocked_fraction``). Checked over every grid combination of
    the parameters involved (lattice, eta, delta, ell, sigma)."""
    box = ("method", "relax")
    for p, loc in (_combinations(c, box) if all(n in c.where for n in box) else ()):
        if p["relax"] == "orthorhombic" and p["method"] != "quasistatic":
            _fail(c.source, loc["relax"],
                  f"relax: orthorhombic needs method: quasistatic (got {p['method']}: the md "
                  "protocol moves the box along the tetragonal path only, the linear method "
                  "has no box to relax)")
    laws = ("springs", "max_extension")
    for p, loc in (_combinations(c, laws) if all(n in c.where for n in laws) else ()):
        if p["springs"] == "hookean" and p["max_extension"] is not None:
            _fail(c.source, loc["max_extension"],
                  "max_extension is the contour length of fene and langevin chains; Hookean "
                  "springs have none (set springs: fene or langevin, or drop max_extension)")
    for p, loc in _combinations(c, ("lattice", "eta", "delta", "ell", "sigma")):
        kind = p["lattice"]
        if p["eta"] >= ETA_MAX[kind]:
            _fail(c.source, loc["eta"] if "eta" in c.axes or "params" in loc["eta"]
                  else loc["lattice"],
                  f"eta = {p['eta']:g} is more than a {kind} structure can hold "
                  f"(eta must stay below {ETA_MAX_TEXT[kind]})")
        if kind not in GAMMA:
            continue
        d_nn = nearest_neighbour_distance(kind, eta=p["eta"], sigma=p["sigma"], ell=p["ell"])
        if p["delta"] > 0:
            blocked = displacement_blocked_fraction(kind, eta=p["eta"], sigma=p["sigma"],
                                                    ell=p["ell"], delta=p["delta"])
            if blocked >= MAX_BLOCKED_FRACTION:
                _fail(c.source, loc["delta"],
                      f"delta = {p['delta']:g} sigma on {kind} at eta = {p['eta']:g}, ell = "
                      f"{p['ell']:g}: the kernel moves every site by exactly delta sigma and "
                      f"redraws a direction that brings a pair closer than {_gap():g} sigma; "
                      f"here the neighbours within reach can block up to {100 * blocked:.0f} % "
                      f"of a particle's directions (nearest neighbours {d_nn / p['sigma']:.3g} "
                      f"sigma apart), so the redraw is not sure to find one (refused from "
                      f"{100 * MAX_BLOCKED_FRACTION:g} %); lower delta or eta")
        elif d_nn < p["sigma"]:
            _fail(c.source, loc["ell"],
                  f"ell = {p['ell']:g} makes {kind} neighbours overlap at eta = "
                  f"{p['eta']:g} (nearest-neighbour distance {d_nn / p['sigma']:.3g} sigma "
                  "< 1 sigma)")


def _check_scene(c: Campaign) -> None:
    """The scene's own refusals (``Scene.check``) over every grid combination it names."""
    scene = SCENES[c.scene]
    if scene.check is None:
        return
    for point, loc in _combinations(c, scene.check_params):
        refused = scene.check(point)
        if refused is not None:
            name, reason = refused
            _fail(c.source, loc[name], reason)


def check_campaign(c: Campaign, limits: Limits) -> None:
    """Every check of a whole campaign: the particles and memory per task, contradictions, the
    cells a spring network needs, the md steps per cycle, and the scene's own refusals."""
    _check_particles(c, limits)
    try:
        _check_contradictions(c)
        _check_cells(c)
        _check_md_steps(c)
        _check_scene(c)
    except (OverflowError, ZeroDivisionError) as exc:
        # a safety net: the bounds of the parameter table keep the geometry finite; name the
        # values if not
        _fail(c.source, "params", f"values out of any usable range ({exc}): "
                                  + ", ".join(f"{k} = {_describe(c.fixed.get(k))}"
                                              for k in ("eta", "sigma", "ell", "delta")))
