"""What every ``cosim`` command shares: the one-line error and its exit code."""

from __future__ import annotations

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
