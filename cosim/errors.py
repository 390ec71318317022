"""Errors of the cosim package, and the tuple of every package's base.

``controllers`` and ``links`` sit below ``cosim`` and define their own errors
(:mod:`controllers.errors`, :mod:`links.errors`); code that stops on any error
the project raises on purpose catches :data:`PROJECT_ERRORS`. Nothing in the
project raises a bare ``Exception``.
"""

from controllers.errors import ControllerError
from links.errors import LinksError


class CosimError(Exception):
    """Base of every error the cosim package raises on purpose."""


class ConfigError(CosimError, ValueError):
    """A scenario, campaign or CLI value is invalid; the message names the field."""


class FMUError(CosimError):
    """An FMU could not be loaded, or returned Error/Discard/Fatal while running."""


class Interrupted(CosimError):
    """A signal ended a command before its work began (nothing was sent or written)."""


PROJECT_ERRORS = (CosimError, LinksError, ControllerError)
"""Every package's error base: what a command turns into a one-line error."""

