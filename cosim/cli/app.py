"""The ``cosim`` command line (Typer).

Each command group lives in its own module and is registered here, so this
file only wires them together.
"""

from __future__ import annotations

import typer

from cosim.cli.bench import bench_app
from cosim.cli.campaign import campaign_command, report_command
from cosim.cli.can import can_app
from cosim.cli.fmu import fmu_app
from cosim.cli.hil import autopilot_emulator_command, esc_emulator_command, hil_command
from cosim.cli.run import run_command

app = typer.Typer(no_args_is_help=True, add_completion=False, help="Cooperative docking co-simulation and HIL harness.")
app.add_typer(fmu_app, name="fmu")
app.add_typer(bench_app, name="bench")
app.add_typer(can_app, name="can")
app.command("run")(run_command)
app.command("campaign")(campaign_command)
app.command("report")(report_command)
app.command("hil")(hil_command)
app.command("esc-emulator")(esc_emulator_command)
app.command("autopilot-emulator")(autopilot_emulator_command)


def main() -> None:
    """Console-script entry point."""
    app()

