"""The scene registry: every scene registers itself here, and everything that needs the list of
scenes or a scene's parameters reads it from :data:`SCENES` (campaign validation, the schema
and ``campaign --help``, the executor, the cube's variables).

A scene's ``run(params) -> dict`` takes the FULL parameter set of one task (SI units, see
:data:`pipeline.campaign.params.PARAMS`) and returns::

    {"outputs": {variable: scalar or 1-D array},   # names/units in pipeline.store.variables
     "coords": {dim: 1-D array},                   # extra dims, e.g. "time" for trajectories
     "dims": {variable: (dim, ...)},               # extra dims of the array outputs
     "status": one of kernel.constants.TASK_STATUSES,
     "message": str}

Exceptions are not caught by a scene: the executor records them as status ``failed``.

Adding a scene is one new module in this package that calls :func:`register` at import (the
package imports every module it holds): its parameters, limits, checks and variables come with
the registration.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from pipeline.store.variables import add_variables, remove_variables

__all__ = ["Scene", "SCENES", "register", "unregister", "DEFAULT_MEMORY"]

DEFAULT_MEMORY = (48.0, 1.0e5)
"""Peak memory model (bytes per particle^2, bytes per particle) of a scene that states none:
the upper envelope of every measured scene (pipeline.campaign.limits)."""


@dataclass(frozen=True)
class Scene:
    """A registered scene.

    name : the campaign's ``scene:`` value.
    run : ``run(params) -> result dict`` (module docstring).
    outputs : the scalar variables it always returns (the cube has them even when every task
        is missing).
    params : the scene's own parameters, beyond the ``common`` ones of the parameter table.
    tiny : ``tiny(params) -> params``, a cheap copy of a task that compiles the same Numba code
        (the parent's warm-up), or None.
    springs : the scene builds a spring network and may run md (campaign checks: at least 3
        cells per edge on a lattice, N >= 32 random, md cycles of bounded length).
    particles : False for closed forms only (no particle or memory limit applies).
    memory : (bytes per particle^2, bytes per particle) of the peak memory of one task above
        the process (pipeline.campaign.limits.task_memory).
    check : ``check(point) -> (parameter, reason) | None`` over every grid combination of the
        parameters ``check_params``: a combination this scene cannot compute, refused before
        any task runs with the file, the key of ``parameter`` and ``reason``.
    variables : units and long names of outputs the shared table lacks (name -> (units,
        long_name)).
    """

    name: str
    run: Callable[[dict], dict]
    outputs: tuple
    params: tuple = ()
    tiny: Callable[[dict], dict] | None = None
    springs: bool = False
    particles: bool = True
    memory: tuple = DEFAULT_MEMORY
    check: Callable[[dict], tuple | None] | None = None
    check_params: tuple = ()
    variables: dict = field(default_factory=dict)
    doc: str = ""


SCENES: dict[str, Scene] = {}
"""Registered scenes by name, in registration order."""

_ADDED_VARIABLES: dict[str, tuple] = {}   # the variables each scene added to the shared table


def register(name: str, *, outputs: tuple, params: tuple = (), tiny: Callable | None = None,
             springs: bool = False, particles: bool = True, memory: tuple = DEFAULT_MEMORY,
             check: Callable | None = None, check_params: tuple = (),
             variables: dict | None = None):
    """Decorator adding a scene function to :data:`SCENES` (see :class:`Scene`); a name
    registered twice is refused."""
    def deco(fn):
        if name in SCENES:
            raise ValueError(f"scene {name!r} is registered twice")
        _ADDED_VARIABLES[name] = add_variables(variables or {})
        SCENES[name] = Scene(name=name, run=fn, outputs=tuple(outputs), params=tuple(params),
                             tiny=tiny, springs=springs, particles=particles,
                             memory=tuple(memory), check=check,
                             check_params=tuple(check_params), variables=dict(variables or {}),
                             doc=(fn.__doc__ or "").strip())
        return fn
    return deco


def unregister(name: str) -> None:
    """Remove a scene and the variables it added (tests that register one of their own)."""
    SCENES.pop(name, None)
    remove_variables(_ADDED_VARIABLES.pop(name, ()))
