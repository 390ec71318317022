"""HIL runtime: the control loop paced to the wall clock against a thruster bus.

``cosim hil CONFIG.yaml`` (see :class:`~cosim.config.hil.HilConfig` and
``hil_configs/``) runs the scenario's controller every ``controller.dt`` of
wall time and sends its commands as real frames:

* **in process** (``sil_virtual.yaml``): the bus is python-can ``virtual`` and
  the plant (:class:`~cosim.sim.plant.ThrusterPlant` with ``clock="wall"``) runs in
  this process; a frame's arrival is its wall-clock time since the run start,
  so the controller's computation time acts on the plant.
* **remote plant** (``bus_udp_multicast.yaml``, ``socketcan_can0.yaml``): the
  commands go out on the configured bus; the vehicle state comes back as MAVLink
  ``LOCAL_POSITION_NED`` + ``ATTITUDE`` on ``udpin:127.0.0.1:<emulator.state_port>``
  from ``cosim esc-emulator`` (spawned as a child process when
  ``emulator.spawn: true``, stopped at the end) or from a real vehicle's
  navigation.

Deadlines
---------
Step ``k`` is released at ``t0 + k dt`` and is *on time* if its commands were
on the bus before the next release ``t0 + (k+1) dt``; otherwise it is a
deadline miss (the next step then starts at once; the release grid does not
move). Reported: ``deadline_misses``, ``on_time_fraction``,
``period_jitter_ms_p50/p99`` (``|period between consecutive command sends - dt|``),
``latency_ms_p50/p99`` (release to send), ``step_ms_p50/p99`` (controller wall
time).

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
``timeseries.parquet`` (one row per control step: states, tau, the allocator's
commands ``<v>.cmd1..4``, step/latency times, deadline flags),
``metrics.json``, ``can.asc`` (or ``can.blf``; every frame sent and received by
the controller process, python-can format), ``telemetry.tlog`` (telemetry out,
when configured), ``vehicle_state.tlog`` (state in, remote plant),
``commands.tlog`` (MAVLink command path), ``esc_emulator.log`` (child's
stderr), ``hil.log`` (events, including the stop).
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from controllers.model import INPUT_NAMES, STATE_NAMES
from cosim.clock import to_ns, to_s
from cosim.config.scenario import ScenarioConfig
from cosim.errors import PROJECT_ERRORS
from links.errors import BusError
from cosim.config.hil import HilConfig
from cosim.results.files import columns_to_table, write_json_atomic, write_parquet_atomic
from cosim.hil.priority import set_priority
from cosim.loop.telemetry import TelemetryObserver

MIN_POLL_S = 0.001
EXIT_OK = 0
EXIT_WATCHDOG = 3
EXIT_SIGNAL = 130


# ------------------------------------------------------------------ helpers
class _Events:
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


def _percentile(values, q) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


class _StateReceiver:
    """Vehicle states from MAVLink LOCAL_POSITION_NED + ATTITUDE (system id k + 1 = vehicle k).

    A background thread blocks on the socket (releasing the GIL) and keeps the
    newest message of each kind, so a control step only takes a snapshot and
    never waits on the socket.
    """

    def __init__(self, connection: str, names: list[str], tlog_path: Path) -> None:
        import threading

        from links.mavlink.endpoint import MavlinkEndpoint

        self.names = names
        self.endpoint = MavlinkEndpoint(connection, source_system=250, tlog_path=tlog_path)
        self._pos: dict[int, object] = {}
        self._att: dict[int, object] = {}
        self.last_rx: float | None = None
        self.received = 0
        self.error: str | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavlink-state", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                message = self.endpoint.recv(["LOCAL_POSITION_NED", "ATTITUDE"], timeout_s=0.05)
            except BusError as exc:
                self.error = str(exc)
                return
            if message is None:
                continue
            system = message.get_srcSystem()
            with self._lock:
                (self._pos if message.get_type() == "LOCAL_POSITION_NED" else self._att)[system] = message
                self.last_rx = time.monotonic()
                self.received += 1

    def poll(self, timeout_s: float = 0.0) -> None:
        """Wait up to ``timeout_s`` (the thread does the receiving)."""
        if timeout_s > 0:
            time.sleep(timeout_s)
        if self.error is not None:
            raise BusError(f"vehicle state link: {self.error}")

    def complete(self) -> bool:
        with self._lock:
            return all(k + 1 in self._pos and k + 1 in self._att for k in range(len(self.names)))

    def states(self) -> dict[str, np.ndarray]:
        with self._lock:
            pos, att = dict(self._pos), dict(self._att)
        out = {}
        for k, name in enumerate(self.names):
            p, a = pos[k + 1], att[k + 1]
            psi = float(a.yaw)
            c, s = math.cos(psi), math.sin(psi)
            u = c * p.vx + s * p.vy
            v = -s * p.vx + c * p.vy
            out[name] = np.array([p.x, p.y, psi, u, v, float(a.yawspeed)])
        return out

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.endpoint.close()


def emulator_command(hil: HilConfig, scenario_json: Path) -> list[str]:
    """The ``cosim esc-emulator`` command line for a HIL config's bus and emulator settings."""
    bus = hil.actuation.bus
    cmd = [sys.executable, "-m", "cosim.cli", "esc-emulator", "--interface", bus.interface, "--channel", str(bus.channel),
           "--bitrate", str(bus.bitrate), "--scenario", str(scenario_json),
           "--state-out", f"udpout:127.0.0.1:{hil.emulator.state_port}",
           "--step", str(hil.emulator.step_s), "--state-rate", str(hil.emulator.state_rate_hz)]
    for key, value in bus.options.items():
        cmd += ["--option", f"{key}={yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()}"]
    if hil.actuation.esc_status:
        cmd.append("--status")
    if hil.runtime.nice is not None:
        cmd += ["--nice", str(hil.runtime.nice)]
    if hil.runtime.realtime_priority is not None:
        cmd += ["--realtime-priority", str(hil.runtime.realtime_priority)]
    return cmd


