"""``cosim campaign`` and ``cosim report``."""

from __future__ import annotations

from pathlib import Path

import typer


def campaign_command(campaign: Path = typer.Argument(..., help="A campaign YAML.")) -> None:
    """Run every case of a campaign."""
    typer.echo("not implemented yet", err=True)
    raise typer.Exit(2)


def report_command(directory: Path = typer.Argument(..., help="A campaign output folder.")) -> None:
    """Write the campaign report."""
    typer.echo("not implemented yet", err=True)
    raise typer.Exit(2)
