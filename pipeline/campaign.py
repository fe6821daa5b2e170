"""Campaign files: parse (``yaml.safe_load``) and validate the YAML of DESIGN.md section 5.

A campaign file::

    name: fig10                   # store results/fig10.nc; defaults to the file's stem
    scene: strain                 # energy | strain | trajectory | theory | convergence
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

System size: ``N`` (default 1024, the paper's Fig. 4) is resolved per lattice to
``n_cells = round((N/gamma)^(1/3))`` cells per edge (N = gamma n_cells^3 particles); random
structures use N itself; ``n_cells`` may be given instead of N. Contradictions refused up front:
eta at or above what the structure holds (SC pi/6, BCC sqrt(3) pi/8, FCC pi/(3 sqrt 2), random
0.3), lattice distortions ell that make neighbours overlap, displacements with
2 delta sigma + sigma > nearest-neighbour distance, spring scenes on lattices with fewer than
3 cells per edge.
"""
from __future__ import annotations

import difflib
import math
import os
import re
from dataclasses import dataclass, field
from numbers import Real
from pathlib import Path
from typing import Any, Callable

import numpy as np
import yaml

from kernel.constants import BOUNDARIES, CLOSE_PACKING, GAMMA, LATTICES, RANDOM_ETA_MAX

from .errors import CampaignError

METHODS = ("quasistatic", "md")

# Largest volume fraction each structure can hold (the kernel's close packing and random limit).
ETA_MAX = {**CLOSE_PACKING, "random": RANDOM_ETA_MAX}
ETA_MAX_TEXT = {"sc": "pi/6 = 0.5236", "bcc": "sqrt(3) pi/8 = 0.6802",
                "fcc": "pi/(3 sqrt 2) = 0.7405", "random": "0.3 (random insertion)"}

TOP_KEYS = ("name", "scene", "description", "grid", "params", "seeds")


class _Invalid(Exception):
    """A validator's reason (without the key path); turned into CampaignError by the caller."""


# --- small named validators: each returns the normalised value or raises _Invalid ----------

def _describe(value) -> str:
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null (nothing)"
    if isinstance(value, (list, dict)):
        return f"a {'list' if isinstance(value, list) else 'mapping'} {value!r}"
    return repr(value)


_FLOAT_TEXT = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def _as_float(value) -> float:
    # PyYAML (YAML 1.1) reads ``1e-5`` (no dot) as a string: accept numeric-looking strings.
    if isinstance(value, str) and _FLOAT_TEXT.match(value.strip()):
        return float(value)
    if isinstance(value, bool) or not isinstance(value, Real):
        raise _Invalid("expected a number")
    x = float(value)
    if not math.isfinite(x):
        raise _Invalid("expected a finite number")
    return x


def _number(*, gt=None, ge=None, lt=None, le=None, what="") -> Callable:
    """Validator of a real number within the given bounds."""
    bounds = []
    if gt is not None:
        bounds.append(f"greater than {gt:g}" if gt != 0 else "greater than zero")
    if ge is not None:
        bounds.append(f"at least {ge:g}" if ge != 0 else "zero or more")
    if lt is not None:
        bounds.append(f"less than {lt:g}")
    if le is not None:
        bounds.append(f"at most {le:g}")
    expected = "a number" + (" " + " and ".join(bounds) if bounds else "") + what

    def check(value):
        try:
            x = _as_float(value)
        except _Invalid:
            raise _Invalid(f"expected {expected}, got {_describe(value)}") from None
        if ((gt is not None and not x > gt) or (ge is not None and not x >= ge)
                or (lt is not None and not x < lt) or (le is not None and not x <= le)):
            raise _Invalid(f"expected {expected}, got {value!r}")
        return x

    check.expected = expected
    return check


