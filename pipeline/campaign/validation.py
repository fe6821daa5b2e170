"""Campaign files: read (bounded: :mod:`pipeline.campaign.safe_yaml`), parse and validate the campaign
YAML of docs/campaigns.md.

A campaign file::

    name: fig10                   # store results/fig10.nc; defaults to the file's stem
    scene: strain                 # energy | strain | trajectory | theory | convergence | linear | design
    description: Strain vs initial distortion ratio (paper Fig. 10)
    grid:                         # Cartesian product; axes become the cube's dims in this order
      lattice: [sc, bcc, fcc]
      ell: {start: 0.4, stop: 2.5, num: 22}    # or {start, stop, step}, or an explicit list
    params:                       # scalars, SI units; any grid axis may instead be fixed here
      E: 250.0e6
    seeds: 3                      # replicas: a `seed` axis 0..2 (the last dim); 1: no axis

Everything is checked before any task runs; the first problem is raised as one
:class:`~pipeline.errors.CampaignError` naming the file, the key and the reason
(``campaigns/fig10.yaml: grid.ell[3]: expected a number greater than zero, got -0.5``), and
nothing is written. Checks are small named validators (``_number``, ``_integer``, ``_choice``,
...) that raise :class:`_Invalid` with the reason only; the caller chains the key path in front
(STYLE.md point 8).

Defaults (``PARAMS[name].default``) are the paper's wherever the paper states a value; the
``source`` field of each spec says where the value comes from; ``python -m pipeline campaign
--help`` prints the table (:func:`schema_table`). Bare file names resolve in the project's
``campaigns/`` directory (:func:`resolve_path`).

Size (:mod:`pipeline.campaign.limits`): the number of tasks, the particles per task and the estimated
memory per task are checked before any axis is built, so a mistyped ``num: 10000000`` is refused
in milliseconds with the limit, the reason and how to raise it. Values echoed in messages are
shortened (:func:`_describe`), so a message never repeats a whole input.

System size: ``N`` (default 1024, the paper's Fig. 4) is resolved per lattice to
``n_cells = round((N/gamma)^(1/3))`` cells per edge (N = gamma n_cells^3 particles); random
structures use N itself; ``n_cells`` may be given instead of N. Contradictions refused up front:
eta at or above what the structure holds (SC pi/6, BCC sqrt(3) pi/8, FCC pi/(3 sqrt 2), random
0.3), lattice distortions ell that make neighbours overlap, displacements delta the kernel's
redraw is not sure to place (``campaign_checks.displacement_blocked_fraction``), spring scenes
on lattices with fewer than 3 cells per edge.
"""
from __future__ import annotations

import math
import os
import re
import textwrap
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any, Callable

import numpy as np
import yaml

from kernel.constants import (BOUNDARIES, DEFAULT_BOUNDARY, DEFAULT_MAX_EXTENSION, GAMMA,
                              LATTICES, MAX_POLYDISPERSITY, RELAXATIONS, SPRING_LAWS)

from pipeline.campaign import safe_yaml
from pipeline.campaign.checks import (ETA_MAX, ETA_MAX_TEXT, MAX_STEPS_PER_CYCLE,  # noqa: F401
                              _check_cells, _check_contradictions, _check_md_steps, _combinations,
                              _check_particles, _check_task_count, _too_many,
                              nearest_neighbour_distance, particles_of)
from pipeline.errors import CampaignError
from pipeline.campaign.limits import Limits
from pipeline.campaign.validators import (_boolean, _choice, _describe, _fail, _integer,  # noqa: F401
                         _Invalid, _number, _time_step, _unknown_key)

METHODS = ("quasistatic", "md", "linear")

TOP_KEYS = ("name", "scene", "description", "grid", "params", "seeds")


# --- the parameter set -----------------------------------------------------------------------

@dataclass(frozen=True)
class ParamSpec:
    """One task parameter: default, validator, units and long_name (for the netCDF attrs)."""

    name: str
    default: Any
    check: Callable
    units: str
    long_name: str
    source: str
    scenes: tuple | None = None   # None: every scene; else only these scenes accept it
    # False for parameters added after tasks were first stored: at their default they are left
    # out of the task key, so the records of every existing campaign keep their keys.
    keyed_at_default: bool = True


def _specs(*specs: ParamSpec) -> dict:
    return {s.name: s for s in specs}


