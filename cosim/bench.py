"""``cosim bench``: benchmarks that print ratios measured side by side in one run."""

from __future__ import annotations

import typer

from cosim.bench_campaign import bench_campaign_command
from cosim.bench_master import bench_master_command

bench_app = typer.Typer(invoke_without_command=True, help="Benchmarks (ratios measured side by side).")


@bench_app.callback()
def bench_callback(context: typer.Context) -> None:
    """Benchmarks; run one of the commands below."""
    if context.invoked_subcommand is None:
        typer.echo(context.get_help())
        raise typer.Exit()


bench_app.command("master")(bench_master_command)
bench_app.command("campaign")(bench_campaign_command)