def _integer(*, ge=None, allow_none=False) -> Callable:
    """Validator of an integer (an integral float such as 8.0 is accepted) >= ge."""
    expected = "an integer" + (f" of at least {ge}" if ge is not None else "")
    if allow_none:
        expected += " or null"

    def check(value):
        if value is None and allow_none:
            return None
        if isinstance(value, bool) or not isinstance(value, Real) or not float(value).is_integer():
            raise _Invalid(f"expected {expected}, got {_describe(value)}")
        n = int(value)
        if ge is not None and n < ge:
            raise _Invalid(f"expected {expected}, got {n}")
        return n

    check.expected = expected
    return check


def _choice(options) -> Callable:
    """Validator of one string out of ``options`` (with a did-you-mean)."""
    expected = "one of " + ", ".join(options)

    def check(value):
        if not isinstance(value, str) or value not in options:
            hint = ""
            if isinstance(value, str):
                close = difflib.get_close_matches(value, options, n=1)
                if close:
                    hint = f" (did you mean {close[0]!r}?)"
            raise _Invalid(f"expected {expected}, got {_describe(value)}{hint}")
        return value

    check.expected = expected
    return check


def _boolean(value):
    if not isinstance(value, bool):
        raise _Invalid(f"expected true or false, got {_describe(value)}")
    return value


_boolean.expected = "true or false"


def _unknown_key(key, valid) -> str:
    """The reason for an unknown key: the valid ones and the closest (difflib) as a hint."""
    close = difflib.get_close_matches(str(key), list(valid), n=1, cutoff=0.6)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return f"unknown key{hint}; valid keys are: " + ", ".join(valid)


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


