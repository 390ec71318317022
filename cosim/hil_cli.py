"""``cosim hil`` and ``cosim esc-emulator`` (thruster bus and real-time runtime)."""

from __future__ import annotations

from pathlib import Path

import typer


def hil_command(config: Path = typer.Argument(..., help="A HIL config YAML (see hil_configs/).")) -> None:
    """Run the control loop paced to the wall clock against a thruster bus."""
    typer.echo("not implemented yet", err=True)
    raise typer.Exit(2)


def esc_emulator_command() -> None:
    """Act as the ESCs plus plant on a CAN bus, in a separate process."""
    typer.echo("not implemented yet", err=True)
    raise typer.Exit(2)
