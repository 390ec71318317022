"""The ``cosim`` command line (Typer).

Each command group lives in its own module and is registered here, so this
file only wires them together.
"""

from __future__ import annotations

import errno
import signal
import sys
from typing import Optional

import typer
from typer.core import TyperGroup

# (Typer 0.29 carries its own click: its exceptions, not the click package's, are what a command line raises)
from typer import Abort
from typer._click.exceptions import ClickException, NoArgsIsHelpError

from cosim import __version__
from cosim.cli.bench import bench_app
from cosim.cli.campaign import campaign_command, report_command
from cosim.cli.can import can_app
from cosim.cli.config import config_app
from cosim.cli.fmu import fmu_app
from cosim.cli.hil import autopilot_emulator_command, esc_emulator_command, hil_command
from cosim.cli.run import run_command
from cosim.cli.tune import tune_command
from cosim.console import EXIT_DISK_FULL, fail

#: What a full disk or quota raises, wherever it happens.
DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


class OneLineErrors(TyperGroup):
    """The root command: click's own errors (a bad number, an unknown option) in the project's one-line
    ``error: ...`` form, exit status 2; a full disk anywhere is one line too, with its own status
    (:data:`~cosim.console.EXIT_DISK_FULL`).
    """

    def main(self, *args, standalone_mode: bool = True, **kwargs):
        if not standalone_mode:
            return super().main(*args, standalone_mode=False, **kwargs)
        try:
            code = super().main(*args, standalone_mode=False, **kwargs)
        except NoArgsIsHelpError as exc:  # (`cosim` alone, `cosim fmu`: the help, as before)
            exc.show()
            code = exc.exit_code
        except ClickException as exc:
            where = f" (see '{exc.ctx.command_path} --help')" if getattr(exc, "ctx", None) is not None else ""
            code = fail(" ".join(exc.format_message().split()) + where, exc.exit_code).exit_code
        except Abort:
            code = fail("aborted", 1).exit_code
        except OSError as exc:
            if exc.errno not in DISK_FULL:
                raise
            where = f"{exc.filename}: " if exc.filename else ""
            code = fail(f"{where}{exc.strerror or 'no space left on device'}: no room to write (a full disk, a quota "
                        "or the file-size limit); what was being written is incomplete or removed", EXIT_DISK_FULL).exit_code
        sys.exit(code if isinstance(code, int) else 0)


# (rich_markup_mode=None: help texts print as written; Rich markup would eat units such as "[s]")
app = typer.Typer(cls=OneLineErrors, no_args_is_help=True, add_completion=False, rich_markup_mode=None,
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
    """Console-script entry point.

    Once the command has ended, SIGINT and SIGTERM are ignored while the
    process exits: a run stopped by a first signal has written its records and
    exits 130, and a second one landing in the interpreter's shutdown (joining
    the bus threads) would otherwise end the process by that signal instead.
    """
    try:
        app()
    finally:
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)

