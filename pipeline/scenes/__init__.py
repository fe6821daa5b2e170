"""Scenes: which kernel calls a task needs, one module per scene, each registering itself in
:data:`SCENES` (:mod:`pipeline.scenes.registry`).

- ``energy``: U_el and the electrostatic pressures of a frozen structure;
- ``convergence``: the production method's measured error against run time;
- ``strain`` and ``trajectory``: the strain solvers (md with its time series);
- ``linear``: Sigma/E^2 for every boundary convention of one structure;
- ``design``: Sigma/E^2 and the onset field of perfect lattices (the design map);
- ``theory``: closed forms only.

A scene computes only what its outputs need ("leave out what a given scene does not need").
Importing this package imports every module in it, so a new scene is one new module here.
"""
from __future__ import annotations

import importlib
import pkgutil

from pipeline.scenes.registry import SCENES, Scene, register, unregister

__all__ = ["SCENES", "Scene", "register", "unregister"]

_SHARED = ("registry", "common")

for _info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
    if _info.name not in _SHARED:
        importlib.import_module(f"{__name__}.{_info.name}")
