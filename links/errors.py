"""Errors of the links package, and the one formatter of pydantic validation errors.

The package sits at the bottom of the project's layers (it imports neither
``cosim`` nor ``controllers``), so its errors are its own, in one tree as
python-can's ``CanError``: :class:`LinksError` is the base.
"""

from __future__ import annotations

import reprlib

from pydantic import ValidationError

_short = reprlib.Repr()
_short.maxlevel, _short.maxlist, _short.maxtuple, _short.maxdict = 3, 6, 6, 4
_short.maxstring, _short.maxother, _short.maxlong = 60, 60, 40


def short_repr(value) -> str:
    """``repr(value)`` cut to a few dozen characters, in time bounded whatever the value's size.

    (A value that aliases expanded to 10^9 items used to be repr'd whole into an error message.)
    """
    return _short.repr(value)


class LinksError(Exception):
    """Base of every error the links package raises on purpose."""


class LinkConfigError(LinksError, ValueError):
    """A link, codec or bus configuration value is invalid; the message names the field.

    A ``ValueError`` too, so a pydantic validator that calls into this package
    reports it as a field error.
    """


class LinkError(LinksError):
    """A network or codec misuse at run time (time going backwards, an unknown link, a bad message)."""


class EncodingRangeError(LinkError):
    """A value falls outside the declared range of a quantised field: the message cannot be encoded."""


class BusError(LinksError):
    """A thruster bus (CAN or MAVLink) could not be opened or failed while running."""


def format_validation_error(error: ValidationError, source: str = "", prefix: str = "") -> str:
    """One line per problem: ``source: prefix.field.path: what was expected (got value)``.

    Parameters
    ----------
    error
        The pydantic error.
    source
        Where the data came from (a file name); omitted when empty.
    prefix
        Field path of the validated object (``"network"``, ``"network.edges.v1->v2"``).
    """
    lines = []
    for problem in error.errors():
        path = ".".join(str(part) for part in (prefix, *problem["loc"]) if part != "")
        message = problem["msg"].removeprefix("Value error, ")
        got = problem.get("input")
        # (a mapping is too long to repeat; a value the message already shows is not repeated)
        got_text = short_repr(got)
        shown = "" if isinstance(got, dict) or got_text in message else f" (got {got_text})"
        head = f"{source}: " if source else ""
        lines.append(f"{head}{path + ': ' if path else ''}{message}{shown}")
    return "\n".join(lines)
