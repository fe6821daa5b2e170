"""Validation of a parsed campaign document (the YAML of docs/campaigns.md)::

    name: fig10                   # store results/fig10.nc; defaults to the file's stem
    scene: strain                 # one of the registered scenes (pipeline.scenes)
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
nothing is written. Each parameter is validated in one place, its entry of the parameter table
(:mod:`pipeline.campaign.params`); which parameters a scene accepts comes from the scene
registry (:mod:`pipeline.campaign.schema`); the checks of a whole campaign (its size,
contradictions, a scene's own refusals) are :mod:`pipeline.campaign.checks`.
"""
from __future__ import annotations

import re

import yaml

from pipeline.campaign.checks import check_campaign, check_task_count, too_many
from pipeline.campaign.document import TOP_KEYS, Campaign
from pipeline.campaign.grid import axis_values
from pipeline.campaign.limits import Limits
from pipeline.campaign.schema import scene_names, scene_params
from pipeline.campaign.validators import _choice, _describe, _fail, _integer, _Invalid, _unknown_key

__all__ = ["validate", "MAX_NAME", "RESERVED_NAMES"]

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


def _header(doc, source: str, default_name) -> tuple[str, str, str]:
    """(name, scene, description) of the document, its top-level keys checked."""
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
    scenes = _choice(scene_names())
    try:
        scene = scenes(doc.get("scene"))
    except _Invalid as exc:
        _fail(source, "scene", str(exc) if "scene" in doc else "missing; expected "
              + scenes.expected)
    description = doc.get("description", "")
    if not isinstance(description, str):
        _fail(source, "description", f"expected a string, got {_describe(description)}")
    return name, scene, description


def _axis(source: str, pname: str, raw_spec, spec, limits: Limits) -> list:
    """The checked values of grid axis ``pname``: each through its parameter's validator,
    no duplicates."""
    try:
        raw = axis_values(raw_spec, limits)
    except _Invalid as exc:
        _fail(source, f"grid.{pname}", str(exc))
    values = []
    for i, v in enumerate(raw):
        try:
            values.append(spec.check(v))
        except _Invalid as exc:
            _fail(source, f"grid.{pname}[{i}]", str(exc))
    seen = set()
    for i, v in enumerate(values):
        if v in seen:
            _fail(source, f"grid.{pname}[{i}]", f"duplicate value {_describe(v)}")
        seen.add(v)
    if pname == "n_cells" and None in values:
        _fail(source, f"grid.{pname}", "null is not a grid value")
    return values


def _grid(source, grid, params, specs, limits, where) -> dict:
    axes: dict[str, list] = {}
    for pname, spec in grid.items():
        if pname not in specs:
            _fail(source, f"grid.{pname}", _unknown_key(pname, tuple(specs)))
        if pname in params:
            _fail(source, f"grid.{pname}", f"also fixed in params.{pname}: give it in one place")
        axes[pname] = _axis(source, pname, spec, specs[pname], limits)
        where[pname] = f"grid.{pname}"
        check_task_count(source, axes, limits)
    return axes


def _fixed(source, params, specs, where) -> dict:
    fixed = {}
    for pname, value in params.items():
        if pname not in specs:
            _fail(source, f"params.{pname}", _unknown_key(pname, tuple(specs)))
        if isinstance(value, (list, dict)):
            _fail(source, f"params.{pname}", f"expected a single value (sweeps go under grid), "
                                             f"got {_describe(value)}")
        try:
            fixed[pname] = specs[pname].check(value)
        except _Invalid as exc:
            _fail(source, f"params.{pname}", str(exc))
        where[pname] = f"params.{pname}"
    return fixed


def _seeds(source, seeds, axes, fixed, limits, where):
    """The ``seeds`` key checked; adds the ``seed`` axis when seeds > 1."""
    if seeds is None:
        return None
    try:
        seeds = _integer(ge=1)(seeds)
    except _Invalid as exc:
        _fail(source, "seeds", str(exc))
    if "seed" in axes or "seed" in fixed:
        _fail(source, "seeds", f"contradicts {where['seed']}: give seeds: n or a seed, not both")
    if seeds > limits.tasks:
        _fail(source, "seeds", str(too_many(seeds, limits, "seeds:")))
    if seeds > 1:
        check_task_count(source, {**axes, "seed": range(seeds)}, limits)
        axes["seed"] = list(range(seeds))
        where["seed"] = "seeds"
    return seeds


def validate(doc, *, source: str = "<string>", text: str | None = None,
             default_name: str | None = None, limits: Limits | None = None) -> Campaign:
    """Validate a parsed campaign document; raise CampaignError naming file, key and reason.

    ``limits``: size limits (default :meth:`pipeline.campaign.limits.Limits.from_env`), checked
    before any axis is built."""
    if limits is None:
        try:
            limits = Limits.from_env()
        except ValueError as exc:
            _fail(source, "", f"size limits: {exc}")
    name, scene, description = _header(doc, source, default_name)
    specs = scene_params(scene)
    grid = doc.get("grid") or {}
    params = doc.get("params") or {}
    for key, val in (("grid", grid), ("params", params)):
        if not isinstance(val, dict):
            _fail(source, key, f"expected a mapping of parameter names, got {_describe(val)}")
    where: dict[str, str] = {}
    axes = _grid(source, grid, params, specs, limits, where)
    fixed = _fixed(source, params, specs, where)
    seeds = _seeds(source, doc.get("seeds"), axes, fixed, limits, where)
    if "N" in where and "n_cells" in where:
        _fail(source, where["n_cells"], f"contradicts {where['N']}: give N or n_cells, not both")
    for pname, spec in specs.items():
        if pname not in axes and pname not in fixed:
            fixed[pname] = spec.default
            where.setdefault(pname, f"default {pname}")
    campaign = Campaign(name=name, scene=scene, description=description, axes=axes,
                        fixed=fixed, source=source, text=text if text is not None
                        else yaml.safe_dump(doc, sort_keys=False), seeds=seeds, where=where)
    check_campaign(campaign, limits)
    return campaign
