"""The one control loop, used by ``cosim run``, ``cosim campaign`` and ``cosim hil``.

Simulation and HIL differ only in what paces the loop (a :class:`Pacer`: the
virtual clock, or the wall clock with deadlines in :mod:`cosim.hil.pacing`) and
in where the plant lives (a :class:`LoopPlant`: FMUs in this process, or a
remote vehicle over a bus). The step, the recorder and the watchdog exist once.

Call sequence of :meth:`ControlLoop.run`, for every control step ``k`` at
``t = k * dt``:

1. ``pacer.wait(k)``: release the step (virtual: at once; wall: at ``t0 + k dt``, or at a stop request);
2. ``watchdog.before_step(k, t)``: a stop rule may end the run here;
3. ``states = plant.states()``;
4. ``taus = controller.control(k, t, states)`` (its wall time is the step time);
5. ``commands = plant.apply(t, taus)``: the command path (frames on a bus, or the FMU inputs);
6. ``pacer.sent(k)``: the step's timing fields (release-to-send latency, deadline miss);
7. the record (:class:`Recorder`) and the observers (telemetry);
8. ``watchdog.after_step(record)``;
9. ``plant.advance_to(t + dt)``.

An error the project raises on purpose (:data:`cosim.errors.PROJECT_ERRORS`: an
FMU error, a bus error, ...) during a step ends the run with that step
unrecorded; Ctrl-C (``KeyboardInterrupt``) too. What was recorded is kept.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from controllers.model import INPUT_NAMES, STATE_NAMES
from cosim.clock import to_s
from cosim.errors import PROJECT_ERRORS
from cosim.negotiation.controller import Controller


class LoopPlant(Protocol):
    """Where the vehicles live, as the loop sees them."""

    def states(self) -> dict[str, np.ndarray]:
        """Measured x = [N, E, psi, u, v, r] of every vehicle."""
        ...

    def apply(self, t_ns: int, taus: dict[str, np.ndarray]) -> dict[str, np.ndarray] | None:
        """Send the step's inputs; the thruster commands per vehicle, or None (tau applied directly)."""
        ...

    def advance_to(self, t_ns: int) -> None:
        """Step the plant to ``t_ns`` (a remote plant runs on its own: nothing to do)."""
        ...


class Pacer(Protocol):
    """When steps are released, and how late their commands were sent."""

    def start(self) -> None: ...

    def wait(self, k: int) -> None:
        """Block until step ``k`` is released (or a stop is requested: the watchdog then says why)."""
        ...

    def sent(self, k: int) -> dict[str, float | bool]:
        """Called right after step ``k``'s commands were sent: its timing fields for the record."""
        ...


class VirtualPacer:
    """The virtual clock: every step is released at once and is on time by construction."""

    def start(self) -> None:
        pass

    def wait(self, k: int) -> None:
        pass

    def sent(self, k: int) -> dict[str, float | bool]:
        return {}


@dataclass
class StepRecord:
    """What one control step did."""

    step: int
    t_ns: int
    states: dict[str, np.ndarray]
    taus: dict[str, np.ndarray]
    commands: dict[str, np.ndarray] | None
    controller_fields: dict[str, float]
    step_wall_s: float
    solve_times_s: list[float]
    timing: dict[str, float | bool]


