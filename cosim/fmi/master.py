"""The co-simulation master: a system of named FMU instances, connections, stepping.

A :class:`System` holds named slaves (normally :class:`~cosim.fmi.fmu.FMUInstance`,
but anything with ``setup / do_step / real_block / read / write`` works, see
:class:`Slave`), named connections between their variables, external inputs
written by controllers and outputs read by them, and observers called after
every master step (libcosim style: recorders get the data as it is produced,
so nothing recorded is lost when a step fails later).

Types
-----
Connections, readers, writers and recorders work for every FMI type of the
instances (:mod:`cosim.fmi.variables`): Float64 (FMI 2.0 Real), Float32, the
integer types, Boolean, String, Binary, Enumeration, and FMI 3.0 arrays. A
connection must join compatible types (:func:`~cosim.fmi.variables.connection_problem`:
the same type, an integer type into a float type, or Float32 into Float64) of
the same shape; anything else is a :class:`~cosim.errors.ConfigError` naming
the connection and both types. The controllers' path is the Float64 fast path
(:class:`OutputReader`, :class:`InputWriter`: numpy arrays, one FMI call per
instance); :class:`ValueReader` and :class:`ValueWriter` take Python values of
any type. A slave that is not an FMU (the ESC slaves) has Float64 scalars only.

Names
-----
An instance name may contain dots (``"v1.thrusters"``); a variable is addressed
as ``"<instance>.<variable>"`` and the longest instance name that prefixes it
wins, e.g. ``"v1.thrusters.tau_X"`` is variable ``tau_X`` of ``v1.thrusters``.
Connections are written ``"v1.thrusters.tau_X -> v1.vehicle.tau_X"`` or
structured (:class:`Connection`, :meth:`System.connect_by_name`).

Time and decimation
-------------------
Everything runs on the integer-nanosecond clock of :mod:`cosim.clock`. The
:class:`FixedStepAlgorithm` has a master step (macro step, typically the control
period, e.g. 50 ms); each instance has its own communication step, which must
divide the master step (else :class:`~cosim.errors.ConfigError` naming the
instance). Inside a macro step ``[T, T + H)`` the instances are stepped on the
union of their time grids: at each micro time ``t`` every instance whose grid
contains ``t`` takes one step ``[t, t + h_i]``.

Connection order (documented behaviour)
---------------------------------------
Gauss-Seidel (default): the instances are sorted topologically along the
connection graph (source before destination; ties and cycles are broken by the
order in which the instances were added). At each micro time ``t`` the due
instances are stepped in that order, and right before an instance steps, its
connected inputs are copied from the sources' current outputs. So a source that
is due at ``t`` is stepped BEFORE its destination, and the destination sees the
source's output at ``t + h_source`` (its newest value); a source that is not due
at ``t`` gives its latest output.

Jacobi (``FixedStepAlgorithm(..., method="jacobi")``): at each micro time all
due instances first receive their inputs from the outputs as they are at ``t``,
then all of them step; the order does not matter.

External inputs (:meth:`System.set_inputs`, :class:`InputWriter`) are written to
the FMU at once and held until written again; an input driven by a connection
cannot also be set externally. :meth:`System.setup` can write inputs inside
initialization mode (``initial_inputs``), as FMPy does, so the initial outputs
see them.

Variable steps
--------------
:meth:`System.step_variable` takes one macro step of any length (an input
event or a stop time off the grid, as ``fmpy.simulate_fmu`` does); it needs
every instance to step with the master step (no decimation).

Errors
------
An FMU failure mid-run raises :class:`~cosim.errors.FMUError` naming the
instance and the time; the system then refuses to step further. Observers have
already received every completed master step.
An FMU added with ``isolation="process"`` (:meth:`System.add_fmu`,
:mod:`cosim.fmi.proxy`) runs in a child process: a native crash in it is such
an FMUError too (naming the call and how the process ended), and a call that
hangs can be ended by a signal.

Example::

    system = System(FixedStepAlgorithm(to_ns(0.05)))
    system.add_fmu("v1.thrusters", paths["Thrusters4"]["3.0"], step_ns=to_ns(0.001))
    system.add_fmu("v1.vehicle", paths["Vehicle3DOF"]["3.0"], step_ns=to_ns(0.005))
    system.connect_by_name("v1.thrusters", "v1.vehicle", ["tau_X", "tau_Y", "tau_N"])
    system.setup(0)
    commands = system.input_writer([f"v1.thrusters.cmd{i}" for i in range(1, 5)])
    state = system.output_reader([f"v1.vehicle.{n}" for n in ("N", "E", "psi", "u", "v", "r")])
    for _ in range(100):
        commands.write(controller(state.read()))
        system.advance()          # one master step (50 ms)
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from cosim.clock import decimation, to_s
from cosim.errors import ConfigError, FMUError
from cosim.fmi.fmu import FMUInstance
from cosim.fmi.native import stepping
from cosim.fmi.proxy import IN_PROCESS, open_instance
from cosim.fmi.variables import (
    FLOAT64,
    FmiType,
    VariableBlock,
    connection_problem,
    convert_value,
    near_matches,
)

GAUSS_SEIDEL = "gauss-seidel"
JACOBI = "jacobi"

Observer = Callable[[int, "System"], None]


def _unknown_instance_message(name: str, known: Iterable[str]) -> str:
    known = list(known)
    matches = near_matches(name, known)
    hint = f"; did you mean {', '.join(repr(m) for m in matches)}?" if matches else f"; instances: {', '.join(known) or 'none'}"
    return f"the system has no instance {name!r}{hint}"


def describe_variable(slave, name: str) -> tuple[FmiType, tuple[int, ...]]:
    """The type and shape of a slave's variable: from its model description, Float64 scalar for other slaves.

    Raises
    ------
    FMUError
        No such variable (the message names it and its near matches).
    """
    if hasattr(slave, "variable_type"):
        return slave.variable_type(name), slave.shape(name)
    slave.real_block([name])  # resolves the name (or raises naming it)
    return FLOAT64, ()


def _typed_block(slave, names: Sequence[str]) -> VariableBlock:
    """A block of one type: :meth:`FMUInstance.block`, or ``real_block`` for slaves that only have Float64."""
    return slave.block(names) if hasattr(slave, "block") else slave.real_block(names)


@runtime_checkable
class Slave(Protocol):
    """What the master needs from a simulator (``FMUInstance`` implements it)."""

    output_names: list[str]
    input_names: list[str]

    def real_block(self, names: Sequence[str]) -> VariableBlock:
        """Resolve names once (raise FMUError naming an unknown one)."""

    def read(self, block: VariableBlock) -> np.ndarray:
        """Fill ``block.values`` and return it."""

    def write(self, block: VariableBlock) -> None:
        """Send ``block.values``."""

    def setup(self, start_ns: int) -> None:
        """Initialize at ``start_ns``."""

    def do_step(self, t_ns: int, h_ns: int) -> bool | None:
        """Advance from ``t_ns`` by ``h_ns``; a true result: the slave asks to end the simulation."""

    def terminate(self) -> None:
        """End the simulation."""


@dataclass(frozen=True)
class Connection:
    """A directed link from one instance's output to another's input.

    Parameters
    ----------
    source_instance, source_variable : str
        Where the value comes from.
    destination_instance, destination_variable : str
        Where it goes.
    """

    source_instance: str
    source_variable: str
    destination_instance: str
    destination_variable: str

    @property
    def source(self) -> str:
        """``"<instance>.<variable>"`` of the source."""
        return f"{self.source_instance}.{self.source_variable}"

    @property
    def destination(self) -> str:
        """``"<instance>.<variable>"`` of the destination."""
        return f"{self.destination_instance}.{self.destination_variable}"

    def __str__(self) -> str:
        return f"{self.source} -> {self.destination}"


@dataclass(frozen=True)
class FixedStepAlgorithm:
    """Fixed-step master algorithm on the integer-ns clock.

    Parameters
    ----------
    step_ns : int
        The master (macro) step [ns]; every instance's step must divide it.
    method : {"gauss-seidel", "jacobi"}
        Connection order, see the module docstring.
    """

    step_ns: int
    method: str = GAUSS_SEIDEL

    def __post_init__(self) -> None:
        if not isinstance(self.step_ns, int) or self.step_ns <= 0:
            raise ConfigError(f"master step: must be a positive integer number of ns, got {self.step_ns!r}")
        if self.method not in (GAUSS_SEIDEL, JACOBI):
            raise ConfigError(f"master method: must be {GAUSS_SEIDEL!r} or {JACOBI!r}, got {self.method!r}")


class _Member:
    """One instance of the system and its step."""

    __slots__ = ("name", "slave", "step_ns", "order", "owned", "incoming")

    def __init__(self, name: str, slave: Slave, step_ns: int, order: int, owned: bool) -> None:
        self.name = name
        self.slave = slave
        self.step_ns = step_ns
        self.order = order
        self.owned = owned
        self.incoming: list[_Transfer] = []


class _Transfer:
    """All connections from one source instance into one destination instance of one type pair, batched."""

    __slots__ = ("source", "destination", "source_block", "destination_block")

    def __init__(self, source: _Member, destination: _Member, pairs: list[tuple[str, str]]) -> None:
        self.source = source
        self.destination = destination
        self.source_block = _typed_block(source.slave, [s for s, _ in pairs])
        self.destination_block = _typed_block(destination.slave, [d for _, d in pairs])

    def run(self) -> None:
        values = self.source.slave.read(self.source_block)
        self.destination_block.values[:] = values
        self.destination.slave.write(self.destination_block)


def _as_slice(positions: np.ndarray) -> slice | np.ndarray:
    """``positions`` as a slice when they are consecutive (the usual case: one instance's names in a row).

    A slice moves the same values as the index array, without numpy's fancy indexing (the readers and
    writers run every control step).
    """
    if positions.size and np.array_equal(positions, np.arange(positions[0], positions[0] + positions.size)):
        return slice(int(positions[0]), int(positions[0]) + positions.size)
    return positions


class OutputReader:
    """Pre-resolved outputs of a system, read in the requested order.

    Created by :meth:`System.output_reader`; :meth:`read` does one batched
    FMI call per instance involved and no string work.
    """

    def __init__(self, names: Sequence[str], groups: list[tuple[Slave, VariableBlock, np.ndarray]]) -> None:
        self.names = tuple(names)
        self._groups = [(slave, block, _as_slice(positions)) for slave, block, positions in groups]

    def read(self, out: np.ndarray | None = None) -> np.ndarray:
        """The current values; a new array unless ``out`` is given."""
        target = np.empty(len(self.names)) if out is None else out
        for slave, block, positions in self._groups:
            target[positions] = slave.read(block)
        return target


class InputWriter:
    """Pre-resolved external inputs of a system, written in the given order.

    Created by :meth:`System.input_writer`; :meth:`write` does one batched
    FMI call per instance involved.
    """

    def __init__(self, names: Sequence[str], groups: list[tuple[Slave, VariableBlock, np.ndarray]]) -> None:
        self.names = tuple(names)
        self._groups = [(slave, block, _as_slice(positions)) for slave, block, positions in groups]
        self._shape = (len(self.names),)

    def write(self, values: Sequence[float] | np.ndarray) -> None:
        """Set the inputs; ``values`` in the order of :attr:`names`."""
        values = np.asarray(values, dtype=float)
        if values.shape != self._shape:
            raise ConfigError(f"input writer: expected {len(self.names)} values, got shape {values.shape}")
        for slave, block, positions in self._groups:
            block.values[:] = values[positions]
            slave.write(block)


class ValueReader:
    """Pre-resolved variables of any type, read as Python values in the requested order.

    Created by :meth:`System.value_reader`; :meth:`read` does one FMI call per
    (instance, type) and returns numbers, bools, strings, bytes, or numpy
    arrays for array variables.
    """

    def __init__(self, names: Sequence[str], groups: list[tuple[Slave, VariableBlock, list[int]]]) -> None:
        self.names = tuple(names)
        self._groups = groups

    def read(self) -> list:
        """The current values, in the order of :attr:`names`."""
        out: list = [None] * len(self.names)
        for slave, block, positions in self._groups:
            slave.read(block)
            for position, value in zip(positions, block.python_values()):
                out[position] = value
        return out


class ValueWriter:
    """Pre-resolved inputs of any type, written from Python values in the given order.

    Created by :meth:`System.value_writer`; :meth:`write` converts each value
    to its variable's type (an error names the variable) and does one FMI call
    per (instance, type).
    """

    def __init__(self, names: Sequence[str], groups: list[tuple[Slave, VariableBlock, list[int]]]) -> None:
        self.names = tuple(names)
        self._groups = groups

    def write(self, values: Sequence[Any]) -> None:
        """Set the inputs; ``values`` in the order of :attr:`names` (arrays as sequences)."""
        if len(values) != len(self.names):
            raise ConfigError(f"value writer: expected {len(self.names)} values, got {len(values)}")
        for slave, block, positions in self._groups:
            flat: list = []
            for position, name in zip(positions, block.names):
                variable = slave.variable(name) if hasattr(slave, "variable") else _ScalarFloat(name)
                try:
                    converted = convert_value(variable, block.type, values[position])
                except ValueError as error:
                    raise ConfigError(f"input {self.names[position]!r}: {error}") from None
                flat.extend(converted if isinstance(converted, list) else [converted])
            block.values[:] = flat
            slave.write(block)


class _ScalarFloat:
    """What :func:`~cosim.fmi.variables.convert_value` needs of a variable of a slave without a model description."""

    shape = ()

    def __init__(self, name: str) -> None:
        self.name = name


class TimeSeriesRecorder:
    """An observer that keeps one row per master step: the time and every named variable, of any type.

    Parameters
    ----------
    system : System
        The system to record from.
    names : sequence of str
        Qualified names (``"<instance>.<variable>"``).
    """

    def __init__(self, system: System, names: Sequence[str]) -> None:
        self.names = tuple(names)
        self._groups = system.blocks(self.names, "output")
        self.times_ns: list[int] = []
        self._rows: list[list] = []

    def __call__(self, t_ns: int, system: System) -> None:
        row = []
        for slave, block, _ in self._groups:
            values = slave.read(block)
            row.append(values.copy() if block.type.numeric else list(values))
        self.times_ns.append(t_ns)
        self._rows.append(row)

    def sample_now(self, system: System) -> None:
        """Record the current values (e.g. the initial ones, before the first step)."""
        self(system.time_ns, system)

    @property
    def rows(self) -> int:
        """How many rows were recorded."""
        return len(self._rows)

    def columns(self) -> dict[str, np.ndarray | list]:
        """Name -> its values over the rows: an array ``(rows, *shape)`` for numbers and Booleans,
        a list (of values, or of lists for arrays) for Strings and Binaries."""
        out: dict[str, Any] = {}
        for index, (_, block, positions) in enumerate(self._groups):
            start = 0
            for position, name, shape in zip(positions, block.names, block.shapes):
                n = int(np.prod(shape)) if shape else 1
                if block.type.numeric:
                    column = np.array([row[index][start:start + n] for row in self._rows],
                                      dtype=block.values.dtype).reshape((len(self._rows), *shape))
                else:
                    column = [row[index][start] if not shape else row[index][start:start + n] for row in self._rows]
                out[self.names[position]] = column
                start += n
        return {name: out[name] for name in self.names}

    def as_array(self) -> np.ndarray:
        """``(n_rows, 1 + n_outputs)`` floats, time [s] first (numeric scalars only)."""
        times = np.asarray(self.times_ns, dtype=float)[:, None] / 1e9
        columns = self.columns()
        for name, column in columns.items():
            if not isinstance(column, np.ndarray) or column.ndim != 1:
                raise ConfigError(f"recorder: {name!r} is not a numeric scalar; use columns()")
        if not self._rows:
            return np.empty((0, 1 + len(self.names)))
        return np.hstack([times, np.column_stack([columns[n].astype(float) for n in self.names])]) if self.names else times


class System:
    """Named instances, named connections and a fixed-step master algorithm.

    Parameters
    ----------
    algorithm : FixedStepAlgorithm
        Master step and connection order.
    """

    def __init__(self, algorithm: FixedStepAlgorithm) -> None:
        self.algorithm = algorithm
        #: Where :meth:`add_fmu` loads an FMU by default: ``"in_process"`` or ``"process"`` (a child process).
        self.fmu_isolation = IN_PROCESS
        self._members: dict[str, _Member] = {}
        self._connections: list[Connection] = []
        self._driven_inputs: dict[tuple[str, str], Connection] = {}
        self._observers: list[Observer] = []
        self._readers: dict[tuple[str, ...], OutputReader] = {}
        self._writers: dict[tuple[str, ...], InputWriter] = {}
        self._schedule: list[tuple[int, list[_Member]]] = []
        #: The C layer's calls of a master step (:meth:`_fmi2_batch`), or None: made at setup.
        self._fmi2_calls: tuple | None = None
        self._time_ns = 0
        self._initialized = False
        self._failed: FMUError | None = None
        #: What an instance's request to end the simulation does: ``"error"`` (an FMUError: a
        #: plant under a controller cannot just stop) or ``"stop"`` (FMPy's rule for a plain
        #: simulation: that step's row is recorded and the stepping ends; see :attr:`ended_by`).
        self.on_terminate_request = "error"
        self._ended_by: str | None = None

    # ------------------------------------------------------------ building

    @property
    def time_ns(self) -> int:
        """The current master time [ns]."""
        return self._time_ns

    @property
    def ended_by(self) -> str | None:
        """The instance that asked to end the simulation (``on_terminate_request = "stop"``), else None."""
        return self._ended_by

    @property
    def instance_names(self) -> list[str]:
        """Instance names in the order they were added."""
        return list(self._members)

    @property
    def connections(self) -> list[Connection]:
        """The connections, in the order they were made."""
        return list(self._connections)

    def instance(self, name: str) -> Slave:
        """The slave called ``name`` (ConfigError naming it if unknown)."""
        try:
            return self._members[name].slave
        except KeyError:
            raise ConfigError(_unknown_instance_message(name, self._members)) from None

    def add_instance(self, name: str, slave: Slave, step_ns: int, owned: bool = False) -> Slave:
        """Add a slave with its communication step.

        Parameters
        ----------
        name : str
            Unique instance name (may contain dots).
        slave : Slave
            An :class:`~cosim.fmi.fmu.FMUInstance` or any object implementing :class:`Slave`.
        step_ns : int
            The instance's communication step [ns]; must divide the master step.
        owned : bool
            Close the slave with :meth:`close` (set by :meth:`add_fmu`).

        Raises
        ------
        ConfigError
            Duplicate name, system already set up, or a step that does not
            divide the master step (the message names the instance).
        """
        if self._initialized:
            raise ConfigError(f"instance {name!r}: cannot add instances after setup()")
        if not name or name in self._members:
            raise ConfigError(f"instance {name!r}: instance names must be unique and non-empty")
        if not isinstance(step_ns, int):
            raise ConfigError(f"instance {name!r}: step must be an integer number of ns, got {step_ns!r}")
        decimation(self.algorithm.step_ns, step_ns, what=f"instance {name!r}")
        self._members[name] = _Member(name, slave, step_ns, len(self._members), owned)
        return slave

    def add_fmu(
        self, name: str, path: str | Path, step_ns: int, parameters: Mapping[str, Any] | None = None,
        logging_on: bool = False, isolation: str | None = None, log_calls: bool = False,
    ) -> FMUInstance:
        """Load an FMU as instance ``name`` (see :meth:`add_instance`), optionally setting parameters.

        ``isolation`` ``"in_process"`` loads it here, ``"process"`` in a child process
        (:class:`~cosim.fmi.proxy.ProxyFMUInstance`: a native crash or a hang of the FMU
        cannot end the master); default :attr:`fmu_isolation`.
        """
        if name in self._members:
            raise ConfigError(f"instance {name!r}: instance names must be unique and non-empty")
        decimation(self.algorithm.step_ns, step_ns, what=f"instance {name!r}")
        fmu = open_instance(path, name, logging_on, isolation or self.fmu_isolation, log_calls)
        try:
            if parameters:
                fmu.set_parameters(parameters)
            self.add_instance(name, fmu, step_ns, owned=True)
        except Exception:
            fmu.close()
            raise
        return fmu

    def split_name(self, qualified: str) -> tuple[str, str]:
        """``"v1.vehicle.tau_X"`` -> ``("v1.vehicle", "tau_X")`` (longest instance prefix wins).

        Raises
        ------
        ConfigError
            No instance name prefixes ``qualified``.
        """
        best = None
        for name in self._members:
            if qualified.startswith(name + ".") and len(qualified) > len(name) + 1:
                if best is None or len(name) > len(best):
                    best = name
        if best is None:
            instance_part = qualified.rsplit(".", 1)[0]
            raise ConfigError(f"{qualified!r} does not start with a known instance name; "
                              + _unknown_instance_message(instance_part, self._members))
        return best, qualified[len(best) + 1 :]

    def connect(self, connection: str | Connection, destination: str | None = None) -> Connection:
        """Connect an output to an input.

        Accepts ``"a.x -> b.y"``, ``Connection(...)``, or two qualified names
        ``connect("a.x", "b.y")``.

        Raises
        ------
        ConfigError
            Malformed text, unknown instance, input already driven, after setup.
        FMUError
            Unknown variable (the message names it and lists near matches).
        """
        if self._initialized:
            raise ConfigError(f"connection {connection}: cannot connect after setup()")
        if isinstance(connection, Connection):
            parsed = connection
        else:
            if destination is None:
                parts = [part.strip() for part in str(connection).split("->")]
                if len(parts) != 2 or not all(parts):
                    raise ConfigError(f"connection {connection!r}: expected 'instance.output -> instance.input'")
                source_text, destination_text = parts
            else:
                source_text, destination_text = str(connection).strip(), destination.strip()
            parsed = Connection(*self.split_name(source_text), *self.split_name(destination_text))
        for instance in (parsed.source_instance, parsed.destination_instance):
            self.instance(instance)
        if parsed.source_instance == parsed.destination_instance:
            raise ConfigError(f"connection {parsed}: an instance cannot be connected to itself")
        # Resolve now so an unknown variable or a type mismatch fails here, naming it.
        source_type, source_shape = describe_variable(self._members[parsed.source_instance].slave, parsed.source_variable)
        destination_type, destination_shape = describe_variable(
            self._members[parsed.destination_instance].slave, parsed.destination_variable)
        problem = connection_problem(source_type, destination_type)
        if problem is None and source_shape != destination_shape:
            problem = f"cannot connect shape {source_shape or 'scalar'} to shape {destination_shape or 'scalar'}"
        if problem is not None:
            raise ConfigError(f"connection {parsed}: {problem}")
        self._require_input(parsed.destination_instance, parsed.destination_variable, f"connection {parsed}")
        key = (parsed.destination_instance, parsed.destination_variable)
        if key in self._driven_inputs:
            raise ConfigError(f"connection {parsed}: {parsed.destination} is already driven by {self._driven_inputs[key]}")
        self._driven_inputs[key] = parsed
        self._connections.append(parsed)
        return parsed

    def connect_by_name(self, source: str, destination: str, variables: Iterable[str]) -> list[Connection]:
        """Connect equally named variables: ``source.v -> destination.v`` for each ``v``."""
        return [self.connect(Connection(source, v, destination, v)) for v in variables]

    def _require_input(self, instance: str, variable: str, what: str) -> None:
        inputs = getattr(self._members[instance].slave, "input_names", None)
        if inputs is not None and variable not in inputs:
            raise ConfigError(f"{what}: {instance}.{variable} is not an input of {instance!r} "
                              f"(inputs: {', '.join(inputs) or 'none'})")

    def add_observer(self, observer: Observer) -> None:
        """Call ``observer(t_ns, system)`` after every master step (and never again after a failure)."""
        self._observers.append(observer)

    # ------------------------------------------------------------ I/O

    def _groups(self, names: Sequence[str], purpose: str) -> list[tuple[Slave, VariableBlock, np.ndarray]]:
        by_instance: dict[str, list[tuple[int, str]]] = {}
        for position, qualified in enumerate(names):
            instance, variable = self.split_name(qualified)
            if purpose == "input" and (instance, variable) in self._driven_inputs:
                raise ConfigError(
                    f"input {qualified!r} is driven by the connection {self._driven_inputs[(instance, variable)]} "
                    "and cannot be set externally"
                )
            if purpose == "input":
                self._require_input(instance, variable, f"input {qualified!r}")
            by_instance.setdefault(instance, []).append((position, variable))
        groups = []
        for instance, entries in by_instance.items():
            slave = self._members[instance].slave
            block = slave.real_block([variable for _, variable in entries])
            groups.append((slave, block, np.array([position for position, _ in entries], dtype=np.intp)))
        return groups

    def blocks(self, names: Sequence[str], purpose: str = "output") -> list[tuple[Slave, VariableBlock, list[int]]]:
        """Qualified names grouped by (instance, type) into blocks: ``(slave, block, positions in names)``.

        ``purpose`` ``"input"`` checks that each may be written (an input no
        connection drives). Reading or writing a block is one FMI call.
        """
        by_key: dict[tuple[str, str], list[tuple[int, str]]] = {}
        for position, qualified in enumerate(names):
            instance, variable = self.split_name(qualified)
            if purpose == "input":
                if (instance, variable) in self._driven_inputs:
                    raise ConfigError(f"input {qualified!r} is driven by the connection "
                                      f"{self._driven_inputs[(instance, variable)]} and cannot be set externally")
                self._require_input(instance, variable, f"input {qualified!r}")
            type_, _ = describe_variable(self._members[instance].slave, variable)
            by_key.setdefault((instance, type_.name), []).append((position, variable))
        groups = []
        for (instance, _), entries in by_key.items():
            slave = self._members[instance].slave
            groups.append((slave, _typed_block(slave, [v for _, v in entries]), [p for p, _ in entries]))
        return groups

    def value_reader(self, names: Sequence[str]) -> ValueReader:
        """A handle reading ``names`` (qualified, any type) as Python values."""
        return ValueReader(names, self.blocks(names, "output"))

    def value_writer(self, names: Sequence[str]) -> ValueWriter:
        """A handle writing ``names`` (qualified inputs, any type) from Python values."""
        return ValueWriter(names, self.blocks(names, "input"))

    def output_reader(self, names: Sequence[str]) -> OutputReader:
        """A handle reading ``names`` (qualified) in that order; resolved once, cached."""
        key = tuple(names)
        reader = self._readers.get(key)
        if reader is None:
            reader = OutputReader(key, self._groups(key, "output"))
            self._readers[key] = reader
        return reader

    def input_writer(self, names: Sequence[str]) -> InputWriter:
        """A handle writing ``names`` (qualified) in that order; resolved once, cached."""
        key = tuple(names)
        writer = self._writers.get(key)
        if writer is None:
            writer = InputWriter(key, self._groups(key, "input"))
            self._writers[key] = writer
        return writer

    def get_outputs(self, names: Sequence[str]) -> np.ndarray:
        """Current values of ``names`` as an array, in that order (cached handle)."""
        return self.output_reader(names).read()

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """Set external inputs by qualified name, e.g. ``{"v1.vehicle.tau_X": 1.0}`` (cached handle)."""
        self.input_writer(tuple(values)).write(np.fromiter(values.values(), dtype=float, count=len(values)))

    # ------------------------------------------------------------ running

    def _topological_order(self) -> list[_Member]:
        members = list(self._members.values())
        successors: dict[str, set[str]] = {m.name: set() for m in members}
        indegree = {m.name: 0 for m in members}
        for connection in self._connections:
            if connection.destination_instance not in successors[connection.source_instance]:
                successors[connection.source_instance].add(connection.destination_instance)
                indegree[connection.destination_instance] += 1
        remaining = {m.name: m for m in members}
        order: list[_Member] = []
        while remaining:
            ready = [m for m in remaining.values() if indegree[m.name] == 0]
            # A cycle leaves nothing ready: break it at the earliest added instance.
            chosen = min(ready or remaining.values(), key=lambda m: m.order)
            order.append(chosen)
            del remaining[chosen.name]
            for successor in successors[chosen.name]:
                if successor in remaining:
                    indegree[successor] -= 1
        return order

    def setup(self, start_ns: int = 0, stop_ns: int | None = None,
              initial_inputs: Callable[[System], None] | None = None, tolerance: float | None = None) -> None:
        """Sort, batch the connections, initialize every instance at ``start_ns`` and propagate outputs.

        Parameters
        ----------
        start_ns : int
            Start time [ns].
        stop_ns : int, optional
            Stop time handed to the FMUs (``setupExperiment`` / ``enterInitializationMode``).
        initial_inputs : callable, optional
            ``initial_inputs(system)`` runs while every FMU is in initialization
            mode, to write inputs the initial outputs depend on (FMPy applies its
            input signal there).
        tolerance : float, optional
            Relative tolerance handed to the FMUs (for their internal solvers).

        Raises
        ------
        ConfigError
            No instances, or called twice.
        FMUError
            An instance failed to initialize (the message names it).
        """
        if self._initialized:
            raise ConfigError("system: setup() was already called")
        if not self._members:
            raise ConfigError("system: add at least one instance before setup()")
        order = self._topological_order()
        for member in order:
            member.incoming = self._incoming_transfers(member)
        period = self.algorithm.step_ns
        offsets = sorted({k * m.step_ns for m in order for k in range(decimation(period, m.step_ns, f"instance {m.name!r}"))})
        self._schedule = [(offset, [m for m in order if offset % m.step_ns == 0]) for offset in offsets]
        self._initialize(order, (start_ns, stop_ns, tolerance), initial_inputs)
        self._time_ns = start_ns
        self._initialized = True
        self._fmi2_calls = self._fmi2_batch()
        # Initial outputs flow along the connections, so t = start is consistent.
        for member in order:
            for transfer in member.incoming:
                self._run_transfer(transfer, start_ns)

    def _incoming_transfers(self, member: _Member) -> list[_Transfer]:
        """The connections into ``member``, one batch per (source instance, source type, destination type)."""
        pairs_by_key: dict[tuple[str, str, str], list[tuple[str, str]]] = {}
        for connection in self._connections:
            if connection.destination_instance == member.name:
                source = self._members[connection.source_instance].slave
                key = (connection.source_instance, describe_variable(source, connection.source_variable)[0].name,
                       describe_variable(member.slave, connection.destination_variable)[0].name)
                pairs_by_key.setdefault(key, []).append((connection.source_variable, connection.destination_variable))
        return [_Transfer(self._members[source], member, pairs) for (source, _, _), pairs in pairs_by_key.items()]

    def _initialize(self, order: list[_Member], experiment: tuple[int, int | None, float | None],
                    initial_inputs: Callable[[System], None] | None) -> None:
        """Every instance through initialization (FMUs: enter all, write the initial inputs, exit all).

        ``experiment`` is ``(start_ns, stop_ns, tolerance)``.
        """
        start_ns = experiment[0]

        def failed(member: _Member, error: FMUError) -> FMUError:
            return FMUError(f"instance {member.name!r} failed to initialize at t = {to_s(start_ns):.9g} s: {error}")

        fmus = [m for m in order if isinstance(m.slave, FMUInstance)]
        for member in order:
            try:
                if isinstance(member.slave, FMUInstance):
                    member.slave.enter_initialization_mode(*experiment)
                else:
                    member.slave.setup(start_ns)
            except FMUError as error:
                raise failed(member, error) from error
        if initial_inputs is not None:
            initial_inputs(self)
        for member in fmus:
            try:
                member.slave.exit_initialization_mode()
            except FMUError as error:
                raise failed(member, error) from error

    def _run_transfer(self, transfer: _Transfer, t_ns: int) -> None:
        try:
            transfer.run()
        except FMUError as error:
            self._fail(f"connection {transfer.source.name} -> {transfer.destination.name} failed at t = {to_s(t_ns):.9g} s: {error}", error)

    def _fail(self, message: str, cause: Exception) -> None:
        self._failed = FMUError(message)
        raise self._failed from cause

    def _terminate_requested(self, name: str, t_ns: int) -> None:
        if self.on_terminate_request == "stop":
            self._ended_by = self._ended_by or name
            return
        raise FMUError(f"FMU instance {name!r}: the FMU requested to terminate the simulation at t = {to_s(t_ns):.9g} s")

    def _check_running(self) -> None:
        if not self._initialized:
            raise ConfigError("system: call setup() before stepping")
        if self._ended_by is not None:
            raise FMUError(f"system: instance {self._ended_by!r} ended the simulation; create a new system")
        if self._failed is not None:
            raise FMUError(f"system: an earlier step failed ({self._failed}); create a new system")

    def _macro_step(self, length_ns: int | None = None, resume: tuple[int, int] = (0, 0)) -> None:
        """One master step; ``length_ns`` (variable step) replaces every instance's step.

        ``resume``: the step's first (offset, instance) to call, by place in the schedule (the C
        layer's batch stopped at the one before, :meth:`_batched_steps`; the system has no connections).
        """
        start = self._time_ns
        jacobi = self.algorithm.method == JACOBI
        fixed = length_ns is None
        first_offset, first_member = resume
        for offset, due in (self._schedule[first_offset:] if first_offset else self._schedule):
            t_ns = start + offset
            if jacobi:
                for member in due:
                    for transfer in member.incoming:
                        self._run_transfer(transfer, t_ns)
            if first_member:
                due, first_member = due[first_member:], 0
            for member in due:
                if member.incoming and not jacobi:
                    for transfer in member.incoming:
                        self._run_transfer(transfer, t_ns)
                try:
                    if member.slave.do_step(t_ns, member.step_ns if fixed else length_ns):
                        self._terminate_requested(member.name, t_ns)
                except FMUError as error:
                    self._instance_failed(member, t_ns, error)
        self._time_ns = start + (self.algorithm.step_ns if fixed else length_ns)
        for observer in self._observers:
            observer(self._time_ns, self)

    def _instance_failed(self, member: _Member, t_ns: int, error: FMUError) -> None:
        self._fail(f"instance {member.name!r} failed at t = {to_s(t_ns):.9g} s: {error}", error)

    def _fmi2_batch(self) -> tuple | None:
        """The C layer's calls of the system's steps (:meth:`_batched_steps`), or None when they need Python.

        Every instance an FMI 2.0 FMU (FMPy's call logger off), all stepping with one step (the
        master step or a divisor of it), and no connections: the master steps are then the
        instances' fmi2DoStep calls, in order, at every multiple of that step, and nothing else
        (observers are checked at each call: they may be added after setup).
        """
        members = list(self._members.values())
        if len({m.step_ns for m in members}) != 1 or any(due != self._schedule[0][1] for _, due in self._schedule):
            return None
        calls = []
        for member in self._schedule[0][1]:
            call = getattr(member.slave, "fmi2_step_call", None)
            call = call() if call is not None and not member.incoming else None
            if call is None:
                return None
            calls.append(call)
        return tuple(calls)

    def _batched_steps(self, steps: int) -> None:
        """``steps`` master steps in one C call (:func:`cosim.fmi.native.stepping.step_fmi2`).

        The same calls, arguments and order as ``steps`` times :meth:`_macro_step`. At a status past
        Warning the failing instance's status is handled as its own ``do_step`` would, and the rest
        is stepped in Python from there.
        """
        members = self._schedule[0][1]
        start, h_ns = self._time_ns, members[0].step_ns
        per_step = len(self._schedule)  # (instance steps per master step)
        done, failed, status = stepping.step_fmi2(self._fmi2_calls, start, h_ns, steps * per_step)
        for i, member in enumerate(members):  # (those before the failing one made step `done` too)
            member.slave.stepped_to(start + (done + (0 <= i < failed)) * h_ns)
        master_steps, offset = divmod(done, per_step)
        self._time_ns = start + master_steps * self.algorithm.step_ns
        if failed < 0:
            return
        t_ns, failing = self._time_ns + offset * h_ns, members[failed]
        try:
            if failing.slave.step_refused(t_ns, status):
                self._terminate_requested(failing.name, t_ns)
        except FMUError as error:
            self._instance_failed(failing, t_ns, error)
        last = failed == len(members) - 1
        self._macro_step(resume=(offset + last, 0 if last else failed + 1))
        for _ in range(steps - master_steps - 1):
            self._macro_step()

    def _steps(self, steps: int) -> None:
        """``steps`` master steps: in one C call when the system allows it (:meth:`_fmi2_batch`)."""
        if self._fmi2_calls is not None and not self._observers and steps * len(self._schedule) > 1:
            self._batched_steps(steps)
            return
        for _ in range(steps):
            self._macro_step()

    def step_variable(self, length_ns: int) -> None:
        """One macro step of ``length_ns`` instead of the master step (observers are called as after any step).

        Raises
        ------
        ConfigError
            A non-positive length, or an instance whose step is not the master
            step (decimation has no meaning for a step of another length).
        """
        self._check_running()
        if not isinstance(length_ns, int) or length_ns <= 0:
            raise ConfigError(f"step_variable: the step must be a positive integer number of ns, got {length_ns!r}")
        decimated = [m.name for m in self._members.values() if m.step_ns != self.algorithm.step_ns]
        if decimated:
            raise ConfigError(f"step_variable: instances {decimated} step with their own step, not the master step")
        self._macro_step(length_ns)

    def step(self) -> None:
        """One master step (``algorithm.step_ns``)."""
        self._check_running()
        self._macro_step()

    def advance(self, period_ns: int | None = None) -> None:
        """Advance by ``period_ns`` (default: one master step); it must be a multiple of the master step."""
        self._check_running()
        steps = 1 if period_ns is None else decimation(period_ns, self.algorithm.step_ns, "advance period")
        self._steps(steps)

    def step_until(self, t_ns: int) -> None:
        """Step until the master time is ``t_ns`` (a master-step multiple past the current time)."""
        self._check_running()
        if t_ns < self._time_ns:
            raise ConfigError(f"step_until: {to_s(t_ns)} s is before the current time {to_s(self._time_ns)} s")
        steps = decimation(t_ns - self._time_ns, self.algorithm.step_ns, "step_until") if t_ns > self._time_ns else 0
        self._steps(steps)

    def terminate(self) -> None:
        """Terminate every instance (errors are collected and raised once, after all were tried)."""
        problems = []
        for member in self._members.values():
            try:
                member.slave.terminate()
            except FMUError as error:
                problems.append(str(error))
        if problems:
            raise FMUError("; ".join(problems))

    def close(self) -> None:
        """Free the instances added with :meth:`add_fmu` (idempotent)."""
        for member in self._members.values():
            if member.owned and hasattr(member.slave, "close"):
                member.slave.close()

    def __enter__(self) -> System:
        return self

    def __exit__(self, *exc_info) -> None:
        try:
            if exc_info[0] is None and self._initialized and self._failed is None:
                self.terminate()
        finally:
            self.close()


__all__ = [
    "Connection",
    "FixedStepAlgorithm",
    "GAUSS_SEIDEL",
    "InputWriter",
    "JACOBI",
    "Observer",
    "OutputReader",
    "Slave",
    "System",
    "TimeSeriesRecorder",
    "ValueReader",
    "ValueWriter",
    "describe_variable",
]
