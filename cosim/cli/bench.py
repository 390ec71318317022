"""``cosim bench``: benchmarks that print ratios measured side by side in one run.

``cosim bench [--json FILE]`` alone is the DMPC benchmark (fast backend against
the IPOPT reference and its peers, scaling in the number of vehicles, the
floor); the subcommands are the other benchmarks.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from cosim.bench.campaign import bench_campaign_command
from cosim.bench.dmpc import (
    PEER_BACKENDS,
    SCALING_BACKENDS,
    Interleaving,
    PeerComparison,
    bench_breakdown_command,
    bench_dmpc_command,
    bench_scaling_command,
)
from cosim.bench.master import bench_master_command
from cosim.bench.network import bench_network_command
from cosim.bench.protocols import bench_protocols_command
from cosim.bench.tune import bench_tune_command
from cosim.console import positive

bench_app = typer.Typer(invoke_without_command=True, help="Benchmarks (ratios measured side by side).")


@bench_app.callback()
def bench_callback(
    context: typer.Context,
    json: Optional[Path] = typer.Option(None, "--json", help="Write the DMPC results as JSON to this file."),
    duration: float = typer.Option(20.0, "--duration", callback=positive, help="Simulated seconds per closed loop."),
    quick: bool = typer.Option(False, "--quick", help="Short runs (3 s simulated, n <= 8)."),
    scaling_backend: list[str] = typer.Option(list(SCALING_BACKENDS), "--scaling-backend",
                                              help="Backend of the scaling table (repeat the option for several)."),
    peer: list[str] = typer.Option(list(PEER_BACKENDS), "--peer", help="Peer backend (repeat the option for several)."),
    peer_window: float = typer.Option(PeerComparison.window_s, "--peer-window", min=0.1, callback=positive,
                                      help="Simulated seconds of the peers' closed loops."),
    no_peers: bool = typer.Option(False, "--no-peers", help="Leave the peers out."),
    slice_steps: int = typer.Option(Interleaving.slice_steps, "--slice-steps", min=1,
                                    help="Control steps per interleaved slice (one ratio per slice)."),
    reference_window: float = typer.Option(Interleaving.reference_window_s, "--reference-window", callback=positive,
                                           help="Simulated seconds over which ipopt is timed, interleaved."),
) -> None:
    """Without a subcommand: the DMPC benchmark (same as ``cosim bench dmpc``)."""
    if context.invoked_subcommand is None:
        bench_dmpc_command(json=json, duration=duration, quick=quick, scaling_backend=scaling_backend, peer=peer,
                           peer_window=peer_window, no_peers=no_peers, slice_steps=slice_steps,
                           reference_window=reference_window)


bench_app.command("dmpc")(bench_dmpc_command)
bench_app.command("scaling")(bench_scaling_command)
bench_app.command("breakdown")(bench_breakdown_command)
bench_app.command("master")(bench_master_command)
bench_app.command("campaign")(bench_campaign_command)
bench_app.command("network")(bench_network_command)
bench_app.command("protocols")(bench_protocols_command)
bench_app.command("tune")(bench_tune_command)
