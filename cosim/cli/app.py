"""The ``cosim`` command line (Typer).

Each command group lives in its own module and is registered here, so this
file only wires them together.
"""

from __future__ import annotations

from typing import Optional

import typer

from cosim import __version__
from cosim.cli.bench import bench_app
from cosim.cli.campaign import campaign_command, report_command
from cosim.cli.can import can_app
from cosim.cli.config import config_app
from cosim.cli.fmu import fmu_app
from cosim.cli.hil import autopilot_emulator_command, esc_emulator_command, hil_command
from cosim.cli.run import run_command
from cosim.cli.tune import tune_command

# (rich_markup_mode=None: help texts print as written; Rich markup would eat units such as "[s]")
app = typer.Typer(no_args_is_help=True, add_completion=False, rich_markup_mode=None,
                  help="Cooperative docking co-simulation and HIL harness.")


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"cosim (dock-cosim) {__version__}")
        raise typer.Exit()


@app.callback()
def root(version: Optional[bool] = typer.Option(None, "--version", callback=_print_version, is_eager=True,
                                                help="Print the version and exit.")) -> None:
    """Cooperative docking co-simulation and HIL harness."""


app.add_typer(fmu_app, name="fmu")
app.add_typer(config_app, name="config")
app.add_typer(bench_app, name="bench")
app.add_typer(can_app, name="can")
app.command("run")(run_command)
app.command("campaign")(campaign_command)
app.command("report")(report_command)
app.command("tune")(tune_command)
app.command("hil")(hil_command)
app.command("esc-emulator")(esc_emulator_command)
app.command("autopilot-emulator")(autopilot_emulator_command)


def main() -> None:
    """Console-script entry point."""
    app()