@dataclass
class Recorder:
    """The run's record: one row per control step, and every solve and step wall time.

    Row columns: ``time_s``; per vehicle its states, tau and (thruster path) the
    four commands ``cmd1..cmd4``; the controller's per-agent fields (duals,
    stale rounds, fallbacks); ``step_ms``; the pacer's timing fields. The
    columns are as a dict per row would make them (a column appears at the first
    row that has it; a name twice in a row keeps the last value), but the names
    are worked out once per row shape, not per step: only :meth:`append` adds to them.
    """

    columns: dict[str, list] = field(default_factory=dict)
    solve_times_s: list[float] = field(default_factory=list)
    step_times_s: list[float] = field(default_factory=list)
    _column_names: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = field(default_factory=dict, repr=False)
    #: A row's shape (see :meth:`_row`) -> the column of each of its values, in row order (None: a name repeats).
    _targets: dict[tuple, list[list] | None] = field(default_factory=dict, repr=False)

    def append(self, rec: StepRecord) -> None:
        values, shape = self._row(rec)
        try:
            targets = self._targets[shape]
        except KeyError:  # (the first row of this shape: every step of a run has the same one)
            targets = self._targets[shape] = self._row_targets(shape)
        if targets is None:
            self._append_by_name(values, shape)
        else:
            for column, value in zip(targets, values):
                column.append(value)
        self.solve_times_s.extend(rec.solve_times_s)
        self.step_times_s.append(rec.step_wall_s)

    def _row(self, rec: StepRecord) -> tuple[list, tuple]:
        """The row's values in column order, and its shape: what their column names follow from (:meth:`_row_names`)."""
        values: list = [to_s(rec.t_ns)]
        widths = []
        for name, x in rec.states.items():
            state_columns, input_columns = self._vehicle_columns(name)
            # (Python floats, as float(); values past the names are dropped, as zip drops them)
            x = np.asarray(x, dtype=float).tolist()[:len(state_columns)]
            tau = np.asarray(rec.taus[name], dtype=float).tolist()[:len(input_columns)]
            values += x
            values += tau
            if rec.commands is not None and np.ndim(rec.commands.get(name)) == 1:
                commands = [float(c) for c in rec.commands[name]]
                values += commands
                widths.append((len(x), len(tau), len(commands)))
            else:
                widths.append((len(x), len(tau), None))
        values += rec.controller_fields.values()
        values.append(rec.step_wall_s * 1e3)
        values += rec.timing.values()
        return values, (tuple(rec.states), tuple(widths), tuple(rec.controller_fields), tuple(rec.timing))

    def _row_names(self, shape: tuple) -> list[str]:
        """The column name of every value of a row of ``shape`` (:meth:`_row`), in order; a name may repeat."""
        vehicles, widths, controller_fields, timing = shape
        names = ["time_s"]
        for name, (n_states, n_inputs, n_commands) in zip(vehicles, widths):
            state_columns, input_columns = self._vehicle_columns(name)
            names += state_columns[:n_states]
            names += input_columns[:n_inputs]
            names += (f"{name}.cmd{k + 1}" for k in range(n_commands or 0))
        names += controller_fields
        names.append("step_ms")
        names += timing
        return names

    def _row_targets(self, shape: tuple) -> list[list] | None:
        """The column of every value of a row of ``shape``, new ones made in row order; None if a name repeats."""
        names = self._row_names(shape)
        if len(set(names)) < len(names):
            return None
        return [self.columns.setdefault(name, []) for name in names]

    def _append_by_name(self, values: list, shape: tuple) -> None:
        """Append a row through a dict by column name (a repeated name: its last value, in its first place)."""
        columns = self.columns
        for key, value in dict(zip(self._row_names(shape), values)).items():
            column = columns.get(key)
            if column is None:
                column = columns[key] = []
            column.append(value)

    def _vehicle_columns(self, name: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """Vehicle ``name``'s state and input column names (made once per vehicle: append runs every step)."""
        names = self._column_names.get(name)
        if names is None:
            names = self._column_names[name] = (tuple(f"{name}.{s}" for s in STATE_NAMES),
                                                tuple(f"{name}.{s}" for s in INPUT_NAMES))
        return names

    @property
    def rows(self) -> int:
        return len(self.columns.get("time_s", []))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.columns.items()}


StopRule = Callable[[int, int], "str | None"]
"""``rule(k, t_ns)`` before step k: a stop reason, or None to go on."""

AfterRule = Callable[[StepRecord], "str | None"]
"""``rule(record)`` after a step: a stop reason, or None to go on."""


@dataclass
class Watchdog:
    """Stop rules checked every step; the first that fires stops the loop.

    ``before`` rules see the step about to run (a signal, a silent vehicle, a
    dead emulator); ``after`` rules see the step just recorded (deadline misses).
    """

    before: list[StopRule] = field(default_factory=list)
    after: list[AfterRule] = field(default_factory=list)

    # (plain loops, not a generator per call: these run every step, mostly with no rule at all)
    def before_step(self, k: int, t_ns: int) -> str | None:
        for rule in self.before:
            reason = rule(k, t_ns)
            if reason is not None:
                return reason
        return None

    def after_step(self, record: StepRecord) -> str | None:
        for rule in self.after:
            reason = rule(record)
            if reason is not None:
                return reason
        return None


