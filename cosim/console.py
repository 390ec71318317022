"""How every ``cosim`` command answers bad input: the one-line error, its exit code, the checks of numeric options.

Below every other ``cosim`` module (it imports none), so the CLI and the
benchmarks' commands share one wording.
"""

from __future__ import annotations

import math

import typer
from rich.console import Console
from rich.markup import escape

#: Exit status of a command refused for its input (config, option, output folder): nothing was run.
EXIT_BAD_INPUT = 2

# (soft_wrap: an error stays one line however narrow the terminal; long lines are the terminal's to wrap)
errors = Console(stderr=True, soft_wrap=True, highlight=False)


def fail(exc: BaseException | str, code: int = EXIT_BAD_INPUT) -> typer.Exit:
    """Print ``error: <message>`` on stderr, one line per line of the message; the ``typer.Exit`` to raise."""
    errors.print(f"[red]error:[/red] {escape(str(exc))}")
    return typer.Exit(code)


def _number_check(test, meaning: str):
    def check(param: typer.CallbackParam, value):
        if value is not None and not (math.isfinite(value) and test(value)):
            raise fail(f"{param.opts[0]}: must be {meaning}, got {value}")
        return value
    return check


#: ``typer.Option(callback=...)`` for a number that must be finite and > 0 (a step, a rate, a duration).
positive = _number_check(lambda v: v > 0, "a positive finite number")
#: ... finite and >= 0 (a count, a wait that may be none).
non_negative = _number_check(lambda v: v >= 0, "a finite number >= 0")
#: ... finite (a time that may be negative).
finite = _number_check(lambda v: True, "a finite number")


def within(low: float, high: float):
    """``typer.Option(callback=within(a, b))``: a finite number in ``[a, b]``."""
    return _number_check(lambda v: low <= v <= high, f"a number in {low:g}..{high:g}")
