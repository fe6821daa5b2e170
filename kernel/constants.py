"""Physical constants (SI, CODATA 2018)."""

EPS0 = 8.8541878128e-12
"""Vacuum permittivity [F/m]."""

KB = 1.380649e-23
"""Boltzmann constant [J/K]."""
