"""The campaign schema's small named validators (STYLE.md point 8): each returns the normalised
value or raises :class:`_Invalid` with the reason only; the caller chains the key path in front
(:func:`_fail`). Values echoed in a reason are shortened (:func:`_describe`)."""
from __future__ import annotations

import difflib
import math
import re
import reprlib
from numbers import Real
from typing import Callable

from pipeline.errors import CampaignError


class _Invalid(Exception):
    """A validator's reason (without the key path); turned into CampaignError by the caller."""


_SHORT = reprlib.Repr()
_SHORT.maxstring, _SHORT.maxother, _SHORT.maxlist, _SHORT.maxdict, _SHORT.maxlevel = 60, 60, 6, 4, 2
_SHORT.maxlong = 40


def _describe(value) -> str:
    """A short description of a user's value for a message (never longer than ~100 characters:
    a message must not repeat a whole input)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null (nothing)"
    if isinstance(value, (list, dict)):
        return f"a {'list' if isinstance(value, list) else 'mapping'} {_SHORT.repr(value)}"
    return _SHORT.repr(value)


_FLOAT_TEXT = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def _as_float(value) -> float:
    # PyYAML (YAML 1.1) reads ``1e-5`` (no dot) as a string: accept numeric-looking strings.
    if isinstance(value, str) and len(value) < 100 and _FLOAT_TEXT.match(value.strip()):
        x = float(value)
    elif isinstance(value, bool) or not isinstance(value, Real):
        raise _Invalid("expected a number")
    else:
        try:
            x = float(value)
        except OverflowError:  # an integer with hundreds of digits
            raise _Invalid("expected a finite number") from None
    if not math.isfinite(x):  # 1e999, .inf, .nan
        raise _Invalid("expected a finite number")
    return x


def _number(*, gt=None, ge=None, lt=None, le=None, what="", why="", why_low="",
            allow_none=False) -> Callable:
    """Validator of a real number within the given bounds (or null with ``allow_none``); ``why``
    (``why_low``) is appended to the message when the value is above (below) its bounds and
    says why the bound is there."""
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
    if allow_none:
        expected += " or null"

    def check(value):
        if value is None and allow_none:
            return None
        try:
            x = _as_float(value)
        except _Invalid:
            raise _Invalid(f"expected {expected}, got {_describe(value)}") from None
        low = (gt is not None and not x > gt) or (ge is not None and not x >= ge)
        high = (lt is not None and not x < lt) or (le is not None and not x <= le)
        if low or high:
            reason = why_low if low else why
            raise _Invalid(f"expected {expected}, got {_describe(value)}"
                           + (f" ({reason})" if reason else ""))
        return x

    check.expected = expected
    return check


def _integer(*, ge=None, le=None, allow_none=False, why="") -> Callable:
    """Validator of an integer (an integral float such as 8.0 is accepted) in [ge, le]; ``why``
    is appended when the value is above ``le``."""
    expected = "an integer" + (f" of at least {ge}" if ge is not None else "")
    if le is not None:
        expected += (" and " if ge is not None else " ") + f"at most {le:,}"
    if allow_none:
        expected += " or null"

    def check(value):
        if value is None and allow_none:
            return None
        integral = isinstance(value, int) or (isinstance(value, float) and math.isfinite(value)
                                              and value.is_integer())
        if isinstance(value, bool) or not integral:
            raise _Invalid(f"expected {expected}, got {_describe(value)}")
        n = int(value)
        if (ge is not None and n < ge) or (le is not None and n > le):
            above = le is not None and n > le
            raise _Invalid(f"expected {expected}, got {_describe(n)}"
                           + (f" ({why})" if why and above else ""))
        return n

    check.expected = expected
    return check


def _time_step(value):
    """The md time step: a number of seconds, or ``auto`` (the kernel's safe step)."""
    if value == "auto":
        return "auto"
    try:
        return _time_step.number(value)
    except _Invalid:
        raise _Invalid(f"expected {_time_step.expected}, got {_describe(value)}") from None


_time_step.number = _number(gt=0, le=1e-3)
_time_step.expected = "a time step [s] greater than zero and at most 0.001, or auto"


def _choice(options) -> Callable:
    """Validator of one string out of ``options`` (with a did-you-mean)."""
    expected = "one of " + ", ".join(options)

    def check(value):
        if not isinstance(value, str) or value not in options:
            hint = ""
            if isinstance(value, str) and len(value) < 100:
                close = _closest(value, options)
                if close:
                    hint = f" (did you mean {close!r}?)"
            raise _Invalid(f"expected {expected}, got {_describe(value)}{hint}")
        return value

    check.expected = expected
    return check


def _boolean(value):
    if not isinstance(value, bool):
        raise _Invalid(f"expected true or false, got {_describe(value)}")
    return value


_boolean.expected = "true or false"


def _closest(text: str, options, cutoff: float = 0.6) -> str | None:
    """The option ``text`` most likely meant: the one equal to it but for case (``BCC`` ->
    ``bcc``: difflib's ratio is case-sensitive and finds nothing there), else difflib's closest."""
    folded = [o for o in options if str(o).casefold() == text.casefold()]
    if folded:
        return folded[0]
    close = difflib.get_close_matches(text, [str(o) for o in options], n=1, cutoff=cutoff)
    return close[0] if close else None


def _unknown_key(key, valid) -> str:
    """The reason for an unknown key: the valid ones and the closest (difflib) as a hint."""
    close = _closest(str(key), list(valid)) if len(str(key)) < 100 else None
    hint = f" (did you mean {close!r}?)" if close else ""
    return f"unknown key{hint}; valid keys are: " + ", ".join(valid)


MAX_MESSAGE = 1000
"""Longest validation message [characters]: values in it are shortened already; this bounds
the rest (a message never repeats a whole input)."""


def _fail(source: str, where: str, reason: str):
    if len(where) > 80:
        where = where[:77] + "..."
    msg = f"{source}: {where}: {reason}" if where else f"{source}: {reason}"
    raise CampaignError(msg if len(msg) <= MAX_MESSAGE else msg[:MAX_MESSAGE - 3] + "...")
