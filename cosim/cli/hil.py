"""``cosim hil``, ``cosim esc-emulator`` and ``cosim autopilot-emulator`` (thruster bus, autopilots, real-time runtime).

The library is imported inside each command, so that ``cosim --help`` and the
light commands do not pay for casadi, python-can and dronecan (about 0.8 s of
imports, measured with ``python -X importtime``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape

from cosim.config.base import folder_slug
from cosim.config.yaml_reader import load_yaml
from cosim.console import SafeConsole, fail, positive, within
from cosim.errors import PROJECT_ERRORS, ConfigError, Interrupted

console = SafeConsole(stderr=True)


def _instance(value: str) -> int | str:
    if value == "auto":
        return value
    try:
        return int(value)
    except ValueError:
        raise typer.BadParameter(f"{value!r}: a number >= 0 or 'auto'", param_hint="--instance") from None


def hil_command(
    config: Path = typer.Argument(..., help="A HIL config YAML (see hil_configs/)."),
    duration: Optional[float] = typer.Option(None, "--duration", callback=positive, help="Wall-clock seconds to run (overrides the config)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Output folder (default results/hil-<config>-<run id>)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace a previous run's files in --out."),
    instance: str = typer.Option("0", "--instance",
                                 help="Run beside other runs on this machine: K moves the multicast port and state port "
                                      "by K (node IDs by 16 K on a real CAN interface); auto takes the first free K."),
) -> None:
    """Run the control loop paced to the wall clock against a thruster bus.

    Exit code 0: completed; 3: stopped by the watchdog (deadlines, bus error,
    lost vehicle state, a silent ESC node, an autopilot that disarmed or went
    silent, emulator exit); 130: SIGINT/SIGTERM; 2: bad config, or the
    bus/endpoint/autopilot could not be opened or started (no command was sent).
    """
    from cosim.config.hil import load_hil_config
    from cosim.hil.isolation import claim_instance
    from cosim.hil.runtime import EXIT_SIGNAL, run_hil
    from cosim.loop.shutdown import Shutdown
    from cosim.plant.shipped import locate_fmus
    from cosim.results.files import OutputFolder

    try:
        hil, cfg = load_hil_config(config, duration)
        fmus = locate_fmus(cfg.plant.fmi_version)
        hil, cfg, claim, k = claim_instance(hil, cfg, _instance(instance))
    except PROJECT_ERRORS as exc:
        raise fail(exc) from None
    out_dir = out or Path("results") / f"hil-{folder_slug(config.stem, 'hil')}-{cfg.run_id()}"
    bus = cfg.actuation.bus
    where = f"{bus.interface}:{bus.channel}" if cfg.actuation.mode == "dronecan" else "MAVLink MANUAL_CONTROL"
    console.print(f"HIL [bold]{escape(config.name)}[/bold]: scenario {cfg.name}, {cfg.controller.mode} "
                  f"(backend {cfg.controller.backend}, N={cfg.controller.N}), {cfg.duration_s:g} s on {escape(where)} "
                  f"(instance {k}) -> {out_dir}", highlight=False)
    # One Shutdown from the run to the exit: a signal after the records are written (the second
    # Ctrl-C of an impatient user) is counted, never the death of the process that holds exit code 130.
    with Shutdown("flag") as shutdown:
        try:
            with claim, OutputFolder(out_dir, overwrite, kind="hil", run_id=cfg.run_id()):
                metrics = run_hil(hil, cfg, out_dir, fmus, echo=lambda text: console.print(escape(text), highlight=False),
                                  instance=k, shutdown=shutdown)
        except Interrupted as exc:
            raise fail(exc, EXIT_SIGNAL) from None
        except PROJECT_ERRORS as exc:
            raise fail(exc) from None
        _print_hil_outcome(metrics, out_dir)


def _print_hil_outcome(metrics: dict, out_dir: Path) -> None:
    """The summary line, and the exit status: 0 completed, 130 after a signal, 3 after a watchdog stop."""
    from cosim.hil.runtime import exit_code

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


def bus_options_from_cli(items: list[str]) -> dict:
    """``--option KEY=YAML_VALUE`` items as extra ``can.Bus`` keywords."""
    options = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--option {item!r}: expected KEY=VALUE")
        key, value = item.split("=", 1)
        options[key.strip()] = load_yaml(value, f"--option {key.strip()}")
    return options


def esc_emulator_command(
    interface: str = typer.Option(..., "--interface", help="python-can interface (udp_multicast, socketcan, virtual, ...)."),
    channel: str = typer.Option(..., "--channel", help="python-can channel (multicast group, can0, ...)."),
    bitrate: int = typer.Option(1_000_000, "--bitrate", min=1, help="Bit rate [bit/s] (slcan, pcan)."),
    option: list[str] = typer.Option([], "--option", help="Extra can.Bus keyword: KEY=YAML_VALUE (e.g. port=43113)."),
    scenario: str = typer.Option("docking", "--scenario", help="Scenario (name or path) for vehicle parameters and x0."),
    set_: list[str] = typer.Option([], "--set", help="Scenario override dotted.path=VALUE (repeatable)."),
    state_out: str = typer.Option("udpout:127.0.0.1:14570", "--state-out", help="mavutil connection string for the vehicle state."),
    step: float = typer.Option(0.005, "--step", callback=positive, help="Real-time plant step [s]."),
    state_rate: float = typer.Option(100.0, "--state-rate", callback=positive, help="LOCAL_POSITION_NED + ATTITUDE rate [Hz]."),
    status: bool = typer.Option(False, "--status", help="Answer RawCommand with esc.Status."),
    duration: Optional[float] = typer.Option(None, "--duration", callback=positive, help="Stop after this many seconds (default: until SIGTERM)."),
    nice: Optional[int] = typer.Option(None, "--nice", min=-20, max=19, help="Nice value of this process (negative needs CAP_SYS_NICE)."),
    realtime_priority: Optional[int] = typer.Option(None, "--realtime-priority", min=1, max=99, help="SCHED_FIFO priority 1..99 (needs CAP_SYS_NICE)."),
    command_timeout: float = typer.Option(0.5, "--command-timeout", callback=positive, help="ESC failsafe: zero thrust after this long without RawCommand [s]."),
    dynamic_node_id: bool = typer.Option(False, "--dynamic-node-id", help="ESC nodes start anonymous and request esc_node_id + k by dynamic allocation."),
    require_arming: bool = typer.Option(False, "--require-arming", help="No thrust until the controller node's ArmingStatus says FULLY_ARMED."),
) -> None:
    """Act as the ESCs plus plant on a CAN bus, in a separate process."""
    from cosim.config.base import validate
    from cosim.config.scenario import load_scenario
    from cosim.hil.priority import set_priority
    from cosim.plant.esc_emulator import (
        EmulatorOptions,
        install_stop_handlers,
        run_emulator,
    )
    from cosim.plant.shipped import locate_fmus
    from links.dronecan.bus import CanBusConfig

    should_stop = install_stop_handlers()
    set_priority(nice, lambda text: console.print(f"esc-emulator: {escape(text)}", highlight=False), realtime_priority)
    try:
        bus = validate(CanBusConfig, {"interface": interface, "channel": channel, "bitrate": bitrate,
                                      "options": bus_options_from_cli(option)}, "esc-emulator")
        cfg = load_scenario(scenario, list(set_) + (["actuation.esc_status=true"] if status else []))
        fmus = locate_fmus(cfg.plant.fmi_version)
        options = EmulatorOptions(state_out, step, state_rate, duration, command_timeout, dynamic_node_id, require_arming)
        run_emulator(cfg, fmus, bus, options, should_stop)
    except PROJECT_ERRORS as exc:
        raise fail(exc) from None


def autopilot_emulator_command(
    connection: list[str] = typer.Option(..., "--connection", help="Per vehicle in scenario order: its MAVLink connection (e.g. udpout:127.0.0.1:14551)."),
    scenario: str = typer.Option("docking", "--scenario", help="Scenario (name or path) for vehicle parameters and x0."),
    set_: list[str] = typer.Option([], "--set", help="Scenario override dotted.path=VALUE (repeatable)."),
    step: float = typer.Option(0.005, "--step", callback=positive, help="Real-time plant step [s]."),
    duration: Optional[float] = typer.Option(None, "--duration", callback=positive, help="Stop after this many seconds (default: until SIGTERM)."),
    fs_pilot_input: int = typer.Option(2, "--fs-pilot-input", min=0, max=2, help="ArduSub FS_PILOT_INPUT: 0 disabled, 1 warn, 2 disarm."),
    fs_pilot_timeout: float = typer.Option(3.0, "--fs-pilot-timeout", callback=within(0.1, 3.0), help="ArduSub FS_PILOT_TIMEOUT (0.1-3 s)."),
    fs_gcs_enable: int = typer.Option(2, "--fs-gcs-enable", min=0, max=2, help="ArduSub FS_GCS_ENABLE: 0 disabled, 1 warn, 2 disarm."),
    initial_mode: int = typer.Option(0, "--initial-mode", min=0, help="ArduSub mode number at start (0 STABILIZE, 19 MANUAL)."),
    nice: Optional[int] = typer.Option(None, "--nice", min=-20, max=19, help="Nice value of this process (negative needs CAP_SYS_NICE)."),
    realtime_priority: Optional[int] = typer.Option(None, "--realtime-priority", min=1, max=99, help="SCHED_FIFO priority 1..99 (needs CAP_SYS_NICE)."),
) -> None:
    """Emulate ArduSub autopilots (not ArduSub: the MAVLink behaviour cosim hil relies on) plus their plant."""
    from cosim.config.scenario import load_scenario
    from cosim.hil.priority import set_priority
    from cosim.plant.autopilot_emulator import (
        AutopilotEmulatorOptions,
        run_autopilot_emulator,
    )
    from cosim.plant.esc_emulator import install_stop_handlers
    from cosim.plant.shipped import locate_fmus
    from links.mavlink.ardusub import ArduSubParameters

    should_stop = install_stop_handlers()
    set_priority(nice, lambda text: console.print(f"autopilot-emulator: {escape(text)}", highlight=False), realtime_priority)
    try:
        cfg = load_scenario(scenario, list(set_))
        fmus = locate_fmus(cfg.plant.fmi_version)
        parameters = ArduSubParameters(fs_pilot_input=fs_pilot_input, fs_pilot_timeout_s=fs_pilot_timeout,
                                       fs_gcs_enable=fs_gcs_enable, initial_mode=initial_mode).check()
        run_autopilot_emulator(cfg, fmus, connection, AutopilotEmulatorOptions(step, duration, parameters), should_stop)
    except PROJECT_ERRORS as exc:
        raise fail(exc) from None