# Bounds beyond which no task could run (the arithmetic overflows or the physics is meaningless);
# each says why, in the message a user sees.
_BEYOND_BREAKDOWN = "above any material's dielectric strength (below 1e10 V/m)"
_PRECISION_FLOOR = 1e-12

PARAMS: dict[str, ParamSpec] = _specs(
    ParamSpec("lattice", "bcc", _choice(LATTICES), "1", "particle arrangement",
              "paper Fig. 4: the BCC composite with N = 1024 is its showcase"),
    ParamSpec("E", 250e6, _number(ge=0, le=1e11, why=_BEYOND_BREAKDOWN), "V m-1",
              "applied electric field along z",
              "paper section 5: 250 MV/m, the largest field used"),
    ParamSpec("eta", 0.0083, _number(gt=0, lt=1), "1", "particle volume fraction",
              "paper section 4 (the 0.083 printed in section 5 is a typo: it would not give "
              "the quoted r_p = 4, 5, 6.3 sigma; docs/decisions.md)"),
    ParamSpec("delta", 0.0, _number(ge=0, le=100, why="a displacement of 100 particle "
                                                        "diameters leaves no lattice"),
              "1", "site randomness (eqn 54), in units of sigma",
              "paper eqn 54: perfect lattice"),
    ParamSpec("ell", 1.0, _number(ge=0.01, le=100, why="a box 100 times longer than wide "
                                                        "holds no 3-D structure"),
              "1", "initial distortion ratio c/a", "paper section 5: undistorted lattice"),
    ParamSpec("Y", 0.1e6, _number(gt=0, le=1e13, why="stiffer than diamond (1.2e12 Pa)"),
              "Pa", "Young's modulus of the host matrix", "paper section 5: Y = 0.1 MPa"),
    ParamSpec("eps_p", 100.0, _number(ge=1, le=1e6, why="above any known permittivity"),
              "1", "relative permittivity of the particles", "paper section 5"),
    ParamSpec("eps_m", 2.0, _number(ge=1, le=1e6, why="above any known permittivity"),
              "1", "relative permittivity of the host matrix", "paper section 5"),
    ParamSpec("sigma", 200e-9, _number(ge=1e-10, le=1.0, why="particles from an atom to a "
                                                            "metre", why_low="smaller than an atom"),
              "m", "particle diameter", "paper section 4: 200 nm"),
    ParamSpec("N", 1024, _integer(ge=2), "1", "number of particles",
              "paper Fig. 4 (BCC, N = 1024); lattices use gamma*round((N/gamma)^(1/3))^3"),
    ParamSpec("n_cells", None, _integer(ge=1, allow_none=True), "1",
              "unit cells per box edge",
              "null: resolved from N as round((N/gamma)^(1/3)); ignored for random"),
    ParamSpec("temperature", 300.0, _number(ge=0, le=1e5, why="far above where any elastomer "
                                                            "decomposes"),
              "K", "thermostat temperature",
              "not stated in the paper; room temperature (its section 6 mentions it)"),
    ParamSpec("boundary", DEFAULT_BOUNDARY, _choice(BOUNDARIES), "1",
              "electrostatic boundary condition",
              "docs/boundaries.md: conducting surroundings, the bulk limit and the film between "
              "electrodes at fixed voltage; vacuum-box-center reproduces the paper's numbers",
              scenes=("energy", "strain", "trajectory", "theory", "convergence", "design")),
    ParamSpec("method", "quasistatic", _choice(METHODS), "1", "strain solver",
              "docs/physics.md: the fast path (T = 0); md is the paper's Appendix B protocol; "
              "linear the exact small-field limit",
              scenes=("energy", "strain", "trajectory", "theory", "convergence")),
    ParamSpec("induction", False, _boolean, "1", "mutual induction of dipoles (eqn 14 sum)",
              "docs/decisions.md: off unless asked (paper eqn 20 estimate: weak)"),
    ParamSpec("accuracy", 1e-5, _number(ge=_PRECISION_FLOOR, lt=1,
                                        why_low="Ewald sums cannot reach a relative force error "
                                            "below about 1e-12 in double precision"), "1",
              "relative RMS Ewald force error target",
              "docs/decisions.md: RMS force error / ewald.force_scale; 1e-5 keeps the "
              "cut-off bias of P_z - P_xy below 1e-4"),
    ParamSpec("dt", 380e-12, _time_step, "s", "MD time step",
              "paper section 5: h = 380 ps; auto: the largest safe step, at most 380 ps"),
    ParamSpec("density", 6020.0, _number(gt=0, le=1e5, why="denser than any material "
                                                         "(osmium: 22,590 kg/m^3)"),
              "kg m-3", "particle mass density",
              "not in the paper; BaTiO3 (a typical high-permittivity filler), 6020 kg/m^3"),
    ParamSpec("seed", 0, _integer(ge=0, le=2**53, why="seeds are hashed as floating-point "
                                                    "numbers, exact up to 2^53"), "1",
              "random seed of the structure",
              "0; seeds: n in a campaign makes a seed axis 0..n-1"),
    # strain solver settings (kernel.solvers defaults; paper section 5 where it gives them)
    ParamSpec("s", 1e-3, _number(gt=0, lt=1), "1", "md: relative box increment per cycle",
              "kernel.solvers.DEFAULT_S (the paper gives no value)", scenes=("strain", "trajectory")),
    ParamSpec("t_equil", 380e-9, _number(gt=0, le=1.0), "s", "md: equilibration time per cycle",
              "paper section 5: Delta tau = 380 ns", scenes=("strain", "trajectory")),
    ParamSpec("t_gather", 38e-9, _number(gt=0, le=1.0), "s", "md: statistics time per cycle",
              "paper section 5: Delta t = 38 ns", scenes=("strain", "trajectory")),
    ParamSpec("max_cycles", 400, _integer(ge=1, le=10_000, why="25 times the default; a run "
                                                             "that needs more is not converging"),
              "1", "md: cycles before giving up",
              "kernel.solvers.solve_md default", scenes=("strain", "trajectory")),
    ParamSpec("refine_s", False, _boolean, "1", "md: halve s at each sign change",
              "kernel.solvers.solve_md default (faithful protocol)", scenes=("strain", "trajectory")),
    ParamSpec("strain_tol", 1e-6, _number(ge=_PRECISION_FLOOR, lt=1,
                                          why_low="the relaxation's force tolerance is strain_tol "
                                              "x chi x bond length: below about 1e-12 it is "
                                              "under the rounding noise of the forces "
                                              "(positions resolve 2.2e-16 of the box) and "
                                              "is never met"), "1",
              "quasistatic: strain tolerance",
              "kernel.solvers.solve_quasistatic default", scenes=("strain", "trajectory")),
    ParamSpec("keep_positions", False, _boolean, "1",
              "store start and final positions and boxes (atom, xyz dims)",
              "off: only Fig. 4 draws them (N x 6 numbers per task otherwise)",
              scenes=("strain",)),
    # convergence scene only: the tight Ewald accuracy the errors are measured against.
    ParamSpec("reference_accuracy", 1e-9, _number(ge=_PRECISION_FLOOR, lt=1,
                                                  why_low="Ewald sums cannot reach a relative force "
                                                      "error below about 1e-12 in double "
                                                      "precision"), "1",
              "relative accuracy of the reference calculation",
              "far below any accuracy a campaign sweeps (docs/campaigns.md)",
              scenes=("convergence",)),
    # beyond the paper (its Section 7): new axes whose defaults keep every stored task's key
    ParamSpec("relax", "tetragonal", _choice(RELAXATIONS), "1",
              "box lengths relaxed at constant volume",
              "docs/physics.md: L_x = L_y as the paper; orthorhombic frees L_x/L_y too (the "
              "BCC -> BCO, FCC -> FCO question of its Section 7; quasistatic only)",
              scenes=("strain",), keyed_at_default=False),
    ParamSpec("springs", "hookean", _choice(SPRING_LAWS), "1", "bond force law",
              "docs/physics.md: Hookean springs (paper Section 3); fene and langevin chains keep "
              "the small-strain modulus and lock at the contour length",
              scenes=("strain", "trajectory", "linear", "design"), keyed_at_default=False),
    ParamSpec("max_extension", None, _number(gt=1, le=1e3, allow_none=True,
                                             why="a chain that long is Hookean at any strain "
                                                 "a task can reach"), "1",
              "chain contour length over the bond's rest length (fene, langevin)",
              f"null: {DEFAULT_MAX_EXTENSION:g} (16 Kuhn segments: Gaussian statistics hold to a "
              "third of the contour length, the paper's 30-40 % strain; docs/physics.md)",
              scenes=("strain", "trajectory", "linear", "design"), keyed_at_default=False),
    ParamSpec("polydispersity", 0.0, _number(ge=0, le=MAX_POLYDISPERSITY,
                                             why="the log-normal radii then span more than a "
                                                 "factor of 20"), "1",
              "relative standard deviation of the particle radius (log-normal)",
              "docs/physics.md: 0, the paper's equal spheres; mean R^3 = (sigma/2)^3 keeps eta "
              "and the box, springs graded by the mean surface (its Section 7)",
              scenes=("energy", "strain", "trajectory", "convergence", "linear"),
              keyed_at_default=False),
    # per-task budget: a task that reaches it ends not-converged/failed with the reason
    ParamSpec("max_force_evals", 1_000_000, _integer(ge=1), "1",
              "largest number of force evaluations of one task",
              "docs/campaigns.md: above the most an md task at the defaults takes (400 cycles "
              "x 1100 steps = 440,000)", keyed_at_default=False),
    ParamSpec("max_task_seconds", 3600.0, _number(gt=0, le=3.2e7, why="a year"), "s",
              "largest wall-clock time of one task",
              "docs/campaigns.md: an hour, above the largest shipped task (stability-large, "
              "minutes)", keyed_at_default=False),
)

