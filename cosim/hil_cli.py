"""``cosim hil`` and ``cosim esc-emulator`` (thruster bus and real-time runtime)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape

console = Console(stderr=True)


def hil_command(
    config: Path = typer.Argument(..., help="A HIL config YAML (see hil_configs/)."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Wall-clock seconds to run (overrides the config)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Output folder (default results/hil-<config>-<run id>)."),
) -> None:
    """Run the control loop paced to the wall clock against a thruster bus.

    Exit code 0: completed; 3: stopped by the watchdog (deadlines, bus error,
    lost vehicle state, emulator exit); 130: SIGINT/SIGTERM; 2: bad config or
    the bus/endpoint could not be opened (nothing was sent).
    """
    from cosim.errors import CosimError
    from cosim.hil import exit_code, load_hil_config, run_hil
    from cosim.plant import locate_fmus

    try:
        hil, cfg = load_hil_config(config, duration)
        fmus = locate_fmus(cfg.plant.fmi_version)
    except CosimError as exc:
        console.print(f"[red]error:[/red] {escape(str(exc))}", highlight=False)
        raise typer.Exit(2) from None
    out_dir = out or Path("results") / f"hil-{config.stem}-{cfg.run_id()}"
    bus = cfg.actuation.bus
    where = f"{bus.interface}:{bus.channel}" if cfg.actuation.mode == "dronecan" else "MAVLink MANUAL_CONTROL"
    console.print(f"HIL [bold]{escape(config.name)}[/bold]: scenario {cfg.name}, {cfg.controller.mode} "
                  f"(backend {cfg.controller.backend}, N={cfg.controller.N}), {cfg.duration_s:g} s on {escape(where)} -> {out_dir}",
                  highlight=False)
    try:
        metrics = run_hil(hil, cfg, out_dir, fmus, echo=lambda text: console.print(escape(text), highlight=False))
    except CosimError as exc:
        console.print(f"[red]error:[/red] {escape(str(exc))}", highlight=False)
        raise typer.Exit(2) from None
    on_time = metrics.get("on_time_fraction")
    console.print(
        f"steps {metrics['steps']}/{metrics['steps_planned']}, deadline misses {metrics['deadline_misses']}"
        + (f" ({100 * on_time:.1f}% on time)" if on_time is not None else "")
        + f", period jitter p99 {metrics.get('period_jitter_ms_p99') or 0:.2f} ms, frames sent {metrics.get('frames_sent', 0)}",
        highlight=False,
    )
    code = exit_code(metrics)
    if code:
        console.print(f"[red]stopped:[/red] {escape(str(metrics.get('stop_reason')))}; logs intact in {out_dir}", highlight=False)
    raise typer.Exit(code)


def esc_emulator_command(
    interface: str = typer.Option(..., "--interface", help="python-can interface (udp_multicast, socketcan, virtual, ...)."),
    channel: str = typer.Option(..., "--channel", help="python-can channel (multicast group, can0, ...)."),
    bitrate: int = typer.Option(1_000_000, "--bitrate", help="Bit rate [bit/s] (slcan, pcan)."),
    option: list[str] = typer.Option([], "--option", help="Extra can.Bus keyword: KEY=YAML_VALUE (e.g. port=43113)."),
    scenario: str = typer.Option("docking", "--scenario", help="Scenario (name or path) for vehicle parameters and x0."),
    set_: list[str] = typer.Option([], "--set", help="Scenario override dotted.path=VALUE (repeatable)."),
    state_out: str = typer.Option("udpout:127.0.0.1:14570", "--state-out", help="mavutil connection string for the vehicle state."),
    step: float = typer.Option(0.005, "--step", help="Real-time plant step [s]."),
    state_rate: float = typer.Option(100.0, "--state-rate", help="LOCAL_POSITION_NED + ATTITUDE rate [Hz]."),
    status: bool = typer.Option(False, "--status", help="Answer RawCommand with esc.Status."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Stop after this many seconds (default: until SIGTERM)."),
    nice: Optional[int] = typer.Option(None, "--nice", help="Nice value of this process (negative needs CAP_SYS_NICE)."),
    realtime_priority: Optional[int] = typer.Option(None, "--realtime-priority", help="SCHED_FIFO priority 1..99 (needs CAP_SYS_NICE)."),
    command_timeout: float = typer.Option(0.5, "--command-timeout", help="ESC failsafe: zero thrust after this long without RawCommand [s]."),
) -> None:
    """Act as the ESCs plus plant on a CAN bus, in a separate process."""
    import yaml

    from cosim.config import load_scenario
    from cosim.errors import CosimError
    from cosim.esc_emulator import install_stop_handlers, run_emulator
    from cosim.hil_config import BusSection
    from cosim.plant import locate_fmus

    should_stop = install_stop_handlers()
    from cosim.hil import set_priority

    set_priority(nice, lambda text: console.print(f"esc-emulator: {escape(text)}", highlight=False), realtime_priority)
    try:
        options = {}
        for item in option:
            if "=" not in item:
                raise typer.BadParameter(f"--option {item!r}: expected KEY=VALUE")
            key, value = item.split("=", 1)
            options[key.strip()] = yaml.safe_load(value)
        overrides = list(set_) + (["actuation.esc_status=true"] if status else [])
        cfg = load_scenario(scenario, overrides)
        from pydantic import ValidationError

        try:
            bus = BusSection(interface=interface, channel=channel, bitrate=bitrate, options=options)
        except ValidationError as exc:
            from cosim.config import format_validation_error

            raise CosimError(format_validation_error(exc, "esc-emulator")) from None
        fmus = locate_fmus(cfg.plant.fmi_version)
        run_emulator(cfg, fmus, bus, state_out, step, state_rate, duration, should_stop, command_timeout)
    except CosimError as exc:
        console.print(f"[red]error:[/red] {escape(str(exc))}", highlight=False)
        raise typer.Exit(2) from None
