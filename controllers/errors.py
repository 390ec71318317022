"""Errors of the controllers package (nothing here raises a bare ``Exception``).

The package sits at the bottom of the project's layers, so its errors are its
own; :mod:`cosim.errors` lists every package's base in ``PROJECT_ERRORS``.
"""


class ControllerError(Exception):
    """Base of every error the controllers package raises on purpose."""


class ControllerConfigError(ControllerError, ValueError):
    """A problem description, backend name or geometry value is invalid; the message names it.

    A ``ValueError`` too, so a pydantic validator that calls into this package
    reports it as a field error.
    """


class SolverError(ControllerError):
    """An optimization backend failed in a way the agent cannot fall back from."""


class CodegenCacheError(ControllerError):
    """The compiled-solver cache folder or a library in it is not safely this user's; the message names it."""