SCENE_NAMES = ("energy", "strain", "trajectory", "theory", "convergence", "linear", "design")


def schema_table() -> str:
    """Every parameter with its default, units, scenes and the default's source (for --help)."""
    lines = []
    for s in PARAMS.values():
        scenes = "" if s.scenes is None else f" [{', '.join(s.scenes)} only]"
        default = "null" if s.default is None else (str(s.default).lower()
                                                      if isinstance(s.default, bool)
                                                      else f"{s.default!r}")
        units = "" if s.units == "1" else f" {s.units}"
        lines.append(f"  {s.name:<18} {default}{units}: {s.long_name}{scenes}")
        lines += textwrap.wrap(f"({s.source})", 96, initial_indent=" " * 21, break_on_hyphens=False,
                               subsequent_indent=" " * 22)
    return "\n".join(lines)


def scene_params(scene: str) -> dict[str, ParamSpec]:
    """The parameters a scene accepts (all the common ones plus its own)."""
    return {n: s for n, s in PARAMS.items() if s.scenes is None or scene in s.scenes}


def seed_free(params: dict) -> bool:
    """Whether the task's result cannot depend on its seed: a perfect lattice of equal spheres
    (the seed draws random structures, displacements and polydisperse radii) outside md (whose
    thermostat draws from it)."""
    return (params.get("lattice") in GAMMA and params.get("delta", 0.0) == 0.0
            and params.get("polydispersity", 0.0) == 0.0 and params.get("method") != "md")