@dataclass
class LoopOutcome:
    """How a run of the loop ended.

    ``stop_reason`` is a watchdog rule's reason; ``error`` an error raised
    during a step, or Ctrl-C (``t=...: message``; ``interrupted`` then says
    which). All None / False: every step ran.
    """

    steps: int
    planned: int
    stop_reason: str | None = None
    error: str | None = None
    exception: BaseException | None = None
    failed_at_ns: int | None = None
    interrupted: bool = False

    @property
    def completed(self) -> bool:
        return self.steps == self.planned and self.stop_reason is None and self.error is None and not self.interrupted


class ControlLoop:
    """Controller and plant on one clock (see the module docstring for the call sequence).

    Parameters
    ----------
    controller : Controller
        Every vehicle's controller.
    plant : LoopPlant
        Where the vehicles live.
    period_ns : int
        The control period.
    pacer : Pacer, optional
        Default the virtual clock.
    watchdog : Watchdog, optional
        Stop rules; default none.
    observers : iterable of callables
        Called after every recorded step with its :class:`StepRecord` (telemetry).
    interrupted : callable, optional
        True once a stop was asked for (:class:`cosim.loop.shutdown.Shutdown`). A
        solver library may swallow the ``KeyboardInterrupt`` of a signal that
        lands in a solve (CasADi's IPOPT turns it into a failed solve): the
        step's commands are then not applied and the run ends interrupted.
    """

    def __init__(self, controller: Controller, plant: LoopPlant, period_ns: int, pacer: Pacer | None = None,
                 watchdog: Watchdog | None = None, observers: Iterable[Callable] = (),
                 interrupted: Callable[[], bool] = lambda: False) -> None:
        self.controller = controller
        self.interrupted = interrupted
        self.plant = plant
        self.period_ns = period_ns
        self.pacer = pacer or VirtualPacer()
        self.watchdog = watchdog or Watchdog()
        self.observers = list(observers)
        self.recorder = Recorder()

    def step(self, k: int, t_ns: int) -> StepRecord:
        """One control step (items 3-7 of the call sequence); the plant is not advanced."""
        states = self.plant.states()
        counters = self.controller.solver_counters
        n_solves = [len(c.solve_times_s) for c in counters]
        start = time.perf_counter()
        try:
            taus = self.controller.control(k, t_ns, states)
        except SystemError:
            # A signal's KeyboardInterrupt raised inside a CasADi callback comes back as "returned a result with
            # an exception set" (seen in the IPOPT fallback): it is the stop that was asked for, not a fault.
            if self.interrupted():
                raise KeyboardInterrupt from None
            raise
        step_wall = time.perf_counter() - start
        if self.interrupted():
            raise KeyboardInterrupt  # (a solve in this step may have been cut short: its commands are not applied)
        commands = self.plant.apply(t_ns, taus)
        timing = self.pacer.sent(k)
        solve_times = [s for c, n0 in zip(counters, n_solves) for s in c.solve_times_s[n0:]]
        record = StepRecord(k, t_ns, states, taus, commands, self.controller.row_fields(), step_wall, solve_times, timing)
        self.recorder.append(record)
        for observer in self.observers:
            observer(record)
        return record

    def run(self, steps: int, progress: Callable[[int, int], None] | None = None) -> LoopOutcome:
        """Run ``steps`` control steps (or until a stop); ``progress(done, total)`` after each."""
        self.controller.ready()
        outcome = LoopOutcome(0, steps)
        self.pacer.start()
        for k in range(steps):
            t_ns = k * self.period_ns
            try:
                self.pacer.wait(k)
                reason = self.watchdog.before_step(k, t_ns)
                if reason is not None:
                    outcome.stop_reason = reason
                    break
                record = self.step(k, t_ns)
                outcome.steps += 1
                reason = self.watchdog.after_step(record)
                if reason is not None:
                    outcome.stop_reason = reason
                    break
                self.plant.advance_to(t_ns + self.period_ns)
                if progress is not None:  # (inside the try: a signal may land in the progress display too)
                    progress(k + 1, steps)
            except PROJECT_ERRORS as exc:
                outcome.error, outcome.exception, outcome.failed_at_ns = f"t={to_s(t_ns):.3f} s: {exc}", exc, t_ns
                break
            except KeyboardInterrupt:
                outcome.error, outcome.interrupted = f"t={to_s(t_ns):.3f} s: interrupted", True
                break
        return outcome
