"""The text forms of option values, parsed once for every option that takes them.

``NAME=VALUE`` assignments (:func:`assignment`: ``--set``, ``--vary``, ``--bound``,
``--metric`` ...), ``LO:HI`` intervals (:func:`interval`) and finite numbers
(:func:`finite_number`). Each caller words its own errors around them (the option, the item),
so the messages stay what the commands have always printed.
"""

from __future__ import annotations

import math

__all__ = ["NotANumber", "NotFinite", "assignment", "finite_number", "interval"]


class NotANumber(ValueError):
    """Text that is not a number (``'abc' is not a number``)."""


class NotFinite(ValueError):
    """A number that is nan or infinite (``must be finite``)."""


def finite_number(text: str) -> float:
    """A finite float from text.

    Raises:
        NotANumber: ``'x' is not a number`` (the text as given).
        NotFinite: ``must be finite``.
    """
    try:
        v = float(text)
    except ValueError:
        raise NotANumber(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise NotFinite("must be finite")
    return v


def assignment(item: str, where: str, form: str, error: type[Exception] = ValueError
               ) -> tuple[str, str]:
    """``NAME=VALUE`` split at the first ``=``: (NAME, VALUE) as written (not stripped).

    Raises:
        error: ``{where} {item!r}: expected {form}`` when ``item`` has no ``=``.
    """
    name, sep, value = item.partition("=")
    if not sep:
        raise error(f"{where} {item!r}: expected {form}")
    return name, value


def interval(text: str, open_ends: bool = False) -> tuple[float | None, float | None]:
    """``LO:HI`` -> (LO, HI), finite numbers; with ``open_ends`` either side may be empty
    (None: unbounded on that side).

    Raises:
        ValueError: no ``:`` (``expected LOWER:UPPER``), or a side that is not a finite
            number (:func:`finite_number`'s message).
    """
    if ":" not in text:
        raise ValueError("expected LOWER:UPPER" + (" (either side may be empty)" if open_ends
                                                   else ""))
    lo, hi = text.split(":", 1)
    if open_ends:
        return (finite_number(lo) if lo.strip() else None,
                finite_number(hi) if hi.strip() else None)
    return finite_number(lo), finite_number(hi)