def key_params(params: dict) -> dict:
    """The parameters that enter a task's key: ``params`` without those that are at their
    default and marked ``keyed_at_default=False``; the seed of a ``seed_free`` task counts as
    0, so the replicas of a perfect lattice on a seed axis are one task (seed 0's key, as
    before)."""
    out = {n: v for n, v in params.items()
           if not (n in PARAMS and not PARAMS[n].keyed_at_default and v == PARAMS[n].default)}
    if "seed" in out and seed_free(params):
        out["seed"] = PARAMS["seed"].default
    return out


def defaults(scene: str = "strain") -> dict:
    """The default value of every parameter of ``scene``."""
    return {n: s.default for n, s in scene_params(scene).items()}


# --- the campaign ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Campaign:
    """A validated campaign.

    ``axes`` maps each grid axis (campaign order, then ``seed`` when ``seeds > 1``) to its
    values; ``fixed`` holds every other parameter (defaults filled in); ``where`` maps each
    parameter to the key path it came from (for messages); ``text`` is the file's text.
    """

    name: str
    scene: str
    description: str
    axes: dict
    fixed: dict
    source: str
    text: str
    seeds: int | None = None
    where: dict = field(default_factory=dict, compare=False)

    @property
    def dims(self) -> tuple:
        return tuple(self.axes)

    @property
    def shape(self) -> tuple:
        return tuple(len(v) for v in self.axes.values())

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64)) if self.axes else 1


