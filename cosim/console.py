"""How every ``cosim`` command answers bad input: the one-line error, its exit code, the checks of numeric options.

Below every other ``cosim`` module (it imports none), so the CLI and the
benchmarks' commands share one wording.
"""

from __future__ import annotations

import math
import re
import sys

import typer
from rich.console import Console
from rich.markup import escape
from rich.segment import Segment

#: Exit status of a command refused for its input (config, option, output folder): nothing was run.
EXIT_BAD_INPUT = 2

#: Exit status of a command stopped because the disk (or the quota) is full: what it wrote is removed or incomplete.
EXIT_DISK_FULL = 3

# Every C0 and C1 control character but newline and tab, DEL, and the Unicode line/paragraph separators and bidi
# overrides (a name can otherwise set the terminal's title, clear it, or forge a "docked yes" line).
_CONTROL = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u2028\u2029\u202a-\u202e\u2066-\u2069]")


def printable(text: str) -> str:
    """``text`` with every control character shown as an escape (``\\x1b``), so it cannot act on a terminal."""
    return _CONTROL.sub(lambda m: repr(m.group())[1:-1] if ord(m.group()) < 0x100 else f"\\u{ord(m.group()):04x}", text)


class SafeConsole(Console):
    """A Rich console that prints every control character in the text it is given escaped (:func:`printable`).

    Rich's own control sequences (colours, a progress bar's cursor moves) are kept. Output that is not a
    terminal is not wrapped (a pipe or a file gets each line whole).
    """

    def __init__(self, stderr: bool = False, **kwargs) -> None:
        stream = sys.stderr if stderr else sys.stdout
        if not (hasattr(stream, "isatty") and stream.isatty()):
            kwargs.setdefault("soft_wrap", True)
            kwargs.setdefault("width", 400)
        super().__init__(stderr=stderr, **kwargs)

    def _render_buffer(self, buffer) -> str:
        return super()._render_buffer(
            segment if segment.control else Segment(printable(segment.text), segment.style, segment.control)
            for segment in buffer)


# (soft_wrap: an error stays one line however narrow the terminal; long lines are the terminal's to wrap)
errors = SafeConsole(stderr=True, soft_wrap=True, highlight=False)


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
