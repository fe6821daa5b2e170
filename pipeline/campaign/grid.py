"""Grid axes: a list of values, or a range {start, stop, num} / {start, stop, step} expanded in
exact decimal arithmetic, so every value is the literal a user would type (``cube.sel(ell=0.6)``
finds it). An axis longer than the campaign's task limit is refused before its values exist."""
from __future__ import annotations

import math
from fractions import Fraction

from pipeline.campaign.checks import too_many
from pipeline.campaign.limits import Limits
from pipeline.campaign.validators import _describe, _integer, _Invalid, _number, _unknown_key

__all__ = ["axis_values"]


def _decimal(x: float) -> Fraction:
    """The decimal a user wrote, exactly: the shortest repr of the float it was read as
    (0.1 -> 1/10, not the binary 0.1000000000000000055...)."""
    return Fraction(repr(float(x)))


def _grid(start: Fraction, step: Fraction, n: int) -> list:
    """start + i step for i < n in exact arithmetic, each rounded once to the nearest float,
    so every value is the literal a user would type (0.4 + 2 * 0.1 is 0.6, not
    0.6000000000000001, and ``cube.sel(ell=0.6)`` finds it)."""
    return [float(start + i * step) for i in range(n)]


def axis_values(spec, limits: Limits) -> list:
    """The raw values of a grid axis: a list, or {start, stop, num} / {start, stop, step}.
    An axis longer than the campaign's task limit is refused before its values are built."""
    if isinstance(spec, list):
        if not spec:
            raise _Invalid("expected a non-empty list of values")
        if len(spec) > limits.tasks:
            raise too_many(len(spec), limits, "a list of")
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
                raise too_many(num, limits, "num:")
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
            raise too_many(n, limits, "{start, stop, step} gives")
        return _grid(first, step_exact, n)
    raise _Invalid(f"expected a list of values or a range {{start, stop, num}} / "
                   f"{{start, stop, step}}, got {_describe(spec)}")