def project_root(start: str | os.PathLike | None = None) -> Path | None:
    """The first directory from ``start`` (default cwd) upwards holding pyproject.toml and
    campaigns/; else the checkout this package was imported from (editable install); else None."""
    here = Path(start or os.getcwd()).resolve()
    for d in (here, *here.parents):
        if (d / "pyproject.toml").is_file() and (d / "campaigns").is_dir():
            return d
    d = Path(__file__).resolve().parent.parent
    if (d / "pyproject.toml").is_file() and (d / "campaigns").is_dir():
        return d
    return None


def resolve_path(path: str | os.PathLike) -> Path:
    """A campaign file: ``path`` if it exists, else ``campaigns/<path>`` (``.yaml`` optional)."""
    p = Path(path)
    if p.is_file():
        return p
    root = project_root()
    candidates = []
    for base in ([root / "campaigns"] if root else []) + [Path("campaigns")]:
        candidates += [base / p, base / (p.name + ".yaml")]
    for c in candidates:
        if c.is_file():
            return c
    raise CampaignError(f"{path}: no such campaign file (looked in ., "
                        f"{root / 'campaigns' if root else 'campaigns'})")


def load_campaign(path: str | os.PathLike, *, limits: Limits | None = None) -> Campaign:
    """Read, parse and validate a campaign file (bare names resolve in ``campaigns/``).

    ``limits``: the size limits (default: :meth:`pipeline.campaign.limits.Limits.from_env`)."""
    p = resolve_path(path)
    try:
        text = safe_yaml.read_text(p)
    except safe_yaml.YamlRefused as exc:
        raise CampaignError(f"{path}: {exc}") from None
    except OSError as exc:
        raise CampaignError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    return parse_campaign(text, source=str(path), default_name=p.stem, limits=limits)


def parse_campaign(text: str, *, source: str = "<string>", default_name: str | None = None,
                   limits: Limits | None = None) -> Campaign:
    """Parse YAML text (bounded: :func:`pipeline.campaign.safe_yaml.load`) and validate it (see
    :func:`validate`)."""
    try:
        doc = safe_yaml.load(text)
    except safe_yaml.YamlRefused as exc:
        raise CampaignError(f"{source}: {exc}") from None
    except yaml.YAMLError as exc:
        reason = " ".join(str(exc).split())  # one line: PyYAML's message spans several
        if len(reason) > 300:
            reason = reason[:297] + "..."
        raise CampaignError(f"{source}: not valid YAML: {reason}") from None
    return validate(doc, source=source, text=text, default_name=default_name, limits=limits)


def _decimal(x: float) -> Fraction:
    """The decimal a user wrote, exactly: the shortest repr of the float it was read as
    (0.1 -> 1/10, not the binary 0.1000000000000000055...)."""
    return Fraction(repr(float(x)))


def _grid(start: Fraction, step: Fraction, n: int) -> list:
    """start + i step for i < n in exact arithmetic, each rounded once to the nearest float,
    so every value is the literal a user would type (0.4 + 2 * 0.1 is 0.6, not
    0.6000000000000001, and ``cube.sel(ell=0.6)`` finds it)."""
    return [float(start + i * step) for i in range(n)]


def _axis_values(spec, limits: Limits) -> list:
    """The raw values of a grid axis: a list, or {start, stop, num} / {start, stop, step}.
    An axis longer than the campaign's task limit is refused before its values are built."""
    if isinstance(spec, list):
        if not spec:
            raise _Invalid("expected a non-empty list of values")
        if len(spec) > limits.tasks:
            raise _too_many(len(spec), limits, "a list of")
        return spec
    if isinstance(spec, dict):
        keys = set(spec)
        for form in (("start", "stop", "num"), ("start", "stop", "step")):
            if keys == set(form):
                break
        else:
            for k in spec:
                if k not in ("start", "stop", "num", "step"):
                    shown = k if isinstance(k, str) and len(k) <= 40 else _describe(k)
                    raise _Invalid(f"{shown}: "
                                   + _unknown_key(k, ("start", "stop", "num", "step"))
                                   + " (a range is {start, stop, num} or {start, stop, step})")
            raise _Invalid("a range needs exactly {start, stop, num} or {start, stop, step}, "
                           f"got keys {_describe(sorted(map(str, keys)))}")
        try:
            start = _number()(spec["start"])
        except _Invalid as exc:
            raise _Invalid(f"start: {exc}") from None
        try:
            stop = _number()(spec["stop"])
        except _Invalid as exc:
            raise _Invalid(f"stop: {exc}") from None
        if "num" in spec:
            try:
                num = _integer(ge=1)(spec["num"])
            except _Invalid as exc:
                raise _Invalid(f"num: {exc}") from None
            if num > limits.tasks:
                raise _too_many(num, limits, "num:")
            first, last = _decimal(start), _decimal(stop)
            return _grid(first, (last - first) / (num - 1) if num > 1 else Fraction(0), num)
        try:
            step = _number(gt=0)(spec["step"])
        except _Invalid as exc:
            raise _Invalid(f"step: {exc}") from None
        if stop < start:
            raise _Invalid(f"stop ({stop:g}) is below start ({start:g}) with a positive step")
        first, step_exact = _decimal(start), _decimal(step)
        n = math.floor((_decimal(stop) - first) / step_exact) + 1  # exact: stop is included
        if n > limits.tasks:
            raise _too_many(n, limits, "{start, stop, step} gives")
        return _grid(first, step_exact, n)
    raise _Invalid(f"expected a list of values or a range {{start, stop, num}} / "
                   f"{{start, stop, step}}, got {_describe(spec)}")