PARAMS: dict[str, ParamSpec] = _specs(
    ParamSpec("lattice", "bcc", _choice(LATTICES), "1", "particle arrangement",
              "paper Fig. 4: the BCC composite with N = 1024 is its showcase"),
    ParamSpec("E", 250e6, _number(ge=0), "V m-1", "applied electric field along z",
              "paper section 5: 250 MV/m, the largest field used"),
    ParamSpec("eta", 0.0083, _number(gt=0, lt=1), "1", "particle volume fraction",
              "paper section 4 (the 0.083 printed in section 5 is a typo: it would not give "
              "the quoted r_p = 4, 5, 6.3 sigma)"),
    ParamSpec("delta", 0.0, _number(ge=0), "1", "site randomness (eqn 54)",
              "paper eqn 54: perfect lattice"),
    ParamSpec("ell", 1.0, _number(gt=0), "1", "initial distortion ratio c/a",
              "paper section 5: undistorted lattice"),
    ParamSpec("Y", 0.1e6, _number(gt=0), "Pa", "Young's modulus of the host matrix",
              "paper section 5: Y = 0.1 MPa"),
    ParamSpec("eps_p", 100.0, _number(ge=1), "1", "relative permittivity of the particles",
              "paper section 5"),
    ParamSpec("eps_m", 2.0, _number(ge=1), "1", "relative permittivity of the host matrix",
              "paper section 5"),
    ParamSpec("sigma", 200e-9, _number(gt=0), "m", "particle diameter",
              "paper section 4: 200 nm"),
    ParamSpec("N", 1024, _integer(ge=2), "1", "number of particles",
              "paper Fig. 4 (BCC, N = 1024); lattices use gamma*round((N/gamma)^(1/3))^3"),
    ParamSpec("n_cells", None, _integer(ge=1, allow_none=True), "1",
              "unit cells per box edge",
              "null: resolved from N as round((N/gamma)^(1/3)); ignored for random"),
    ParamSpec("temperature", 300.0, _number(ge=0), "K", "thermostat temperature",
              "not stated in the paper; room temperature (its section 6 mentions it)"),
    ParamSpec("boundary", "vacuum-box", _choice(BOUNDARIES), "1",
              "electrostatic boundary condition",
              "DESIGN.md section 5 example: the box-shaped vacuum sample a direct sum over "
              "image blocks (the paper's check) converges to"),
    ParamSpec("method", "quasistatic", _choice(METHODS), "1", "strain solver",
              "DESIGN.md section 4: the fast path; md is the paper's Appendix B protocol"),
    ParamSpec("induction", False, _boolean, "1", "mutual induction of dipoles (eqn 14 sum)",
              "DESIGN.md section 3: off unless asked (paper eqn 20 estimate: weak)"),
    ParamSpec("accuracy", 1e-5, _number(gt=0, lt=1), "1",
              "relative RMS Ewald force error target",
              "team choice: RMS force error / ewald.force_scale"),
    ParamSpec("dt", 380e-12, _number(gt=0), "s", "MD time step",
              "paper section 5: h = 380 ps"),
    ParamSpec("density", 6020.0, _number(gt=0), "kg m-3", "particle mass density",
              "not in the paper; BaTiO3 (a typical high-permittivity filler), 6020 kg/m^3"),
    ParamSpec("seed", 0, _integer(ge=0), "1", "random seed of the structure",
              "team choice"),
    # strain solver settings (kernel.solvers defaults; paper section 5 where it gives them)
    ParamSpec("s", 1e-3, _number(gt=0, lt=1), "1", "md: relative box increment per cycle",
              "kernel.solvers.DEFAULT_S (the paper gives no value)", scenes=("strain", "trajectory")),
    ParamSpec("t_equil", 380e-9, _number(gt=0), "s", "md: equilibration time per cycle",
              "paper section 5: Delta tau = 380 ns", scenes=("strain", "trajectory")),
    ParamSpec("t_gather", 38e-9, _number(gt=0), "s", "md: statistics time per cycle",
              "paper section 5: Delta t = 38 ns", scenes=("strain", "trajectory")),
    ParamSpec("max_cycles", 400, _integer(ge=1), "1", "md: cycles before giving up",
              "kernel.solvers.solve_md default", scenes=("strain", "trajectory")),
    ParamSpec("refine_s", False, _boolean, "1", "md: halve s at each sign change",
              "kernel.solvers.solve_md default (faithful protocol)", scenes=("strain", "trajectory")),
    ParamSpec("strain_tol", 1e-6, _number(gt=0, lt=1), "1", "quasistatic: strain tolerance",
              "kernel.solvers.solve_quasistatic default", scenes=("strain", "trajectory")),
    ParamSpec("keep_positions", False, _boolean, "1",
              "store start and final positions and boxes (atom, xyz dims)",
              "team choice: only Fig. 4 draws them; other sweeps leave them out",
              scenes=("strain",)),
    # convergence scene only: the tight Ewald accuracy the errors are measured against.
    ParamSpec("reference_accuracy", 1e-9, _number(gt=0, lt=1), "1",
              "relative accuracy of the reference calculation",
              "team choice: far below any accuracy a campaign sweeps",
              scenes=("convergence",)),
)

SCENE_NAMES = ("energy", "strain", "trajectory", "theory", "convergence")


def schema_table() -> str:
    """Every parameter with its default, units, scenes and the default's source (for --help)."""
    lines = []
    for s in PARAMS.values():
        scenes = "" if s.scenes is None else f" [{', '.join(s.scenes)} only]"
        default = "null" if s.default is None else (str(s.default).lower()
                                                      if isinstance(s.default, bool)
                                                      else f"{s.default!r}")
        units = "" if s.units == "1" else f" {s.units}"
        lines.append(f"  {s.name:<18} {default}{units}: {s.long_name}{scenes}\n"
                     f"  {'':<18} ({s.source})")
    return "\n".join(lines)


def scene_params(scene: str) -> dict[str, ParamSpec]:
    """The parameters a scene accepts (all the common ones plus its own)."""
    return {n: s for n, s in PARAMS.items() if s.scenes is None or scene in s.scenes}


