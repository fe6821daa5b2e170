"""How a figure writes a parameter or a stored variable: its symbol in math text ($\\ell$, not
``ell``), its display unit (E in MV/m, delta in sigma) and a unit string of the store in
print form (``V m-1`` and ``V/m`` both as V/m, ``m2 V-2`` as m^2/V^2).

Names not in the tables are written as they are stored, with ``_`` as a space.
"""
from __future__ import annotations

import re

from pipeline.figures.style import param_text

SYMBOLS = {
    "ell": r"$\ell$", "E": "$E$", "eta": r"$\eta$", "eps_p": r"$\varepsilon_p$",
    "eps_m": r"$\varepsilon_m$", "delta": r"$\delta$", "Y": "$Y$", "N": "$N$",
    "n_cells": "$n_{cells}$", "sigma": r"$\sigma$", "polydispersity": "$p$", "A": "$A$",
    "temperature": "$T$", "dt": r"$\Delta t$", "max_extension": r"$\ell_{max}$",
}
"""Grid axes and parameters: symbol in math text."""

DISPLAY = {"E": (1e-6, "MV/m"), "delta": (1.0, r"$\sigma$"), "sigma": (1e9, "nm"),
           "Y": (1.0, "Pa")}
"""Parameters drawn in another unit than stored: (factor from the stored SI value, unit)."""

VARIABLES = {
    "strain": (100.0, r"strain $\Sigma_z$", "%",
               r"strain along the field $\Sigma_z = (L_z - L_{z,0})/L_{z,0}$"),
    "U_el": (1.0, r"$U_{el}$ per particle", "J", "electrostatic energy per particle $U_{el}$"),
    "P_z": (1.0, "$P_z$", "Pa", "pressure tensor component $P_z$"),
}
"""Stored variables: (factor, axis label, display unit, caption text)."""


def symbol(name: str) -> str:
    """The symbol of parameter ``name`` ($\\ell$ for ``ell``), else its name in words."""
    return SYMBOLS.get(name, str(name).replace("_", " "))


def print_unit(units) -> str:
    """A units string of the store in print form: ``V m-1`` -> ``V/m``, ``m2 V-2`` ->
    ``m$^2$/V$^2$``, ``coulomb m`` -> ``C m``; "" for ``1`` or none."""
    if units is None:
        return ""
    u = str(units).strip()
    if u in ("", "1"):
        return ""
    if "/" in u:
        return u
    num, den = [], []
    for tok in u.split():
        m = re.fullmatch(r"([A-Za-z]+)(-?\d+)?", tok)
        if m is None:
            return u
        base = {"coulomb": "C", "meter": "m", "second": "s"}.get(m.group(1), m.group(1))
        p = int(m.group(2) or 1)
        (num if p > 0 else den).append(base if abs(p) == 1 else f"{base}$^{abs(p)}$")
    text = " ".join(num) or "1"
    return f"{text}/{' '.join(den)}" if den else text


def axis_label(name: str, units=None) -> tuple[float, str]:
    """(factor, label) of grid axis ``name``: its values times factor are drawn against the
    label ``symbol [unit]``."""
    factor, unit = DISPLAY.get(name, (1.0, print_unit(units)))
    return factor, (f"{symbol(name)} [{unit}]" if unit else symbol(name))


def value_text(name: str, value) -> str:
    """``$\\ell$ = 0.8``, ``$E$ = 50 MV/m``: one value of parameter ``name``."""
    v = value.item() if hasattr(value, "item") else value
    if isinstance(v, bytes):
        v = v.decode("utf-8", "replace")
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return str(v).upper() if name == "lattice" else str(v)   # BCC, as the paper writes
    if name == "Y":                      # 300 Pa, 0.1 MPa, 3 GPa: as the parameter notes
        return param_text(lambda _: v, ["Y"])
    factor, unit = DISPLAY.get(name, (1.0, ""))
    return f"{symbol(name)} = {v * factor:.4g}" + (f" {unit}" if unit else "")


def variable_label(name: str, units=None, long_name=None) -> tuple[float, str, str]:
    """(factor, axis label, caption text) of stored variable ``name`` (``units`` and
    ``long_name``: its attributes, for names not in :data:`VARIABLES`)."""
    if name in VARIABLES:
        factor, label, unit, text = VARIABLES[name]
        return factor, f"{label} [{unit}]", text
    unit = print_unit(units)
    label = name.replace("_", " ")
    return 1.0, (f"{label} [{unit}]" if unit else label), long_name or label