MAX_NAME = 100
"""Longest campaign name [characters]: it names results/<name>.nc, the figures and their
temporary files, which must stay below the 255-byte file-name limit."""

RESERVED_NAMES = ("all",)
"""Names a campaign cannot have (``figure all`` means every figure)."""


def _check_name(source: str, name) -> None:
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name):
        _fail(source, "name", f"expected a file-name-safe string (letters, digits, _ . -), "
                              f"got {_describe(name)}")
    if len(name) > MAX_NAME:
        _fail(source, "name", f"{len(name)} characters is longer than the {MAX_NAME} a name may "
                              "have (it names the cube, figure and temporary files, which must "
                              "stay below the file system's 255-byte limit)")
    if name in RESERVED_NAMES:
        _fail(source, "name", f"{name!r} is reserved (`figure all` makes every figure): "
                              "choose another name")


def _check_design(c: Campaign) -> None:
    """The design scene computes perfect lattices (a Brillouin zone) with the bare dipoles of
    eqn 15 and a spring network of at least 3 cells per edge (kernel.onset)."""
    if c.scene != "design":
        return
    for p, loc in _combinations(c, ("E", "eps_p", "eps_m")):
        if not p["E"] > 0:
            _fail(c.source, loc["E"], "the design scene needs a reference field E > 0 (every "
                  "output is independent of its value)")
        if p["eps_p"] == p["eps_m"]:
            _fail(c.source, loc["eps_p"], f"equals {loc['eps_m']}: without contrast there are "
                  "no dipoles and no onset")
    for p, loc in _combinations(c, ("lattice", "delta", "induction", "N", "n_cells")):
        if p["lattice"] not in GAMMA:
            _fail(c.source, loc["lattice"], "the design scene computes perfect lattices (sc, "
                  "bcc, fcc): a random structure has no Brillouin zone")
        if p["delta"] > 0:
            _fail(c.source, loc["delta"], "the design scene computes perfect lattices: delta "
                  "must be 0 (displaced sites: use the linear or strain scene)")
        if p["induction"]:
            _fail(c.source, loc["induction"], "the design scene uses the bare dipoles of eqn 15: "
                  "induction must be false")
        cells = particles_of(p["lattice"], p["N"], p["n_cells"]) // GAMMA[p["lattice"]]
        if round(cells ** (1 / 3)) < 3:
            _fail(c.source, loc["n_cells"] if p["n_cells"] is not None else loc["N"],
                  "the design scene needs at least 3 cells per edge (the spring network's "
                  f"minimum image), got {round(cells ** (1 / 3))}")