def key_params(params: dict) -> dict:
    """The parameters that enter a task's key: ``params`` without those that are at their
    default and marked ``keyed_at_default=False``."""
    return {n: v for n, v in params.items()
            if not (n in PARAMS and not PARAMS[n].keyed_at_default and v == PARAMS[n].default)}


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


def load_campaign(path: str | os.PathLike) -> Campaign:
    """Read, parse and validate a campaign file (bare names resolve in ``campaigns/``)."""
    p = resolve_path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise CampaignError(f"{path}: cannot read: {exc}") from exc
    return parse_campaign(text, source=str(path), default_name=p.stem)


def parse_campaign(text: str, *, source: str = "<string>",
                   default_name: str | None = None) -> Campaign:
    """Parse YAML text and validate it (see :func:`validate`)."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        reason = " ".join(str(exc).split())  # one line: PyYAML's message spans several
        raise CampaignError(f"{source}: not valid YAML: {reason}") from exc
    return validate(doc, source=source, text=text, default_name=default_name)


def _fail(source: str, where: str, reason: str):
    raise CampaignError(f"{source}: {where}: {reason}" if where else f"{source}: {reason}")


def _axis_values(spec, where: str) -> list:
    """The raw values of a grid axis: a list, or {start, stop, num} / {start, stop, step}."""
    if isinstance(spec, list):
        if not spec:
            raise _Invalid("expected a non-empty list of values")
        return spec
    if isinstance(spec, dict):
        keys = set(spec)
        for form in (("start", "stop", "num"), ("start", "stop", "step")):
            if keys == set(form):
                break
        else:
            for k in spec:
                if k not in ("start", "stop", "num", "step"):
                    raise _Invalid(f"{k}: " + _unknown_key(k, ("start", "stop", "num", "step"))
                                   + " (a range is {start, stop, num} or {start, stop, step})")
            raise _Invalid("a range needs exactly {start, stop, num} or {start, stop, step}, "
                           f"got keys {sorted(keys)}")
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
            return [float(x) for x in np.linspace(start, stop, num)]
        try:
            step = _number(gt=0)(spec["step"])
        except _Invalid as exc:
            raise _Invalid(f"step: {exc}") from None
        if stop < start:
            raise _Invalid(f"stop ({stop:g}) is below start ({start:g}) with a positive step")
        n = int(math.floor((stop - start) / step * (1 + 1e-12) + 1e-9)) + 1
        if n > 100_000:
            raise _Invalid(f"{n} values is too many for one axis")
        # start + i*step, rounded to 12 significant digits so 0.1 steps give 0.3, not 0.30000004
        return [float(f"{start + i * step:.12g}") for i in range(n)]
    raise _Invalid(f"expected a list of values or a range {{start, stop, num}} / "
                   f"{{start, stop, step}}, got {_describe(spec)}")


def validate(doc, *, source: str = "<string>", text: str | None = None,
             default_name: str | None = None) -> Campaign:
    """Validate a parsed campaign document; raise CampaignError naming file, key and reason."""
    if not isinstance(doc, dict):
        _fail(source, "", f"expected a mapping with keys {', '.join(TOP_KEYS)}, "
                          f"got {_describe(doc)}")
    for k in doc:
        if k not in TOP_KEYS:
            _fail(source, str(k), _unknown_key(k, TOP_KEYS))

    name = doc.get("name", default_name)
    if name is None:
        _fail(source, "name", "missing (needed when the campaign is not read from a file)")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name):
        _fail(source, "name", f"expected a file-name-safe string (letters, digits, _ . -), "
                              f"got {_describe(name)}")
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
            raw = _axis_values(spec, f"grid.{pname}")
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
                _fail(source, f"grid.{pname}[{i}]", f"duplicate value {v!r}")
            seen.add(v)
        if pname == "n_cells" and None in values:
            _fail(source, f"grid.{pname}", "null is not a grid value")
        axes[pname] = values
        where[pname] = f"grid.{pname}"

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
        if seeds > 1:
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
    _check_contradictions(campaign)
    _check_size(campaign)
    return campaign


# --- contradictions between parameters -------------------------------------------------------

def nearest_neighbour_distance(kind: str, *, eta: float, sigma: float, ell: float) -> float:
    """Nearest-neighbour distance [m] of an SC/BCC/FCC lattice at volume fraction eta,
    distorted to c/a = ell at constant volume (a^2 c = r_p^3, r_p = (gamma V_p/eta)^(1/3)).

    Geometry only (DESIGN.md section 3), used to refuse impossible requests before running.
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