# ------------------------------------------------------------------ runtime
class HilRun:
    """One HIL run (see the module docstring). Use :func:`run_hil`."""

    def __init__(self, hil: HilConfig, cfg: ScenarioConfig, out_dir: Path, fmu_paths: dict, echo=None) -> None:
        self.hil = hil
        self.cfg = cfg
        self.out_dir = Path(out_dir)
        self.fmu_paths = fmu_paths
        self.echo = echo
        self.stop_reason: str | None = None
        self.watchdog_fired = False
        self.signal_received: int | None = None
        self.zero_command_sent = False
        self.started = False
        self.child: subprocess.Popen | None = None
        self.plant = None
        self.remote = None
        self.command_path = None
        self.can_writer = None
        self.can_bus = None
        self.can_buses: dict = {}
        self.telemetry: TelemetryObserver | None = None

    # -- building everything before the first command -----------------------
    def _open(self) -> None:
        from cosim.loop.actuation import DroneCanCommandPath, LoggedBus, open_can, open_can_writer, vehicle_buses
        from cosim.sim.plant import ThrusterPlant

        hil, cfg, out = self.hil, self.cfg, self.out_dir
        act = cfg.actuation
        names = [v.name for v in cfg.vehicles]
        if act.mode == "dronecan":
            self.can_log_path = out / f"can.{hil.runtime.can_log}"
            self.can_writer = open_can_writer(self.can_log_path)
        local = act.mode == "mavlink" or act.bus.interface == "virtual"
        if hil.telemetry is not None:
            self.telemetry = TelemetryObserver(hil.telemetry, names, out / "telemetry.tlog")
        if local:
            self.plant = ThrusterPlant(cfg, self.fmu_paths, clock="wall", can_log=self.can_writer)
            self.command_path = self.plant.command_path
            if act.mode == "mavlink":
                for endpoint in self.command_path.endpoints.values():
                    from links.mavlink.tlog import TlogWriter

                    if endpoint.tlog is None:
                        endpoint.tlog = TlogWriter(out / f"commands_{endpoint.address.port}.tlog")
        else:
            from links.dronecan.esc import EscStatusMonitor

            layout = vehicle_buses(act, names)
            self.can_buses = {}
            for b in layout:  # one bus per distinct channel (a shared one, or one per vehicle)
                if b.channel not in self.can_buses:
                    self.can_buses[b.channel] = LoggedBus(open_can(act.bus, b.channel), self.can_writer)
            self.can_bus = next(iter(self.can_buses.values()))
            self.status_monitor = EscStatusMonitor()
            self.command_path = DroneCanCommandPath({b.vehicle: self.can_buses[b.channel] for b in layout}, layout,
                                                    priority=act.priority)
            self.remote = _StateReceiver(f"udpin:127.0.0.1:{hil.emulator.state_port}", names, out / "vehicle_state.tlog")

    def _spawn(self) -> None:
        scenario_json = self.out_dir / "scenario.json"
        write_json_atomic(scenario_json, self.cfg.model_dump(mode="json"))
        cmd = emulator_command(self.hil, scenario_json)
        self.child_log_path = self.out_dir / "esc_emulator.log"
        log_file = open(self.child_log_path, "wb")  # noqa: SIM115 - handed to the child
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        self.child = subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        log_file.close()
        self.events(f"spawned esc-emulator pid {self.child.pid}: {' '.join(cmd[2:])}")

    def _wait_first_state(self) -> None:
        deadline = time.monotonic() + self.hil.emulator.startup_timeout_s
        while not self.remote.complete():
            if self.child is not None and self.child.poll() is not None:
                raise BusError(f"esc-emulator exited with code {self.child.returncode} before sending a vehicle state; "
                               f"see {self.child_log_path}:\n{self._child_tail()}")
            if time.monotonic() > deadline:
                raise BusError(f"no vehicle state (MAVLink LOCAL_POSITION_NED + ATTITUDE) on "
                               f"{self.remote.endpoint.connection_string} within {self.hil.emulator.startup_timeout_s} s")
            self.remote.poll(0.05)

    def _child_tail(self) -> str:
        try:
            return "\n".join(Path(self.child_log_path).read_text(errors="replace").splitlines()[-10:])
        except OSError:
            return ""

    # -- the loop -------------------------------------------------------------
    def _install_signals(self):
        previous = {}

        def handler(signum, frame):  # noqa: ARG001
            self.signal_received = signum

        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                previous[sig] = signal.signal(sig, handler)
            except ValueError:  # not the main thread
                pass
        return previous

    def _stop(self, reason: str, watchdog: bool) -> None:
        if self.stop_reason is None:
            self.stop_reason = reason
            self.watchdog_fired = watchdog
            self.events(("WATCHDOG: " if watchdog else "stop: ") + reason)

    def _send_zero(self) -> None:
        if self.command_path is None or not self.started:
            return
        try:
            if self.plant is not None:
                self.plant.send_zero()
            else:
                self.command_path.send_zero()
            self.zero_command_sent = True
            what = "MANUAL_CONTROL neutral" if self.cfg.actuation.mode == "mavlink" else "zero-thrust RawCommand"
            self.events(f"{what} sent to every vehicle")
        except (*PROJECT_ERRORS, OSError) as error:
            self.events(f"zero command could not be sent: {error}")

    def run(self) -> dict:
        from cosim.loop.closed_loop import ClosedLoop

        cfg, hil = self.cfg, self.hil
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.events = _Events(self.out_dir / "hil.log", self.echo)
        names = [v.name for v in cfg.vehicles]
        period_s = cfg.controller.dt
        period_ns = to_ns(period_s)
        steps = int(round(cfg.duration_s / period_s))
        columns: dict[str, list] = {}
        step_times: list[float] = []
        solve_times: list[float] = []
        send_times: list[float] = []
        latencies: list[float] = []
        misses = 0
        consecutive = 0
        error: str | None = None
        previous_signals = self._install_signals()
        loop = None
        try:
            try:
                set_priority(hil.runtime.nice, self.events, hil.runtime.realtime_priority)
                self._open()
                loop = ClosedLoop(cfg, self.plant)
                if hil.emulator.spawn:
                    self._spawn()
                if self.remote is not None:
                    self._wait_first_state()
                    self.events(f"first vehicle state received; running {steps} steps of {period_s * 1e3:.0f} ms")
            except PROJECT_ERRORS as exc:
                error = str(exc)
                self._stop(f"could not start: {exc}", watchdog=False)
                raise
            solvers = [a.counters for a in loop.agents.values()] or [loop.central.counters]
            self._warm_up(loop)
            self.started = True
            t0 = time.monotonic()
            if self.plant is not None:
                self.plant.epoch_s = time.time()
            for k in range(steps):
                release = t0 + k * period_s
                while True:
                    wait = release - time.monotonic()
                    if wait <= 0 or self.signal_received is not None:
                        break
                    time.sleep(min(wait, 0.01))
                if self.signal_received is not None:
                    self._stop(f"received {signal.Signals(self.signal_received).name}", watchdog=True)
                    break
                released = time.monotonic()
                t_ns = k * period_ns
                try:
                    if self.remote is not None:
                        self.remote.poll(0.0)
                        age = time.monotonic() - (self.remote.last_rx or t0)
                        if self.child is not None and self.child.poll() is not None:
                            code = self.child.returncode
                            how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
                            self._stop(f"esc-emulator (pid {self.child.pid}) {how} at t = {to_s(t_ns):.2f} s", watchdog=True)
                            break
                        if age > hil.runtime.state_timeout_s:
                            self._stop(f"no vehicle state for {age:.2f} s (> runtime.state_timeout_s = "
                                       f"{hil.runtime.state_timeout_s} s) at t = {to_s(t_ns):.2f} s", watchdog=True)
                            break
                        states = self.remote.states()
                    else:
                        states = self.plant.states()
                    n_solves = [len(c.solve_times_s) for c in solvers]
                    start = time.perf_counter()
                    taus = loop.control(k, t_ns, states)
                    step_wall = time.perf_counter() - start
                    sent = self.plant.apply(taus) if self.plant is not None else self.command_path.send(taus)
                    sent_at = time.monotonic()
                    if self.can_bus is not None:
                        self._drain_can()
                    if hasattr(self.command_path, "heartbeat") and k % max(1, int(round(1.0 / period_s))) == 0:
                        self.command_path.heartbeat()
                except BusError as exc:
                    self._stop(f"bus error at t = {to_s(t_ns):.2f} s: {exc}", watchdog=True)
                    break
                for c, n0 in zip(solvers, n_solves):
                    solve_times.extend(c.solve_times_s[n0:])
                step_times.append(step_wall)
                send_times.append(sent_at - t0)
                latencies.append(sent_at - released)
                late = sent_at > t0 + (k + 1) * period_s
                misses += late
                consecutive = consecutive + 1 if late else 0
                row = {"time_s": to_s(t_ns)}
                for name in names:
                    for j, s in enumerate(STATE_NAMES):
                        row[f"{name}.{s}"] = float(states[name][j])
                    for j, s in enumerate(INPUT_NAMES):
                        row[f"{name}.{s}"] = float(taus[name][j])
                    if self.cfg.actuation.mode == "dronecan":
                        for j in range(4):
                            row[f"{name}.cmd{j + 1}"] = float(sent[name][j])
                row["step_ms"] = step_wall * 1e3
                row["latency_ms"] = (sent_at - released) * 1e3
                row["deadline_miss"] = bool(late)
                for key, value in row.items():
                    columns.setdefault(key, []).append(value)
                if self.telemetry is not None:
                    failures = len(self.telemetry.failures)
                    self.telemetry(t_ns, states)
                    for failure in self.telemetry.failures[failures:]:
                        self.events(f"telemetry send failed: {failure}")
                if consecutive >= hil.runtime.max_consecutive_misses:
                    self._stop(f"controller missed {consecutive} consecutive deadlines of {period_s * 1e3:.0f} ms "
                               f"(runtime.max_consecutive_misses = {hil.runtime.max_consecutive_misses}) at t = {to_s(t_ns):.2f} s",
                               watchdog=True)
                    break
                if self.plant is not None:
                    try:
                        self.plant.advance_to(t_ns + period_ns)
                    except PROJECT_ERRORS as exc:
                        self._stop(f"plant failed at t = {to_s(t_ns):.2f} s: {exc}", watchdog=True)
                        error = str(exc)
                        break
            else:
                self._stop(f"completed {steps} steps ({cfg.duration_s:g} s)", watchdog=False)
            if self.stop_reason is None:
                self._stop("interrupted", watchdog=True)
        finally:
            self._send_zero()
            child_code = self._stop_child()
            self._close()
            for sig, handler in previous_signals.items():
                signal.signal(sig, handler)
        return self._finish(loop, columns, step_times, solve_times, send_times, latencies, misses, steps, error, child_code)

    def _drain_can(self) -> None:
        """Read what came back on the bus: esc.Status into the monitor, and into the CAN log.

        Our own frames (``udp_multicast`` loops them back) are not logged twice.
        """
        own = {b.controller_node_id for b in self.command_path.layout.values()}
        for logged in self.can_buses.values():
            while True:
                try:
                    message = logged.bus.recv(timeout=0.0)
                except (OSError, Exception) as exc:  # noqa: BLE001 - python-can raises CanError subclasses
                    raise BusError(f"CAN receive failed on {logged.channel_info}: {exc}") from exc
                if message is None:
                    break
                if message.is_extended_id and message.arbitration_id & 0x7F in own:
                    continue
                logged.frames_received += 1
                message.is_rx = True
                if self.can_writer is not None:
                    self.can_writer.on_message_received(message)
                self.status_monitor.handle_message(message)

    def _warm_up(self, loop) -> None:
        """One control computation on the initial state before the clock starts (nothing is sent).

        The first solve of a run is the slowest (no warm start); a real vehicle
        would do it before arming. The controller then starts warm-started from it.
        """
        states = self.remote.states() if self.remote is not None else self.plant.states()
        start = time.perf_counter()
        loop.control(0, 0, states)
        self.events(f"warm-up control step: {1e3 * (time.perf_counter() - start):.0f} ms (not sent)")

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
            self.events(f"esc-emulator stopped (exit code {self.child.returncode})")
        return self.child.returncode

    def _close(self) -> None:
        if self.plant is not None:
            self.metrics_from_plant = self.plant.metrics()
            self.plant.close()
        if self.can_buses:
            self.frames_sent = sum(b.frames_sent for b in self.can_buses.values())
            self.frames_received = sum(b.frames_received for b in self.can_buses.values())
            for logged in self.can_buses.values():
                logged.shutdown()
        if self.remote is not None:
            self.remote_received = self.remote.received
            self.remote.close()
        if self.telemetry is not None:
            self.telemetry.close()
        if self.can_writer is not None:
            self.can_writer.stop()

    def _finish(self, loop, columns, step_times, solve_times, send_times, latencies, misses, planned, error, child_code) -> dict:
        cfg = self.cfg
        period = cfg.controller.dt
        rows = len(columns.get("time_s", []))
        periods = np.diff(send_times) if len(send_times) > 1 else np.zeros(0)
        jitter_ms = np.abs(periods - period) * 1e3
        metrics: dict = {
            "run_id": cfg.run_id(), "scenario": cfg.name, "mode": "hil",
            "status": "ok" if not self.watchdog_fired and error is None else "stopped",
            "error": error,
            "stop_reason": self.stop_reason,
            "watchdog_fired": self.watchdog_fired,
            "zero_command_sent": self.zero_command_sent,
            "steps_planned": planned,
            "steps": rows,
            "deadline_misses": int(misses),
            "on_time_fraction": (rows - misses) / rows if rows else None,
            "required_on_time_fraction": self.hil.runtime.required_on_time_fraction,
            "period_jitter_ms_p50": _percentile(jitter_ms, 50),
            "period_jitter_ms_p99": _percentile(jitter_ms, 99),
            "latency_ms_p50": _percentile(np.asarray(latencies) * 1e3, 50),
            "latency_ms_p99": _percentile(np.asarray(latencies) * 1e3, 99),
            "step_ms_p99": _percentile(np.asarray(step_times) * 1e3, 99),
            "controller": {"mode": cfg.controller.mode, "backend": cfg.controller.backend, "N": cfg.controller.N, "L": cfg.controller.L},
            "actuation_mode": cfg.actuation.mode,
            "bus": cfg.actuation.bus.model_dump(mode="json") if cfg.actuation.mode == "dronecan" else None,
        }
        if self.plant is not None:
            metrics.update(getattr(self, "metrics_from_plant", {}))
        elif self.command_path is not None:
            metrics["frames_sent"] = getattr(self, "frames_sent", 0)
            metrics["frames_received"] = getattr(self, "frames_received", 0)
            metrics["commands_sent"] = self.command_path.transfers_sent
            metrics["state_messages_received"] = getattr(self, "remote_received", 0)
            metrics["esc_status_received"] = self.status_monitor.counters.transfers
        if self.child is not None:
            metrics["emulator_exit_code"] = child_code
        if rows and loop is not None:
            try:
                ts = {k: np.asarray(v) for k, v in columns.items()}
                docking = loop.metrics(ts, solve_times, step_times)
                metrics.update({k: v for k, v in docking.items() if k not in metrics})
            except (*PROJECT_ERRORS, KeyError, ValueError) as exc:
                metrics["metrics_error"] = str(exc)
        logs = {"hil_log": "hil.log"}
        for key, name in (("can_log", f"can.{self.hil.runtime.can_log}"), ("telemetry_tlog", "telemetry.tlog"),
                          ("state_tlog", "vehicle_state.tlog"), ("emulator_log", "esc_emulator.log")):
            if (self.out_dir / name).exists():
                logs[key] = name
        commands = sorted(p.name for p in self.out_dir.glob("commands_*.tlog"))
        if commands:
            logs["command_tlogs"] = commands
        metrics["logs"] = logs
        metrics["config"] = cfg.model_dump(mode="json")
        if rows:
            write_parquet_atomic(self.out_dir / "timeseries.parquet", columns_to_table(columns))
        write_json_atomic(self.out_dir / "metrics.json", metrics)
        self.events(f"wrote {self.out_dir / 'metrics.json'} ({rows} steps, {misses} deadline misses)")
        self.events.close()
        return metrics


def run_hil(hil: HilConfig, cfg: ScenarioConfig, out_dir: Path, fmu_paths: dict, echo=None) -> dict:
    """Run one HIL session; returns the metrics (also in ``out_dir/metrics.json``)."""
    return HilRun(hil, cfg, out_dir, fmu_paths, echo).run()


def exit_code(metrics: dict) -> int:
    """0 for a completed run, 130 after SIGINT/SIGTERM, 3 after any other watchdog stop."""
    reason = metrics.get("stop_reason") or ""
    if reason.startswith("received SIG"):
        return EXIT_SIGNAL
    return EXIT_WATCHDOG if metrics.get("watchdog_fired") or metrics.get("error") else EXIT_OK
