"""``cosim can monitor``: who is on a DroneCAN bus, what they send, and node-ID clashes.

What a user runs first when plugging in hardware: a live table of the nodes
(ID, name, health, mode, uptime, unique ID) from their NodeStatus and
GetNodeInfo, and of the message rates by node and data type. It listens for
``--listen-first`` seconds sending nothing, then takes ``--node-id`` (127 by
default, as dronecan_gui_tool) to ask each new node for its GetNodeInfo;
``--passive`` never transmits. A node-ID clash (two nodes with one ID) is
printed when seen and makes the exit code 3. The library (python-can,
dronecan) is imported inside the command: ``cosim --help`` does not pay for it.
"""

from __future__ import annotations

from typing import Optional

import typer
from rich.live import Live
from rich.markup import escape
from rich.table import Table

from cosim.cli.hil import bus_options_from_cli
from cosim.console import SafeConsole, fail, non_negative
from cosim.errors import PROJECT_ERRORS

console = SafeConsole(stderr=True)
can_app = typer.Typer(no_args_is_help=True, help="DroneCAN bus tools.")

EXIT_CLASH = 3


def _tables(monitor) -> Table:
    grid = Table.grid()
    nodes = Table(title="nodes", title_justify="left")
    for column in ("ID", "name", "health", "mode", "uptime [s]", "unique ID", "last seen [s]"):
        nodes.add_column(column)
    for row in monitor.rows():
        clash = row.node_id in monitor.clashes.clashes
        nodes.add_row(f"[red]{row.node_id}[/red]" if clash else str(row.node_id), escape(row.name), row.health,
                      row.mode, str(row.uptime_s), row.unique_id[:16], f"{row.last_seen_s:.1f}")
    rates = Table(title="messages (last 5 s)", title_justify="left")
    for column in ("from node", "data type", "rate [Hz]"):
        rates.add_column(column)
    for (source, name), rate in sorted(monitor.rates().items()):
        rates.add_row(str(source) if source else "anonymous", name, f"{rate:.1f}")
    grid.add_row(nodes)
    grid.add_row(rates)
    return grid


@can_app.command("monitor")
def monitor_command(
    interface: str = typer.Option(..., "--interface", help="python-can interface (socketcan, slcan, pcan, udp_multicast, ...)."),
    channel: str = typer.Option(..., "--channel", help="python-can channel (can0, /dev/ttyACM0, a multicast group, ...)."),
    bitrate: int = typer.Option(1_000_000, "--bitrate", min=1, help="Bit rate in bit/s (slcan, pcan)."),
    option: list[str] = typer.Option([], "--option", help="Extra can.Bus keyword: KEY=YAML_VALUE (e.g. port=43113)."),
    node_id: int = typer.Option(127, "--node-id", min=1, max=127, help="The monitor's node ID (asks GetNodeInfo)."),
    passive: bool = typer.Option(False, "--passive", help="Never transmit (no node ID, names stay unknown)."),
    listen_first: float = typer.Option(2.0, "--listen-first", callback=non_negative, help="Listen this long, sending nothing, first [s]."),
    duration: Optional[float] = typer.Option(None, "--duration", callback=non_negative, help="Stop after this many seconds (default: Ctrl-C)."),
) -> None:
    """A live table of the DroneCAN nodes on a bus and their message rates; node-ID clashes are reported."""
    from cosim.config.base import validate
    from links.dronecan.bus import CanBusConfig, open_bus
    from links.dronecan.monitor import watch_bus

    clashes: list[str] = []

    def clash(text: str) -> None:
        clashes.append(text)
        console.print(f"[red]error:[/red] {escape(text)}", highlight=False)

    try:
        config = validate(CanBusConfig, {"interface": interface, "channel": channel, "bitrate": bitrate,
                                         "options": bus_options_from_cli(option)}, "can monitor")
        bus = open_bus(config, source="can monitor")
    except PROJECT_ERRORS as exc:
        raise fail(exc) from None
    console.print(f"DroneCAN bus {escape(interface)}:{escape(channel)}: listening"
                  + ("" if passive else f" ({listen_first:g} s without sending, then as node {node_id})"), highlight=False)
    live = Live(console=console, auto_refresh=False) if console.is_terminal else None
    last = {}

    def refresh(monitor) -> None:
        last["monitor"] = monitor
        if live is not None:
            live.update(_tables(monitor), refresh=True)

    try:
        if live is not None:
            live.start()
        watch_bus(bus, None if passive else node_id, listen_first, duration, refresh, on_clash=clash)
    except KeyboardInterrupt:
        pass
    except PROJECT_ERRORS as exc:
        raise fail(exc) from None
    finally:
        if live is not None:
            live.stop()
        bus.shutdown()
    if live is None and "monitor" in last:
        console.print(_tables(last["monitor"]))
    raise typer.Exit(EXIT_CLASH if clashes else 0)