SPRING_SCENES = ("strain", "trajectory")
MIN_CELLS_SPRINGS = 3   # kernel.springs: every bond needs a unique minimum image
MIN_N_RANDOM_SPRINGS = 32  # 14 nearest neighbours each, with room to spare


def _check_size(c: Campaign) -> None:
    """Spring scenes need n_cells >= 3 on lattices (kernel.springs refuses smaller boxes)."""
    if c.scene not in SPRING_SCENES:
        return
    import itertools
    names = ("lattice", "N", "n_cells")
    values = [c.axes.get(p, [c.fixed.get(p)]) for p in names]
    for idx in itertools.product(*[range(len(v)) for v in values]):
        kind, n, cells = (values[k][i] for k, i in enumerate(idx))
        loc = {name: (f"{c.where[name]}[{i}]" if name in c.axes else c.where[name])
               for name, i in zip(names, idx)}
        if kind in GAMMA:
            resolved = cells if cells is not None else max(1, round((n / GAMMA[kind]) ** (1 / 3)))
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
    displacements delta that cannot avoid overlaps. Checked over every grid combination of
    the parameters involved (lattice, eta, delta, ell, sigma)."""
    import itertools

    involved = ("lattice", "eta", "delta", "ell", "sigma")
    values = [c.axes.get(p, [c.fixed.get(p)]) for p in involved]
    index = [range(len(v)) for v in values]
    for idx in itertools.product(*index):
        p = {name: values[n][i] for n, (name, i) in enumerate(zip(involved, idx))}
        loc = {name: (f"{c.where[name]}[{i}]" if name in c.axes else c.where[name])
               for name, i in zip(involved, idx)}
        kind = p["lattice"]
        if p["eta"] >= ETA_MAX[kind]:
            _fail(c.source, loc["eta"] if "eta" in c.axes or "params" in loc["eta"]
                  else loc["lattice"],
                  f"eta = {p['eta']:g} is more than a {kind} structure can hold "
                  f"(eta must stay below {ETA_MAX_TEXT[kind]})")
        if kind in GAMMA and p["delta"] > 0:
            d_nn = nearest_neighbour_distance(kind, eta=p["eta"], sigma=p["sigma"], ell=p["ell"])
            # two neighbours each displaced by delta*sigma towards each other must not touch
            if 2 * p["delta"] * p["sigma"] + p["sigma"] > d_nn:
                _fail(c.source, loc["delta"],
                      f"delta = {p['delta']:g} sigma cannot avoid overlaps on {kind} at "
                      f"eta = {p['eta']:g}, ell = {p['ell']:g}: needs 2 delta sigma + sigma <= "
                      f"nearest-neighbour distance {d_nn / p['sigma']:.3g} sigma, i.e. delta <= "
                      f"{(d_nn / p['sigma'] - 1) / 2:.3g}")
        elif kind in GAMMA:
            d_nn = nearest_neighbour_distance(kind, eta=p["eta"], sigma=p["sigma"], ell=p["ell"])
            if d_nn < p["sigma"]:
                _fail(c.source, loc["ell"],
                      f"ell = {p['ell']:g} makes {kind} neighbours overlap at eta = "
                      f"{p['eta']:g} (nearest-neighbour distance {d_nn / p['sigma']:.3g} sigma "
                      "< 1 sigma)")
