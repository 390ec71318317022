"""``cosim fmu build|validate|simulate``."""

from __future__ import annotations

import typer

fmu_app = typer.Typer(no_args_is_help=True, help="Build, validate and simulate FMUs.")
