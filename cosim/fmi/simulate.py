"""``cosim fmu simulate``: one FMU or an SSP system through our master, the way ``fmpy simulate`` runs one.

The experiment follows :func:`fmpy.simulate_fmu` for co-simulation, so that the
same command gives the same rows (DESIGN section 9):

- start and stop time default to the model's DefaultExperiment (0 and start
  + 1 s without one), and so does the relative tolerance handed to the FMU;
  the output interval to the FMU's
  ``fixedInternalStepSize``, else the DefaultExperiment's ``stepSize`` (doubled
  until at most 1000 intervals), else :func:`fmpy.util.auto_interval`; for an
  SSP, FMPy's ``simulate_ssp`` defaults (stop 1 s, interval stop / 100);
- start values are set after instantiation, or in initialization mode for the
  few variables only settable there (FMPy's rules);
- an input file is read as FMPy reads CSV (``time`` first, numbers, array
  elements separated by spaces) and applied as FMPy's ``Input`` applies it:
  Float inputs of continuous variability interpolated linearly, every other
  input held from the last sample at or before the time, once inside
  initialization mode and before every step; a duplicated time (a jump) or
  a change of a discrete input is an input event;
- the communication points are the regular points ``start + k * interval``,
  plus the input events and the stop time when the FMU can handle a variable
  step (FMPy's rule); a row is recorded at the start and after every step,
  stamped with the time the step reached;
- the recorded variables are the outputs (else the first five variables), in
  FMPy's column order (grouped by type: Real, Integer, Boolean in FMI 2.0;
  Float32, Float64, Int8 ... UInt64, Boolean in FMI 3.0; an Enumeration with
  Integer / Int64); FMPy does not record String and Binary variables, we do,
  after those.

Differences kept on purpose: time is the master's integer-nanosecond clock (a
communication point is exact where FMPy accumulates floats; they differ by
~1e-16 s; an interval that is not a whole number of ns is rounded to one),
and the CSV (:func:`write_csv`) writes every float with the digits that
round-trip, Booleans as 1/0 (so ``fmpy.util.read_csv`` reads the file back
as an input), Strings quoted and Binaries as hex.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from fmpy.simulation import Input
from fmpy.util import auto_interval

from cosim.clock import to_ns, to_s
from cosim.errors import ConfigError, FMUError
from cosim.fmi.fmu import read_fmu_description
from cosim.fmi.master import (
    GAUSS_SEIDEL,
    FixedStepAlgorithm,
    System,
    TimeSeriesRecorder,
)
from cosim.fmi.ssp import read_ssp
from cosim.fmi.variables import BINARY, FLOAT, STRING, fmi_type, near_matches
from cosim.results.files import write_text_atomic

#: FMPy's column order (``fmpy.simulation.Recorder``), then the types FMPy does not record.
FMI2_COLUMN_ORDER = ("Real", "Integer", "Boolean", "String")
FMI3_COLUMN_ORDER = ("Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64",
                     "Boolean", "String", "Binary")
#: FMPy's limit on the intervals of a default output interval.
MAX_DEFAULT_INTERVALS = 1000
#: The instance name of a simulated FMU inside the master.
FMU_INSTANCE = "fmu"


@dataclass(frozen=True)
class SimulationOptions:
    """What ``cosim fmu simulate`` takes (FMPy's option names).

    Attributes
    ----------
    start_time, stop_time, output_interval : float, optional
        [s]; None: the defaults of the module docstring.
    start_values : dict
        Variable name -> value (text as on the command line, or a Python value).
    output_variables : list of str, optional
        What to record (None: the outputs).
    input_file : path, optional
        A CSV file of inputs (FMPy's format).
    method : str
        The master's connection order for an SSP (``gauss-seidel`` or ``jacobi``).
    relative_tolerance : float, optional
        Handed to the FMU for its internal solver (None: the DefaultExperiment's, if any).
    isolation : str
        ``in_process`` or ``process`` (every FMU in a child process: :mod:`cosim.fmi.proxy`).
    """

    start_time: float | None = None
    stop_time: float | None = None
    output_interval: float | None = None
    start_values: dict[str, Any] = field(default_factory=dict)
    output_variables: list[str] | None = None
    input_file: Path | None = None
    method: str = GAUSS_SEIDEL
    relative_tolerance: float | None = None
    isolation: str = "in_process"


@dataclass
class SimulationResult:
    """What a simulation recorded: one row at the start and one after every step.

    Attributes
    ----------
    names : list of str
        The recorded variables, in column order.
    times_s : numpy.ndarray
        The time of every row [s].
    columns : dict
        Name -> values over the rows (see :meth:`cosim.fmi.master.TimeSeriesRecorder.columns`).
    error : str, optional
        Why the run stopped early (an FMU error, or an interruption), None if it completed.
    interrupted : bool
        Ctrl-C (KeyboardInterrupt) stopped the run; the rows are the ones before it.
    """

    names: list[str]
    times_s: np.ndarray
    columns: dict[str, Any]
    error: str | None = None
    interrupted: bool = False


@dataclass(frozen=True)
class _DefaultExperiment:
    """What a model says about its experiment (None: it does not say)."""

    start_time: float | None = None
    stop_time: float | None = None
    interval: float | None = None
    tolerance: float | None = None
    variable_steps: bool = True  # canHandleVariableCommunicationStepSize


@dataclass
class _Model:
    """A model to simulate: its variables as the experiment needs them."""

    variables: dict[str, Any]          # column / input name -> FMPy model variable (or an SSP stand-in)
    qualified: dict[str, list[str]]    # name -> the master's qualified names (several for an SSP input fan-out)
    outputs: list[str]                 # default recording, in column order
    column_order: Sequence[str]
    versions: dict[str, str]           # name -> the FMI version of the FMU it belongs to
    experiment: _DefaultExperiment
    is_ssp: bool = False


def simulate(path: str | Path, options: SimulationOptions = SimulationOptions()) -> SimulationResult:
    """Simulate one FMU or SSP with our master; an FMU error mid-run ends it with what was recorded.

    Raises
    ------
    ConfigError
        Bad options, names or input file (before anything runs).
    FMUError
        The FMU (or an SSP component) cannot be loaded or fails to initialize.
    """
    path = Path(path)
    FixedStepAlgorithm(1, options.method)  # an unknown method fails here, before anything is read
    if path.suffix.lower() == ".ssp":
        with read_ssp(path) as ssp:
            return _run(_ssp_model(ssp), options, lambda system, step_ns, values: ssp.add_to(system, step_ns, "", values))
    model = _fmu_model(read_fmu_description(path))
    return _run(model, options, lambda system, step_ns, values: system.add_fmu(FMU_INSTANCE, path, step_ns, values))


def _fmu_model(description) -> _Model:
    version = "2.0" if description.fmiVersion == "2.0" else "3.0"
    variables = {v.name: v for v in description.modelVariables}
    recordable = [v for v in description.modelVariables if fmi_type(v.type, version) is not None]  # not Clocks
    outputs = [v.name for v in recordable if v.causality == "output"]
    if not outputs:
        outputs = [v.name for v in recordable if v.name != "time"][:5]
    ex, cs = description.defaultExperiment, description.coSimulation
    interval = getattr(cs, "fixedInternalStepSize", None) or (ex.stepSize if ex else None)
    experiment = _DefaultExperiment(_float(ex and ex.startTime), _float(ex and ex.stopTime), _float(interval),
                                    _float(ex and ex.tolerance), bool(cs.canHandleVariableCommunicationStepSize))
    return _Model(variables, {n: [f"{FMU_INSTANCE}.{n}"] for n in variables}, outputs,
                  FMI2_COLUMN_ORDER if version == "2.0" else FMI3_COLUMN_ORDER, dict.fromkeys(variables, version),
                  experiment)


def _float(value) -> float | None:
    return float(value) if value is not None else None


class _Connector:
    """An SSP system connector seen as a variable (for the input rules and the column order)."""

    def __init__(self, name: str, variable) -> None:
        self.name = name
        self.type = variable.type
        self.causality = variable.causality
        self.variability = variable.variability
        self.shape = getattr(variable, "shape", None)


def _ssp_model(ssp) -> _Model:
    variables, qualified, versions, outputs = {}, {}, {}, []
    for name, targets in ssp.inputs.items():
        component, _, variable = targets[0].partition(".")
        variables[name] = _Connector(name, ssp.components[component].variable(variable, ssp.path.name))
        qualified[name], versions[name] = list(targets), ssp.components[component].fmi_version
    for name, source in ssp.outputs.items():
        component, _, variable = source.partition(".")
        variables[name], qualified[name] = ssp.components[component].variable(variable, ssp.path.name), [source]
        versions[name] = ssp.components[component].fmi_version
        outputs.append(name)
    for component in ssp.components.values():
        for variable in component.description.modelVariables:
            key = f"{component.name}.{variable.name}"
            variables.setdefault(key, variable)
            qualified.setdefault(key, [key])
            versions.setdefault(key, component.fmi_version)
            connector = component.connectors.get(variable.name)
            if connector is not None and connector.kind == "output":
                outputs.append(key)
    all_fmi2 = {c.fmi_version for c in ssp.components.values()} == {"2.0"}
    order = FMI2_COLUMN_ORDER if all_fmi2 else FMI3_COLUMN_ORDER + ("Real", "Integer")
    return _Model(variables, qualified, outputs, order, versions, _DefaultExperiment(ssp.start_time, ssp.stop_time),
                  is_ssp=True)


def _experiment(model: _Model, options: SimulationOptions) -> tuple[int, int, int]:
    """(start, stop, interval) [ns] from the options and the model's defaults (FMPy's rules)."""
    ssp, defaults = model.is_ssp, model.experiment
    start = options.start_time if options.start_time is not None else (defaults.start_time or 0.0)
    if options.stop_time is not None:
        stop = options.stop_time
    else:
        stop = defaults.stop_time if defaults.stop_time is not None else (1.0 if ssp else start + 1.0)
    interval = options.output_interval
    if interval is None and ssp:
        interval = stop * 1e-2
    elif interval is None and defaults.interval is not None:
        interval = defaults.interval
        while (stop - start) / interval > MAX_DEFAULT_INTERVALS:
            interval *= 2
    elif interval is None:
        interval = auto_interval(stop - start) if stop > start else 1.0
    for option, value in (("--start-time", start), ("--stop-time", stop), ("--output-interval", interval)):
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{option}: must be a finite number of seconds, got {value!r}")
    if stop < start:
        raise ConfigError(f"--stop-time: {stop} s is before the start time {start} s")
    if to_ns(interval) <= 0:
        raise ConfigError(f"--output-interval: must be at least 1 ns, got {interval!r} s")
    tolerance = options.relative_tolerance
    if tolerance is not None and not (math.isfinite(tolerance) and tolerance > 0):
        raise ConfigError(f"--relative-tolerance: must be a positive number, got {tolerance!r}")
    return to_ns(start), to_ns(stop), to_ns(interval)


def _recorded(model: _Model, options: SimulationOptions) -> list[str]:
    names = model.outputs if options.output_variables is None else list(options.output_variables)
    for name in names:
        if name not in model.variables:
            hint = near_matches(name, model.variables)
            raise ConfigError(f"--output-variables: no variable {name!r}"
                              + (f"; did you mean {', '.join(repr(h) for h in hint)}?" if hint else ""))
    order = {name: k for k, name in enumerate(model.variables)}  # model-description order within a type
    names = sorted(dict.fromkeys(n for n in names if n != "time"), key=order.__getitem__)
    rank = {type_name: k for k, type_name in enumerate(model.column_order)}
    group = {"Enumeration": "Integer" if "Integer" in rank and "Int64" not in rank else "Int64"}
    return sorted(names, key=lambda n: rank.get(group.get(model.variables[n].type, model.variables[n].type), len(rank)))


def _run(model: _Model, options: SimulationOptions, add) -> SimulationResult:
    """Build the system, check everything, then step; the recorder keeps every completed row."""
    start_ns, stop_ns, interval_ns = _experiment(model, options)
    names = _recorded(model, options)
    signals = read_input_file(options.input_file) if options.input_file is not None else None
    values = _start_values(model, options.start_values)
    with System(FixedStepAlgorithm(interval_ns, options.method)) as system:
        system.fmu_isolation = options.isolation
        add(system, interval_ns, values)
        inputs = InputSignals(signals, model, system) if signals is not None else None
        recorder = TimeSeriesRecorder(system, [model.qualified[n][0] for n in names])
        tolerance = options.relative_tolerance if options.relative_tolerance is not None else model.experiment.tolerance
        system.setup(start_ns, stop_ns, (lambda s: inputs.apply(start_ns, after_event=False)) if inputs else None,
                     tolerance)
        recorder.sample_now(system)
        system.add_observer(recorder)
        interrupted = False
        try:
            error = _step(system, model, inputs, start_ns, stop_ns, interval_ns)
        except KeyboardInterrupt:  # (also inside an out-of-process FMU's call: cosim.fmi.proxy)
            error, interrupted = f"interrupted at t = {to_s(system.time_ns):.9g} s", True
        columns = recorder.columns()
        return SimulationResult(names, np.asarray(recorder.times_ns, dtype=float) / 1e9,
                                {n: columns[model.qualified[n][0]] for n in names}, error, interrupted)


def _step(system: System, model: _Model, inputs, start_ns: int, stop_ns: int, interval_ns: int) -> str | None:
    """FMPy's co-simulation loop on the integer clock; returns an FMU's error message, or None."""
    t_ns, k = start_ns, 0
    try:
        while t_ns < stop_ns:
            regular = start_ns + (k + 1) * interval_ns
            point = regular
            event = inputs.next_event_ns(t_ns) if inputs is not None else None
            if model.experiment.variable_steps and event is not None and event < point:
                point = event
            if point > stop_ns:
                if not model.experiment.variable_steps:
                    break
                point = stop_ns
            if inputs is not None:
                inputs.apply(t_ns, after_event=True)
            if point - t_ns == interval_ns:
                system.step()
            else:
                system.step_variable(point - t_ns)
            t_ns = point
            if t_ns == regular:
                k += 1
    except FMUError as error:
        return str(error)
    return None


def _start_values(model: _Model, values: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for name, value in values.items():
        if name not in model.variables:
            hint = near_matches(name, model.variables)
            raise ConfigError(f"--start-values: no variable {name!r}"
                              + (f"; did you mean {', '.join(repr(h) for h in hint)}?" if hint else ""))
        out[name] = value
    return out


# ------------------------------------------------------------------ inputs


def read_input_file(path: str | Path) -> np.ndarray:
    """A CSV of inputs as :func:`fmpy.util.read_csv` reads it: a structured array, ``time`` first.

    Raises
    ------
    ConfigError
        Missing file, no ``time`` column, a cell that is not a number, rows of
        different lengths, or times that decrease (the message names file and line).
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"--input-file: no such file: {path}")
    lines = [line.rstrip("\r\n") for line in path.read_text().splitlines()]
    lines = [line for line in lines if line.strip()]
    if len(lines) < 2:
        raise ConfigError(f"--input-file {path}: needs a header and at least one row")
    names = [name.strip().strip('"') for name in lines[0].split(",")]
    if names[0] != "time":
        raise ConfigError(f"--input-file {path}: the first column must be 'time', got {names[0]!r}")
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        cells = line.split(",")
        if len(cells) != len(names):
            raise ConfigError(f"--input-file {path}, line {number}: {len(cells)} values for {len(names)} columns")
        try:
            rows.append(tuple(tuple(map(float, c.split())) if len(c.split()) > 1 else float(c) for c in cells))
        except ValueError:
            raise ConfigError(f"--input-file {path}, line {number}: not a number in {line!r}") from None
    widths = [len(c) if isinstance(c, tuple) else None for c in rows[0]]
    columns = [(n, np.float64, (w,)) if w else (n, np.float64) for n, w in zip(names, widths)]
    try:
        signals = np.array(rows, dtype=np.dtype(columns))
    except (ValueError, TypeError):
        raise ConfigError(f"--input-file {path}: every row must have the same array sizes as the first") from None
    if np.any(np.diff(signals["time"]) < 0):
        raise ConfigError(f"--input-file {path}: the times must not decrease")
    return signals


class InputSignals:
    """FMPy's input semantics (``fmpy.simulation.Input``) written through our master's typed blocks.

    Like FMPy, the signal of each input is cast to the input's C type when it
    is read, the inputs are interpolated per group of one type and kind with
    FMPy's own :meth:`fmpy.simulation.Input.interpolate`, and each group is
    written with one FMI call; so the values written are the ones FMPy writes.
    """

    def __init__(self, signals: np.ndarray, model: _Model, system: System) -> None:
        self.t = signals["time"]
        event_times = {math.inf}
        if self.t.size >= 2:
            event_times.update(self.t[np.flatnonzero(np.diff(self.t) == 0)])
        tables: dict[tuple, list] = {}  # (dtype, discrete, shape) -> [(name, table)]
        for name in signals.dtype.names[1:]:
            variable = model.variables.get(name)
            if variable is None or (variable.causality != "input" and variable.variability != "tunable"):
                continue  # FMPy ignores columns that are no input (nor tunable)
            discrete, table = self._table(name, variable, signals[name], model.versions[name])
            tables.setdefault((table.dtype.str, discrete, table.shape[1:]), []).append((name, table))
            if variable.variability in ("discrete", "tunable") and self.t.size >= 2:  # FMPy: each change is an event
                column = np.asarray(signals[name]).reshape(self.t.size, -1)
                event_times.update(self.t[np.flatnonzero(np.any(np.diff(column, axis=0) != 0, axis=1)) + 1])
        self._groups = [(discrete, [n for n, _ in entries], np.stack([t for _, t in entries]))
                        for (_, discrete, _), entries in tables.items()]
        targets = [(name, target) for _, names, _ in self._groups for name in names for target in model.qualified[name]]
        self._blocks = system.blocks([target for _, target in targets], "input")
        # Where each input's value goes: (group, row in the group) -> [(block index, first element, elements)].
        self._scatter = self._layout(targets)
        self._events_ns = sorted(to_ns(t) if math.isfinite(t) else math.inf for t in event_times)

    @staticmethod
    def _table(name: str, variable, column: np.ndarray, fmi_version: str) -> tuple[bool, np.ndarray]:
        type_ = fmi_type(variable.type, fmi_version)
        if type_ is None or type_.category in (STRING, BINARY):
            raise ConfigError(f"--input-file: {name!r} is a {variable.type} input; an input file holds numbers only "
                              "(set it with --start-values)")
        continuous = type_.category == FLOAT and variable.variability not in ("discrete", "tunable")
        return not continuous, np.asarray(column, dtype=np.dtype(type_.c_type))

    def _layout(self, targets: list[tuple[str, str]]) -> list[tuple[int, int, int, int, int]]:
        row_of = {name: (g, r) for g, (_, names, _) in enumerate(self._groups) for r, name in enumerate(names)}
        scatter = []
        for index, (_, block, positions) in enumerate(self._blocks):
            offset = 0
            for position, shape in zip(positions, block.shapes):
                count = int(np.prod(shape)) if shape else 1
                group, row = row_of[targets[position][0]]
                scatter.append((group, row, index, offset, count))
                offset += count
        return scatter

    def next_event_ns(self, t_ns: int) -> int | None:
        """The first input event after ``t_ns`` (None: none before the end)."""
        for event in self._events_ns:
            if event > t_ns and not math.isclose(event, t_ns):
                return None if event == math.inf else int(event)
        return None

    def apply(self, t_ns: int, after_event: bool) -> None:
        """Write every input's value at ``t_ns`` (FMPy: ``after_event`` True before a step, False at initialization)."""
        values = []
        for discrete, _, table in self._groups:
            if self.t.size < 2:  # one sample: held (FMPy hands the table over as it is)
                values.append(table[:, 0])
            else:
                values.append(Input.interpolate(time=to_s(t_ns), t=self.t, table=table, discrete=discrete,
                                                after_event=after_event)[0])
        for group, row, index, offset, count in self._scatter:
            self._blocks[index][1].values[offset:offset + count] = np.ravel(values[group][row])
        for slave, block, _ in self._blocks:
            slave.write(block)


# ------------------------------------------------------------------ output


def csv_cell(value: Any) -> str:
    """One value as CSV text: floats with the digits that round-trip (a Float32 as its exact double),
    Booleans 1/0, Binaries hex, Strings quoted, array elements separated by spaces (FMPy's layout)."""
    if isinstance(value, (list, tuple, np.ndarray)):
        return " ".join(csv_cell(v) for v in np.asarray(value, dtype=object).ravel())
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (bytes, bytearray)):
        return bytes(value).hex()
    if isinstance(value, str):
        return '"' + value.replace('"', '""') + '"'
    return str(value.item() if isinstance(value, np.generic) else value)


def write_csv(path: str | Path, result: SimulationResult) -> Path:
    """Write a result as CSV (FMPy's layout: quoted names, ``time`` first), atomically."""
    path = Path(path)
    lines = [",".join(f'"{name}"' for name in ["time", *result.names])]
    for row, t in enumerate(result.times_s):
        lines.append(",".join([repr(float(t)), *(csv_cell(result.columns[name][row]) for name in result.names)]))
    write_text_atomic(path, "\n".join(lines) + "\n")
    return path
