"""The one table of unit strings: every ``units`` attribute the pipeline writes (parameters,
variables, coordinates, the variables scenes add) is one of these, spelled this way.

Each string is read the same way by UDUNITS-2 (through cf_xarray's registry) and by plain
``pint``: products with a space, quotients with ``/``, powers with ``^`` (``V/m``, ``kg/m^3``,
``m^2/V^2``). The UDUNITS exponent form ``V m-1`` is refused by plain pint, and ``C`` is read
as degree Celsius by cf_xarray, so a dipole moment is ``coulomb m``. ``tests/test_units.py``
parses every entry with both and checks its dimensions, and every units attribute of a cube of
every shipped campaign against this table.
"""
from __future__ import annotations

__all__ = ["UNITS", "DIMENSIONLESS", "check_units"]

DIMENSIONLESS = "1"

UNITS = {
    "1": "dimensionless (ratios, counts, indices, flags)",
    "m": "length",
    "1/m": "inverse length (Ewald splitting parameter, wavevector)",
    "s": "time",
    "K": "temperature",
    "kg/m^3": "mass density",
    "N": "force",
    "N/m": "spring constant, curvature of an energy in a displacement",
    "Pa": "pressure, modulus",
    "J": "energy",
    "V/m": "electric field",
    "coulomb m": "electric dipole moment",
    "m^2/V^2": "strain per field squared",
}
"""Unit string -> the quantities it measures."""


def check_units(units: str | None, where: str) -> str | None:
    """``units`` if it is in :data:`UNITS` (or None: a string variable); ValueError naming
    ``where`` otherwise, so a scene registering a variable cannot add another spelling."""
    if units is None or units in UNITS:
        return units
    raise ValueError(f"{where}: units {units!r} are not in pipeline.store.units.UNITS; use one "
                     "of " + ", ".join(repr(u) for u in UNITS) + " (or add it there, "
                     "spelled as both UDUNITS and plain pint read it)")
