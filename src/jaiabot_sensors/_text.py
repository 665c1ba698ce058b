"""Bounded text: what a string setting may hold, and how a refused value is echoed.

An error message quotes the value it refused so that the user sees what was
read; a 100 KB string, or an array nested hundreds deep, would bury the
message (and a deep enough ``repr`` raises ``RecursionError``). :func:`shown`
is that quote, bounded in length and depth. :func:`check_text` is the one
rule for a string a setting publishes (an analyte name, a NetCDF attribute):
printable, so that no NUL cuts it short in a C library and no control
character reaches a terminal, and bounded.
"""

from __future__ import annotations

import reprlib

__all__ = ["MAX_SHOWN", "check_text", "shown"]

#: Characters of a quoted string kept in a message (the middle is elided).
MAX_SHOWN = 60

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxstring = MAX_SHOWN
_REPR.maxother = MAX_SHOWN
_REPR.maxlist = _REPR.maxtuple = _REPR.maxset = _REPR.maxfrozenset = 6
_REPR.maxdict = 4
_REPR.maxlong = MAX_SHOWN


def shown(value: object) -> str:
    """``repr(value)`` for an error message: at most about 60 characters a
    string, three levels of nesting, a few items a container."""
    try:
        return _REPR.repr(value)
    except (ValueError, RecursionError):  # an int beyond str()'s digit limit, say
        return f"<{type(value).__name__}>"


def check_text(name: str, value: object, *, max_chars: int, multiline: bool = False) -> str:
    """``value`` if it is a printable string of at most ``max_chars`` characters.

    ``multiline`` also lets newlines and tabs through (a free-text attribute
    such as a summary).

    Raises:
        TypeError: ``value`` is not a string.
        ValueError: it is longer, or holds a control character such as NUL;
            the message names ``name`` and quotes the value bounded (:func:`shown`).
    """
    if not isinstance(value, str):
        raise TypeError(f"{name} must be a string, got {shown(value)}")
    if len(value) > max_chars:
        raise ValueError(
            f"{name} must be at most {max_chars} characters, got {len(value)}: {shown(value)}"
        )
    text = value.replace("\n", "").replace("\t", "") if multiline else value
    if not text.isprintable():
        bad = next(c for c in text if not c.isprintable())
        raise ValueError(f"{name} must be printable text, got {bad!r} in {shown(value)}")
    return value
