"""HIL runtime: the one control loop paced to the wall clock against a thruster bus.

``cosim hil CONFIG.yaml`` (see :class:`~cosim.config.hil.HilConfig` and
``hil_configs/``) runs the scenario's controller every ``controller.dt`` of
wall time (:class:`~cosim.hil.pacing.WallClockPacer`) and sends its commands as
real frames:

* **in process** (``sil_virtual.yaml``): the bus is python-can ``virtual`` and
  the plant (:func:`~cosim.plant.open.open_plant` on the wall clock)
  runs in this process; a frame's arrival is its wall-clock time since the run
  start, so the controller's computation time acts on the plant.
* **remote plant** (``bus_udp_multicast.yaml``, ``socketcan_can0.yaml``): the
  commands go out on the configured bus and the state comes back over MAVLink
  (:class:`~cosim.plant.remote.RemotePlant`), from ``cosim esc-emulator``
  (spawned as a child process when ``emulator.spawn: true``, stopped at the
  end) or from a real vehicle's navigation.

Watchdog
--------
It stops the run, sends a zero-thrust RawCommand (MAVLink: MANUAL_CONTROL
neutral) for every vehicle and logs why, when: the controller misses
``runtime.max_consecutive_misses`` consecutive deadlines; the bus (or the
MAVLink link) raises an error; no vehicle state arrived for
``runtime.state_timeout_s``; the emulator child exits; or the process gets
SIGINT / SIGTERM. A normal end sends the zero command too.

Outputs (``--out``)
-------------------
``timeseries.parquet`` (the loop's record: states, tau, the allocator's
commands ``<v>.cmd1..4``, duals, step/latency times, deadline flags),
``metrics.json`` and, over a modem network, ``events.parquet`` (the run
session's one writer, :func:`~cosim.loop.session.write_run_records`, as for
``cosim run``), ``can.asc`` (or ``can.blf``; every frame sent and received by
the controller process, python-can format), ``telemetry.tlog`` (telemetry out,
when configured), ``vehicle_state.tlog`` (state in, remote plant),
``commands_<port>.tlog`` (MAVLink command path), ``esc_emulator.log`` (child's
output), ``hil.log`` (events, including the stop).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

from cosim.actuation.buses import WallFrames, open_can_writer
from cosim.clock import to_s
from cosim.config.hil import HilSettings
from cosim.config.scenario import ScenarioConfig
from cosim.config.spec import resolve_run
from cosim.errors import PROJECT_ERRORS, Interrupted
from cosim.hil.isolation import shared_resources
from cosim.hil.pacing import WallClockPacer, percentile
from cosim.hil.priority import set_priority
from cosim.loop.control_loop import ControlLoop, LoopOutcome, StepRecord, Watchdog
from cosim.loop.session import RunRecords, scenario_loop, write_run_records
from cosim.loop.shutdown import EXIT_SIGNAL, Shutdown
from cosim.loop.telemetry import telemetry_observer
from cosim.plant.open import ArduSubPlant, RemotePlant, WallClockSite, open_plant
from cosim.results.files import write_json_atomic
from links.errors import BusError

AUTOPILOT_HEARTBEAT_TIMEOUT_S = 3.0
"""An autopilot whose 1 Hz HEARTBEAT is silent this long is lost (three missed, as DroneCAN's offline timeout)."""
EXIT_OK = 0
EXIT_WATCHDOG = 3


class EventLog:
    """hil.log: timestamped text lines (flushed at once, so a killed run keeps them)."""

    def __init__(self, path: Path, echo=None) -> None:
        self._file = open(path, "a", buffering=1)  # noqa: SIM115 - closed in close()
        self._echo = echo
        self.lines: list[str] = []

    def __call__(self, text: str) -> None:
        line = f"{time.strftime('%H:%M:%S')} {text}"
        self.lines.append(text)
        self._file.write(line + "\n")
        if self._echo is not None:
            self._echo(text)

    def close(self) -> None:
        self._file.close()


def emulator_command(hil: HilSettings, cfg: ScenarioConfig, scenario_json: Path) -> list[str]:
    """The emulator's command line: ``cosim esc-emulator`` (DroneCAN) or ``cosim autopilot-emulator`` (MAVLink).

    ``cfg``: the scenario (its actuation; the autopilot emulator takes one connection per vehicle, in order).
    """
    act = cfg.actuation
    if act.mode == "mavlink":
        cmd = [sys.executable, "-m", "cosim.cli", "autopilot-emulator", "--scenario", str(scenario_json),
               "--step", str(hil.emulator.step_s)]
        for name in (v.name for v in cfg.vehicles):
            host, port = act.mavlink.autopilots[name].split(":")[1:]
            cmd += ["--connection", f"udpout:{'127.0.0.1' if host == '0.0.0.0' else host}:{port}"]
    else:
        bus = act.bus
        cmd = [sys.executable, "-m", "cosim.cli", "esc-emulator", "--interface", bus.interface, "--channel",
               str(bus.channel), "--bitrate", str(bus.bitrate), "--scenario", str(scenario_json),
               "--state-out", f"udpout:127.0.0.1:{hil.emulator.state_port}",
               "--step", str(hil.emulator.step_s), "--state-rate", str(hil.emulator.state_rate_hz)]
        for key, value in bus.options.items():
            cmd += ["--option", f"{key}={yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()}"]
        for flag, on in (("--status", act.esc_status), ("--dynamic-node-id", hil.emulator.dynamic_node_id),
                         ("--require-arming", hil.emulator.require_arming)):
            if on:
                cmd.append(flag)
    if hil.runtime.nice is not None:
        cmd += ["--nice", str(hil.runtime.nice)]
    if hil.runtime.realtime_priority is not None:
        cmd += ["--realtime-priority", str(hil.runtime.realtime_priority)]
    return cmd


class HilRun:
    """One HIL run (see the module docstring). Use :func:`run_hil`."""

    def __init__(self, hil: HilSettings, cfg: ScenarioConfig, out_dir: Path, fmu_paths: dict, echo=None,
                 shutdown: Shutdown | None = None) -> None:
        self.hil = hil
        self.cfg = cfg
        self.spec = resolve_run(cfg)
        self.out_dir = Path(out_dir)
        self.fmu_paths = fmu_paths
        self.echo = echo
        self.stop_reason: str | None = None
        self.watchdog_fired = False
        self.error: str | None = None
        self.shutdown = shutdown or Shutdown("flag")
        self.instance = 0
        self.zero_command_sent = False
        self.started = False
        self.child: subprocess.Popen | None = None
        self.child_name = "autopilot-emulator" if cfg.actuation.mode == "mavlink" else "esc-emulator"
        self.child_log_path = self.out_dir / f"{self.child_name.replace('-', '_')}.log"
        self.plant = None
        self.frames = WallFrames()
        self.can_writer = None
        self.observers: list = []
        self.events: EventLog | None = None
        self.session_start = time.perf_counter()

    # -- building everything before the first command -----------------------
    def _open(self) -> None:
        hil, cfg, out = self.hil, self.cfg, self.out_dir
        if cfg.actuation.mode == "dronecan":
            self.can_writer = open_can_writer(out / f"can.{hil.runtime.can_log}")
        if cfg.telemetry is not None:
            self.observers.append(telemetry_observer(self.spec, out / "telemetry.tlog",
                                                     on_failure=lambda text: self.events(f"telemetry send failed: {text}")))
        site = WallClockSite(self.frames, out, self.events, self.can_writer, hil.emulator.state_port)
        self.plant = open_plant(cfg, self.fmu_paths, site)

    def _spawn(self) -> None:
        scenario_json = self.out_dir / "scenario.json"
        write_json_atomic(scenario_json, self.cfg.model_dump(mode="json"))
        cmd = emulator_command(self.hil, self.cfg, scenario_json)
        log_file = open(self.child_log_path, "wb")  # noqa: SIM115 - handed to the child
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        self.child = subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        log_file.close()
        self.events(f"spawned {self.child_name} pid {self.child.pid}: {' '.join(cmd[2:])}")

    def _wait_first_state(self) -> None:
        receiver = self.plant.receiver
        deadline = time.monotonic() + self.hil.emulator.startup_timeout_s
        while not receiver.complete():
            self._check_start("sending a vehicle state")
            if time.monotonic() > deadline:
                raise BusError(f"no vehicle state (MAVLink LOCAL_POSITION_NED + ATTITUDE) on "
                               f"{receiver.endpoint.connection_string} within {self.hil.emulator.startup_timeout_s} s")
            self.plant.controller_side.poll()
            receiver.poll(0.05)

    def _check_start(self, before: str) -> None:
        """While starting: a signal, or the emulator child gone, ends the start (nothing was sent)."""
        if self.shutdown.requested:
            raise Interrupted(f"{self.shutdown.first_signal} received before {before}")
        if self.child is not None and self.child.poll() is not None:
            raise BusError(f"{self.child_name} exited with code {self.child.returncode} before {before}; "
                           f"see {self.child_log_path}:\n{self._child_tail()}")

    def _bring_nodes_up(self) -> None:
        """DroneCAN: listen for ``runtime.bus_check_s`` sending nothing, go live, then wait for every ESC node.

        Raises
        ------
        BusError
            A node-ID clash or one of our IDs in use (nothing sent), or an ESC
            node that never sent NodeStatus (no command sent).
        """
        controller = self.plant.controller_side
        nodes = controller.nodes
        listen_until = time.monotonic() + self.hil.runtime.bus_check_s
        while time.monotonic() < listen_until:
            controller.poll()
            time.sleep(0.01)
        controller.go_live()
        timeout = self.hil.emulator.startup_timeout_s
        deadline = time.monotonic() + timeout
        missing = list(nodes.layout)
        while missing:
            self._check_start("its ESC nodes came up")
            controller.poll()
            missing = [b for b in nodes.layout if nodes.esc_silent_for(b) is None]
            if missing and time.monotonic() > deadline:
                b = missing[0]
                hint = ("; an ESC waiting for a dynamic node ID needs actuation.node_id_allocation: true"
                        if not nodes.node_id_allocation else "")
                raise BusError(f"ESC node {b.esc_node_id} ({b.vehicle}) sent no NodeStatus within {timeout} s after the "
                               f"controller nodes went live{hint}")
            time.sleep(0.01)
        seen = ", ".join(f"{r.node_id} {r.name}" for monitor in nodes.monitors.values() for r in monitor.rows())
        self.events(f"DroneCAN: controller nodes {', '.join(str(b.controller_node_id) for b in nodes.layout)} live; "
                    f"nodes on the bus: {seen}")

    def _child_tail(self) -> str:
        try:
            return "\n".join(Path(self.child_log_path).read_text(errors="replace").splitlines()[-10:])
        except OSError:
            return ""

    # -- the watchdog's rules -----------------------------------------------
    def _watchdog(self, pacer: WallClockPacer) -> Watchdog:
        runtime = self.hil.runtime
        period_ms = self.cfg.controller.dt * 1e3

        def signalled(k: int, t_ns: int) -> str | None:
            return None if not self.shutdown.requested else f"received {self.shutdown.first_signal}"

        def child_exited(k: int, t_ns: int) -> str | None:
            if self.child is None or self.child.poll() is None:
                return None
            code = self.child.returncode
            how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
            return f"{self.child_name} (pid {self.child.pid}) {how} at t = {to_s(t_ns):.2f} s"

        def state_silent(k: int, t_ns: int) -> str | None:
            age = time.monotonic() - (self.plant.receiver.last_rx or pacer.t0)
            if age <= runtime.state_timeout_s:
                return None
            return (f"no vehicle state for {age:.2f} s (> runtime.state_timeout_s = {runtime.state_timeout_s} s) "
                    f"at t = {to_s(t_ns):.2f} s")

        def deadlines_missed(record: StepRecord) -> str | None:
            if pacer.consecutive_misses < runtime.max_consecutive_misses:
                return None
            return (f"controller missed {pacer.consecutive_misses} consecutive deadlines of {period_ms:.0f} ms "
                    f"(runtime.max_consecutive_misses = {runtime.max_consecutive_misses}) at t = {to_s(record.t_ns):.2f} s")

        before = [signalled]
        if isinstance(self.plant, ArduSubPlant):
            before += [child_exited, self._autopilot_rule()]
        if isinstance(self.plant, RemotePlant):
            before += [child_exited, state_silent]
            if getattr(self.plant.controller_side, "nodes", None) is not None:
                before.append(self._esc_silent_rule(pacer))
        return Watchdog(before=before, after=[deadlines_missed])

    def _autopilot_rule(self):
        """Watchdog rule (ArduSub): an autopilot that disarmed itself, or whose HEARTBEAT or state went silent."""
        runtime, plant = self.hil.runtime, self.plant

        def autopilot_lost(k: int, t_ns: int) -> str | None:
            at = f"at t = {to_s(t_ns):.2f} s"
            for name, link in plant.links.items():
                if not link.armed:
                    said = f" (it said {link.status_texts[-1]!r})" if link.status_texts else ""
                    return f"{name}: the autopilot disarmed{said} {at}"
                heartbeat_age, state_age = plant.silent_for(name)
                if heartbeat_age is not None and heartbeat_age > AUTOPILOT_HEARTBEAT_TIMEOUT_S:
                    return f"{name}: no HEARTBEAT from the autopilot for {heartbeat_age:.2f} s {at}"
                if state_age is not None and state_age > runtime.state_timeout_s:
                    return (f"{name}: no LOCAL_POSITION_NED from the autopilot for {state_age:.2f} s "
                            f"(> runtime.state_timeout_s = {runtime.state_timeout_s} s) {at}")
            return None

        return autopilot_lost

    def _esc_silent_rule(self, pacer: WallClockPacer):
        """Watchdog rule: an ESC node whose NodeStatus, or (``actuation.esc_status``) esc.Status, is silent too long."""
        timeout = self.hil.runtime.esc_timeout_s
        controller = self.plant.controller_side
        watch_status = self.cfg.actuation.esc_status

        def esc_silent(k: int, t_ns: int) -> str | None:
            for b in controller.nodes.layout:
                ages = {"NodeStatus": controller.nodes.esc_silent_for(b)}
                if watch_status and k > 0:  # esc.Status answers commands: watched from the first one on
                    seen = controller.status_monitor.silent_for(b.esc_node_id)
                    ages["esc.Status"] = seen if seen is not None else time.monotonic() - pacer.t0
                for what, age in ages.items():
                    if age is not None and age > timeout:
                        return (f"ESC node {b.esc_node_id} ({b.vehicle}): no {what} for {age:.3f} s "
                                f"(> runtime.esc_timeout_s = {timeout} s) at t = {to_s(t_ns):.2f} s")
            return None

        return esc_silent

    # -- the run ----------------------------------------------------------------
    def _stop(self, reason: str, watchdog: bool) -> None:
        if self.stop_reason is None:
            self.stop_reason = reason
            self.watchdog_fired = watchdog
            self.events(("WATCHDOG: " if watchdog else "stop: ") + reason)

    def _start(self) -> ControlLoop:
        """Everything before the first command: priority, plant and bus, emulator, first state, warm-up."""
        hil = self.hil
        set_priority(hil.runtime.nice, self.events, hil.runtime.realtime_priority)
        self._open()
        pacer = WallClockPacer(self.cfg.controller.dt, lambda: self.shutdown.requested,
                               on_start=lambda: setattr(self.frames, "epoch_s", time.time()))
        loop = scenario_loop(self.spec, self.plant, pacer=pacer, watchdog=self._watchdog(pacer), observers=self.observers)
        # The solvers compile first (gcc: up to minutes on a cold cache), before any peer is started or awaited:
        # no start-up timeout, bus check or silence rule may count the compilation as a silent node.
        loop.controller.ready()
        if hil.emulator.spawn:
            self._spawn()
        if isinstance(self.plant, ArduSubPlant):
            m = self.cfg.actuation.mavlink
            self.plant.start(hil.emulator.startup_timeout_s if hil.emulator.spawn else m.heartbeat_timeout_s)
            self.events(f"every autopilot in MANUAL and armed; running {self.cfg.control_steps()} steps of "
                        f"{self.cfg.controller.dt * 1e3:.0f} ms")
        if isinstance(self.plant, RemotePlant):
            self._wait_first_state()
            if getattr(self.plant.controller_side, "nodes", None) is not None:
                self._bring_nodes_up()
            self.events(f"first vehicle state received; running {self.cfg.control_steps()} steps of "
                        f"{self.cfg.controller.dt * 1e3:.0f} ms")
        self._warm_up(loop)
        return loop

    def _warm_up(self, loop: ControlLoop) -> None:
        """One control computation on the initial state before the clock starts (nothing is sent).

        The first solve of a run is the slowest (no warm start); a real vehicle
        would do it before arming. The controller then starts warm-started from it.
        Over a modem network it is skipped (see below); the compilation was done before the start (:meth:`_start`).
        """
        if loop.controller.transport.keeps_time:
            # A modem network's clock starts at the first step: a warm-up exchange would be
            # messages sent before t = 0, which the network (rightly) refuses to take back.
            self.events("warm-up control step skipped: the negotiation runs over a modem network")
            return
        start = time.perf_counter()
        loop.controller.control(0, 0, self.plant.states())
        self.events(f"warm-up control step: {1e3 * (time.perf_counter() - start):.0f} ms (not sent)")

    def _ended(self, outcome: LoopOutcome) -> None:
        """Why the loop ended, as a stop reason (and the watchdog's verdict)."""
        if outcome.stop_reason is not None:
            self._stop(outcome.stop_reason, watchdog=True)
        elif outcome.exception is not None:
            t = f"t = {to_s(outcome.failed_at_ns):.2f} s"
            if isinstance(outcome.exception, BusError):
                self._stop(f"bus error at {t}: {outcome.exception}", watchdog=True)
            else:
                self.error = str(outcome.exception)
                self._stop(f"plant failed at {t}: {outcome.exception}", watchdog=True)
        elif outcome.completed:
            self._stop(f"completed {outcome.planned} steps ({self.cfg.duration_s:g} s)", watchdog=False)
        else:
            self._stop("interrupted", watchdog=True)

    def run(self) -> dict:
        """Start, run the loop, stop (zero thrust first), write everything.

        SIGINT and SIGTERM are this run's from the first line to the last
        write (:class:`~cosim.loop.shutdown.Shutdown` in ``flag`` mode): the
        first ends the loop before its next step, later ones never interrupt
        the stop or the writing.
        """
        self.session_start = time.perf_counter()
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.events = EventLog(self.out_dir / "hil.log", self.echo)
        if self.instance:
            self.events(f"instance {self.instance}: {', '.join(shared_resources(self.hil, self.cfg)) or 'no shared resource'}")
        with self.shutdown:
            loop = None
            try:
                try:
                    loop = self._start()
                except PROJECT_ERRORS as exc:
                    self.error = str(exc)
                    self._stop(f"could not start: {exc}", watchdog=False)
                    raise
                self.started = True
                self._ended(loop.run(self.cfg.control_steps()))
            finally:
                if self.stop_reason is None:
                    self._stop("interrupted", watchdog=True)
                self._send_zero()
                child_code = self._stop_child()
                plant_metrics = self._close()
            metrics = self._finish(loop, plant_metrics, child_code)
            self.shutdown.data_safe()
            return metrics

    # -- stopping -------------------------------------------------------------
    def _send_zero(self) -> None:
        if self.plant is None or not self.started:
            return
        try:
            self.plant.stop(self.watchdog_fired)
            self.zero_command_sent = True
            what = "MANUAL_CONTROL neutral" if self.cfg.actuation.mode == "mavlink" else "zero-thrust RawCommand"
            if isinstance(self.plant, ArduSubPlant):
                what += " and disarm"
            self.events(f"{what} sent to every vehicle")
        except (*PROJECT_ERRORS, OSError) as error:
            self.events(f"zero command could not be sent: {error}")

    def _stop_child(self) -> int | None:
        if self.child is None:
            return None
        if self.child.poll() is None:
            self.child.terminate()
            try:
                self.child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.child.kill()
                self.child.wait(timeout=5)
            self.events(f"{self.child_name} stopped (exit code {self.child.returncode})")
        return self.child.returncode

    def _close(self) -> dict:
        """Close the plant, the observers and the CAN log; the plant's counters."""
        metrics = {}
        if self.plant is not None:
            metrics = self.plant.metrics()
            self.plant.close()
        for observer in self.observers:
            observer.close()
        if self.can_writer is not None:
            self.can_writer.stop()
        return metrics

    def _finish(self, loop: ControlLoop | None, plant_metrics: dict, child_code: int | None) -> dict:
        """Every record, through the run session's one writer, with HIL's own fields."""
        cfg = self.cfg
        rows = loop.recorder.rows if loop is not None else 0
        status = "ok" if not self.watchdog_fired and self.error is None else "stopped"
        metrics = write_run_records(RunRecords(cfg, self.out_dir, loop, status, self.error),
                                    self._hil_fields(loop, rows, plant_metrics, child_code),
                                    session_start=self.session_start)[0]
        misses = metrics.get("deadline_misses", 0)
        self.events(f"wrote {self.out_dir / 'metrics.json'} ({rows} steps, {misses} deadline misses)")
        self.events.close()
        return metrics

    def _hil_fields(self, loop: ControlLoop | None, rows: int, plant_metrics: dict, child_code: int | None) -> dict:
        """What a HIL run records beside the common fields: mode, stop, pacing, the bus, the plant's counters, logs."""
        cfg = self.cfg
        fields: dict = {
            "mode": "hil",
            "stop_reason": self.stop_reason,
            "watchdog_fired": self.watchdog_fired,
            "zero_command_sent": self.zero_command_sent,
            "steps_planned": cfg.control_steps(),
            "instance": self.instance,
            "steps": rows,
        }
        if loop is not None:
            fields.update(loop.pacer.metrics(rows))
            fields["step_ms_p99"] = percentile([1e3 * s for s in loop.recorder.step_times_s], 99)
        fields["required_on_time_fraction"] = self.hil.runtime.required_on_time_fraction
        fields["controller"] = {"mode": cfg.controller.mode, "backend": cfg.controller.backend, "N": cfg.controller.N,
                                "L": cfg.controller.L}
        fields["actuation_mode"] = cfg.actuation.mode
        fields["bus"] = cfg.actuation.bus.model_dump(mode="json") if cfg.actuation.mode == "dronecan" else None
        fields.update(plant_metrics)
        if self.child is not None:
            fields["emulator_exit_code"] = child_code
        fields["logs"] = self._logs()
        return fields

    def _logs(self) -> dict:
        logs: dict = {"hil_log": "hil.log"}
        for key, name in (("can_log", f"can.{self.hil.runtime.can_log}"), ("telemetry_tlog", "telemetry.tlog"),
                          ("state_tlog", "vehicle_state.tlog"), ("emulator_log", self.child_log_path.name)):
            if (self.out_dir / name).exists():
                logs[key] = name
        commands = sorted(p.name for p in self.out_dir.glob("commands_*.tlog"))
        if commands:
            logs["command_tlogs"] = commands
        return logs


def run_hil(hil: HilSettings, cfg: ScenarioConfig, out_dir: Path, fmu_paths: dict, echo=None, instance: int = 0,
            shutdown: Shutdown | None = None) -> dict:
    """Run one HIL session; returns the metrics (also in ``out_dir/metrics.json``).

    ``instance``: which of this machine's instances the configs were moved to
    (:mod:`cosim.hil.isolation`), logged and recorded. ``shutdown``: a ``flag``-mode
    :class:`~cosim.loop.shutdown.Shutdown` the caller holds past the run (so a signal
    after the records are written is counted, not fatal); default the run's own.
    """
    run = HilRun(hil, cfg, out_dir, fmu_paths, echo, shutdown)
    run.instance = instance
    return run.run()


def exit_code(metrics: dict) -> int:
    """0 for a completed run, 130 after SIGINT/SIGTERM, 3 after any other watchdog stop."""
    reason = metrics.get("stop_reason") or ""
    if reason.startswith("received SIG"):
        return EXIT_SIGNAL
    return EXIT_WATCHDOG if metrics.get("watchdog_fired") or metrics.get("error") else EXIT_OK