def validate(doc, *, source: str = "<string>", text: str | None = None,
             default_name: str | None = None, limits: Limits | None = None) -> Campaign:
    """Validate a parsed campaign document; raise CampaignError naming file, key and reason.

    ``limits``: size limits (default :meth:`pipeline.campaign.limits.Limits.from_env`), checked before
    any axis is built."""
    if limits is None:
        try:
            limits = Limits.from_env()
        except ValueError as exc:
            _fail(source, "", f"size limits: {exc}")
    if not isinstance(doc, dict):
        _fail(source, "", f"expected a mapping with keys {', '.join(TOP_KEYS)}, "
                          f"got {_describe(doc)}")
    for k in doc:
        if k not in TOP_KEYS:
            _fail(source, _describe(k) if not isinstance(k, str) else k,
                  _unknown_key(k, TOP_KEYS))

    name = doc.get("name", default_name)
    if name is None:
        _fail(source, "name", "missing (needed when the campaign is not read from a file)")
    _check_name(source, name)
    try:
        scene = _choice(SCENE_NAMES)(doc.get("scene"))
    except _Invalid as exc:
        _fail(source, "scene", str(exc) if "scene" in doc else
              "missing; expected " + _choice(SCENE_NAMES).expected)
    description = doc.get("description", "")
    if not isinstance(description, str):
        _fail(source, "description", f"expected a string, got {_describe(description)}")

    specs = scene_params(scene)
    valid = tuple(specs)
    grid = doc.get("grid") or {}
    params = doc.get("params") or {}
    for key, val in (("grid", grid), ("params", params)):
        if not isinstance(val, dict):
            _fail(source, key, f"expected a mapping of parameter names, got {_describe(val)}")

    where: dict[str, str] = {}
    axes: dict[str, list] = {}
    for pname, spec in grid.items():
        if pname not in specs:
            _fail(source, f"grid.{pname}", _unknown_key(pname, valid))
        if pname in params:
            _fail(source, f"grid.{pname}", f"also fixed in params.{pname}: give it in one place")
        try:
            raw = _axis_values(spec, limits)
        except _Invalid as exc:
            _fail(source, f"grid.{pname}", str(exc))
        values = []
        for i, v in enumerate(raw):
            try:
                values.append(specs[pname].check(v))
            except _Invalid as exc:
                _fail(source, f"grid.{pname}[{i}]", str(exc))
        seen = set()
        for i, v in enumerate(values):
            if v in seen:
                _fail(source, f"grid.{pname}[{i}]", f"duplicate value {_describe(v)}")
            seen.add(v)
        if pname == "n_cells" and None in values:
            _fail(source, f"grid.{pname}", "null is not a grid value")
        axes[pname] = values
        where[pname] = f"grid.{pname}"
        _check_task_count(source, axes, limits)

    fixed = {}
    for pname, value in params.items():
        if pname not in specs:
            _fail(source, f"params.{pname}", _unknown_key(pname, valid))
        if isinstance(value, (list, dict)):
            _fail(source, f"params.{pname}", f"expected a single value (sweeps go under grid), "
                                             f"got {_describe(value)}")
        try:
            fixed[pname] = specs[pname].check(value)
        except _Invalid as exc:
            _fail(source, f"params.{pname}", str(exc))
        where[pname] = f"params.{pname}"

    seeds = doc.get("seeds")
    if seeds is not None:
        try:
            seeds = _integer(ge=1)(seeds)
        except _Invalid as exc:
            _fail(source, "seeds", str(exc))
        if "seed" in axes or "seed" in fixed:
            _fail(source, "seeds", f"contradicts {where['seed']}: give seeds: n or a seed, "
                                   "not both")
        if seeds > limits.tasks:
            _fail(source, "seeds", str(_too_many(seeds, limits, "seeds:")))
        if seeds > 1:
            _check_task_count(source, {**axes, "seed": range(seeds)}, limits)
            axes["seed"] = list(range(seeds))
            where["seed"] = "seeds"
    if "N" in where and "n_cells" in where:
        _fail(source, where["n_cells"], f"contradicts {where['N']}: give N or n_cells, not both")

    for pname, spec in specs.items():
        if pname not in axes and pname not in fixed:
            fixed[pname] = spec.default
            where.setdefault(pname, f"default {pname}")

    campaign = Campaign(name=name, scene=scene, description=description, axes=axes,
                        fixed=fixed, source=source, text=text if text is not None
                        else yaml.safe_dump(doc, sort_keys=False), seeds=seeds, where=where)
    _check_particles(campaign, limits)
    try:
        _check_contradictions(campaign)
        _check_cells(campaign)
        _check_md_steps(campaign)
        _check_design(campaign)
    except (OverflowError, ZeroDivisionError) as exc:
        # a safety net: the bounds above keep the geometry finite; name the values if not
        _fail(source, "params", f"values out of any usable range ({exc}): "
                                + ", ".join(f"{k} = {_describe(campaign.fixed.get(k))}"
                                            for k in ("eta", "sigma", "ell", "delta")))
    return campaign
