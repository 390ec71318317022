"""One FMU instance over FMPy: the Pythonic layer above FMPy's ctypes layer.

FMPy's ``FMU2Slave`` / ``FMU3Slave`` are the raw layer (methods named exactly
as the FMI C API); :mod:`cosim.fmi.variables` adds typed value buffers over
them. :class:`FMUInstance` sits above both and works for any FMI 2.0 or FMI 3.0
co-simulation FMU:

- loading checks the file (exists, is a zip archive with a model description,
  has a binary for this platform, has the co-simulation interface) and raises
  :class:`~cosim.errors.FMUError` naming the path and the problem
  (:func:`read_fmu_description`);
- variables are known by name with their type, causality, variability, unit,
  start value and shape (:meth:`FMUInstance.variable`, :meth:`FMUInstance.shape`);
  an unknown name raises ``FMUError`` with the closest matches;
- every type reads and writes in batches: :meth:`FMUInstance.block` resolves
  variables of one type once into a :class:`~cosim.fmi.variables.VariableBlock`
  whose ctypes buffers go straight to ``fmi2Get<Type>`` / ``fmi3Get<Type>``
  (the FMI 2.0 / 3.0 difference is hidden: one precomputed call per block);
  Float64 / Real blocks (:meth:`FMUInstance.real_block`) are the fast path the
  master and the plants use;
- :meth:`FMUInstance.get` / :meth:`FMUInstance.set` read and write one variable
  of any type by name (slow path: setup, tests, start values);
- time is the integer-nanosecond clock of :mod:`cosim.clock`
  (:meth:`FMUInstance.setup`, :meth:`FMUInstance.do_step`);
- a status of Discard, Error or Fatal raises ``FMUError`` carrying the
  messages the FMU logged (a logger callback captures them).

Typical use::

    with FMUInstance("fmus/build/Vehicle3DOF-fmi3.fmu", "v1.vehicle") as vehicle:
        vehicle.set_parameters({"u0": 0.5, "substeps": 2})
        vehicle.setup(0)
        tau = vehicle.real_block(["tau_X", "tau_Y", "tau_N"])
        state = vehicle.real_block(["N", "E", "psi", "u", "v", "r"])
        vehicle.set_real(tau, [1.0, 0.0, 0.0])
        vehicle.do_step(0, to_ns(0.05))
        x = vehicle.get_real(state)
"""

from __future__ import annotations

import collections
import ctypes
import functools
import hashlib
import itertools
import logging
import sys
import weakref
import zipfile
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import fmpy
import numpy as np
from fmpy import calloc, free
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Discard,
    fmi2LastSuccessfulTime,
    fmi2Terminated,
    fmi2True,
    fmi2Warning,
)
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64
from fmpy.model_description import read_model_description

from cosim.clock import to_ns, to_s
from cosim.errors import FMUError
from cosim.fmi.variables import (
    BINARY,
    FmiType,
    VariableBlock,
    convert_value,
    fmi_type,
    is_float64,
    unknown_variable_message,
    variable_shape,
)
from cosim.scratch import ScratchFolder

try:  # FMPy's compiled helper that formats the variadic FMI 2.0 messages
    from fmpy.logging import addLoggerProxy
except ImportError:  # without it the messages are passed on unformatted
    addLoggerProxy = None

LOGGER = logging.getLogger(__name__)

# FMPy's logger proxy (the C helper that formats FMI 2.0's variadic messages) keeps ONE Python logger for
# the whole process: the last one registered. So every FMI 2.0 instance registers the same dispatcher,
# which hands each message to the instance named by the componentEnvironment key the FMU passes back.
_FMI2_INSTANCES: weakref.WeakValueDictionary[int, FMUInstance] = weakref.WeakValueDictionary()
_FMI2_KEYS = itertools.count(1)


def _dispatch_fmi2_message(environment, instance_name, status, category, message) -> None:
    instance = _FMI2_INSTANCES.get(environment or 0)
    if instance is not None:
        instance._record_message(status, category, message)


_FMI2_LOGGER = fmi2CallbackLoggerTYPE(_dispatch_fmi2_message)

STATUS_LABELS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
#: How many FMU log messages an instance keeps for error reports.
_KEPT_MESSAGES = 20


#: What reading a damaged zip archive raises (zipfile checks every member's CRC as it reads it).
CORRUPT_ARCHIVE = (zipfile.BadZipFile, zlib.error, EOFError)

#: Zip-bomb limits, checked on the declared sizes of every member before anything is read or
#: extracted (``zipfile`` never inflates a member past its declared size, so they bound the disk used).
MAX_MEMBER_BYTES = 2**30
#: The whole archive, extracted.
MAX_ARCHIVE_BYTES = 4 * 2**30
MAX_MEMBERS = 20_000
#: Uncompressed / compressed size of one member above :data:`RATIO_CHECK_BYTES` (deflate reaches ~1000;
#: shared libraries and XML compress 3 to 20 times).
MAX_COMPRESSION_RATIO = 200
RATIO_CHECK_BYTES = 2**20


def check_archive_limits(archive: zipfile.ZipFile, path: Path, kind: str, error: type[Exception]) -> None:
    """Refuse a zip bomb: a member too large, too compressed, or too many or too large members in all.

    Raises
    ------
    error
        Naming the archive, the member and the limit it passes.
    """
    members = archive.infolist()
    if len(members) > MAX_MEMBERS:
        raise error(f"{path}: {kind} archive has {len(members)} members, more than the limit of {MAX_MEMBERS}")
    total = 0
    for info in members:
        size = info.file_size
        if size > MAX_MEMBER_BYTES:
            raise error(f"{path}: {kind} member {info.filename!r} would extract to {size} bytes, "
                        f"more than the limit of {MAX_MEMBER_BYTES} bytes per member (a zip bomb?); not extracted")
        if size > RATIO_CHECK_BYTES and size > MAX_COMPRESSION_RATIO * max(info.compress_size, 1):
            raise error(f"{path}: {kind} member {info.filename!r} is compressed {size / max(info.compress_size, 1):.0f} "
                        f"to 1, more than the limit of {MAX_COMPRESSION_RATIO} to 1 (a zip bomb?); not extracted")
        total += size
        if total > MAX_ARCHIVE_BYTES:
            raise error(f"{path}: {kind} archive would extract to more than {MAX_ARCHIVE_BYTES} bytes "
                        f"(the limit; passed at member {info.filename!r}); not extracted")


def archive_members(path: Path, kind: str, error: type[Exception]) -> set[str]:
    """The member names of a zip archive (an FMU or an SSP) after checking it exists and is a zip.

    A member whose data is damaged is found when it is read (:data:`CORRUPT_ARCHIVE`),
    e.g. at extraction: :func:`extract_archive`.

    Raises
    ------
    error
        Naming the file and the problem (``kind`` names what was expected, e.g. ``"FMU"``).
    """
    if not path.is_file():
        raise error(f"{kind} file not found: {path}")
    if not zipfile.is_zipfile(path):
        raise error(f"{path}: not an {kind} (not a zip archive)")
    try:
        with zipfile.ZipFile(path) as archive:
            check_archive_limits(archive, path, kind, error)
            return set(archive.namelist())
    except (*CORRUPT_ARCHIVE, OSError) as problem:
        raise error(f"{path}: corrupt {kind} archive: {problem}") from None


def extract_archive(path: Path, kind: str, error: type[Exception]) -> ScratchFolder:
    """Extract a zip archive into a new scratch folder (``error`` naming the file if a member is damaged).

    The archive is checked against the zip-bomb limits (:func:`check_archive_limits`) before anything is extracted.
    """
    try:
        with zipfile.ZipFile(path) as archive:
            check_archive_limits(archive, path, kind, error)
    except (*CORRUPT_ARCHIVE, OSError) as problem:
        raise error(f"{path}: corrupt {kind} archive: {problem}") from None
    folder = ScratchFolder(kind.lower())
    try:
        with zipfile.ZipFile(path) as archive:
            archive.extractall(folder.path)
    except (*CORRUPT_ARCHIVE, OSError) as problem:
        folder.close()
        raise error(f"{path}: corrupt {kind} archive: {problem}") from None
    except BaseException:
        folder.close()
        raise
    return folder


#: How many model descriptions a process keeps (:func:`read_fmu_description`): a run reads a few FMUs.
_KEPT_DESCRIPTIONS = 32
#: The model descriptions read in this process, by the SHA-256 of the FMU file's bytes.
_DESCRIPTIONS: collections.OrderedDict[bytes, Any] = collections.OrderedDict()


def read_fmu_description(path: str | Path):
    """The FMPy model description of a co-simulation FMU, after checking the file.

    A process reads the description of an unchanged file once: it is kept by the
    digest of the file's content (a campaign worker instantiates the same FMUs in
    every run; an SSP's components are extracted anew for every run, the same
    bytes under a new path). A file whose content changed is read and checked
    again; a file that fails a check is never kept. The description is shared:
    treat it as read-only.

    Raises
    ------
    FMUError
        The file is missing, is not a zip archive, is a corrupt archive, has no
        ``modelDescription.xml`` (or one FMPy cannot read), is FMI 1.0, has no
        co-simulation interface, or has no binary for this platform. The
        message names the file and the problem.
    """
    path = Path(path)
    key = _content_digest(path)
    if key is not None and key in _DESCRIPTIONS:
        _DESCRIPTIONS.move_to_end(key)
        return _DESCRIPTIONS[key]
    description = _read_checked_description(path)
    if key is not None and _content_digest(path) == key:  # (kept only if the file did not change while it was read)
        _DESCRIPTIONS[key] = description
        while len(_DESCRIPTIONS) > _KEPT_DESCRIPTIONS:
            _DESCRIPTIONS.popitem(last=False)
    return description


def _content_digest(path: Path) -> bytes | None:
    """The SHA-256 of the file's bytes (None if it is no file or cannot be read: the checks then say why)."""
    try:
        if not path.is_file():
            return None
        digest = hashlib.sha256()
        with path.open("rb") as file:
            for chunk in iter(lambda: file.read(1 << 20), b""):
                digest.update(chunk)
        return digest.digest()
    except OSError:
        return None


def _read_checked_description(path: Path):
    """:func:`read_fmu_description` without the process's store of descriptions."""
    if "modelDescription.xml" not in archive_members(path, "FMU", FMUError):
        raise FMUError(f"{path}: not an FMU (no modelDescription.xml in the archive)")
    try:
        description = read_model_description(str(path), validate=False)
    except CORRUPT_ARCHIVE as error:
        raise FMUError(f"{path}: corrupt FMU archive: {error}") from None
    except Exception as error:  # FMPy raises bare exceptions for broken files
        raise FMUError(f"{path}: cannot read the model description: {error}") from None
    if description.fmiVersion != "2.0" and not description.fmiVersion.startswith("3."):
        raise FMUError(f"{path}: FMI {description.fmiVersion} is not supported (only 2.0 and 3.0)")
    if description.coSimulation is None:
        raise FMUError(f"{path}: the FMU has no co-simulation interface (only model exchange)")
    platforms = fmpy.supported_platforms(str(path))
    if fmpy.platform not in platforms:
        raise FMUError(f"{path}: no binary for this platform ({fmpy.platform}); the FMU has "
                       f"{', '.join(p for p in platforms if p != 'c-code') or 'none'}"
                       f"{' and C sources (compile them with fmpy compile)' if 'c-code' in platforms else ''}")
    return description


def settable_before_initialization(variable) -> bool:
    """Whether a start value may be set right after instantiation (FMPy's rule, from the FMI state tables)."""
    return variable.causality == "input" or (variable.variability != "constant" and variable.initial in ("approx", "exact"))


def settable_in_initialization(variable) -> bool:
    """Whether a start value may be set in initialization mode (FMPy's rule)."""
    return (variable.causality == "input"
            or (variable.causality != "parameter" and variable.variability == "tunable")
            or (variable.variability != "constant" and variable.initial == "exact"))


def log_fmu_messages(stream=None) -> None:
    """Print every message the FMUs log (``--fmi-logging``) to ``stream`` (default stderr), once per process."""
    if any(getattr(h, "_fmu_messages", False) for h in LOGGER.handlers):
        return
    handler = logging.StreamHandler(stream)
    handler._fmu_messages = True
    handler.setFormatter(logging.Formatter("%(message)s"))
    LOGGER.addHandler(handler)
    LOGGER.setLevel(logging.DEBUG)


class FMUInstance:
    """One co-simulation instance of an FMI 2.0 or FMI 3.0 FMU.

    The FMU is extracted to a private :class:`~cosim.scratch.ScratchFolder` and instantiated at
    construction; start values and parameters may then be set until :meth:`setup`.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.fmu`` file.
    instance_name : str, optional
        Name of the instance (default: the model identifier); used in messages.
    logging_on : bool
        Ask the FMU for debug logging (messages go to the ``cosim.fmi.fmu`` logger).
    log_calls : bool
        Print every FMI call with its arguments and status to stderr (FMPy's ``fmi_call_logger``).

    Raises
    ------
    FMUError
        The file is not a usable co-simulation FMU (see :func:`read_fmu_description`)
        or cannot be instantiated.
    """

    def __init__(self, path: str | Path, instance_name: str | None = None, logging_on: bool = False,
                 log_calls: bool = False) -> None:
        self._describe(path, instance_name)
        self._fmu: Any = None
        self._handle: Any = None
        self._terminated = False
        self._initialized = False
        self._in_initialization = False
        self._deferred_start_values: dict[str, Any] = {}
        self._time_ns = 0
        self._extracted = extract_archive(self.path, "FMU", FMUError)
        self._unzip_dir = self._extracted.path
        self._cleanup = self._extracted.close
        try:
            self._instantiate(logging_on, log_calls)
        except FMUError:
            self._cleanup()
            raise

    # ------------------------------------------------------------------ loading

    def _describe(self, path: str | Path, instance_name: str | None) -> None:
        """What is known of the FMU before it is loaded: its file, model description, version, name, variables."""
        self.path = Path(path)
        description = read_fmu_description(self.path)
        self.model_description = description
        self.fmi_version = "2.0" if description.fmiVersion == "2.0" else "3.0"
        self.model_identifier = description.coSimulation.modelIdentifier
        self.name = instance_name or self.model_identifier
        self.variables = {variable.name: variable for variable in description.modelVariables}
        self._errors: list[str] = []
        self._messages: list[str] = []

    def _instantiate(self, logging_on: bool, log_calls: bool = False) -> None:
        common = dict(
            guid=self.model_description.guid,
            unzipDirectory=str(self._unzip_dir),
            modelIdentifier=self.model_identifier,
            instanceName=self.name,
        )
        if log_calls:  # FMPy's fmiCallLogger: every FMI call with its arguments and status
            common["fmiCallLogger"] = lambda text: print(f"[FMI] {text}", file=sys.stderr, flush=True)
        try:
            if self.fmi_version == "2.0":
                self._instantiate_fmi2(common, logging_on)
            else:
                self._instantiate_fmi3(common, logging_on)
        except FMUError:
            raise
        except Exception as error:
            raise FMUError(f"{self.path}: cannot instantiate {self.name!r}: {error}{self._logged_suffix()}") from error
        self._handle = self._fmu.component
        if not self._handle:
            raise FMUError(f"{self.path}: cannot instantiate {self.name!r}: the FMU returned no instance"
                           f"{self._logged_suffix()}")

    def _instantiate_fmi2(self, common: dict, logging_on: bool) -> None:
        self._fmu = FMU2Slave(**common)
        key = next(_FMI2_KEYS)
        _FMI2_INSTANCES[key] = self
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = _FMI2_LOGGER
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        callbacks.componentEnvironment = key
        if addLoggerProxy is not None:
            addLoggerProxy(ctypes.byref(callbacks))
        self._callbacks = callbacks
        self._fmu.instantiate(callbacks=callbacks, loggingOn=logging_on)
        self._do_step_function = _unlogged(self._fmu, "fmi2DoStep")
        self._no_set_prior = fmi2True

    def _instantiate_fmi3(self, common: dict, logging_on: bool) -> None:
        self._fmu = FMU3Slave(**common)
        self._fmu.instantiate(loggingOn=logging_on, logMessage=self._on_fmi3_message)
        self._do_step_function = _unlogged(self._fmu, "fmi3DoStep")
        self._event_needed = fmi3Boolean()
        self._terminate_requested = fmi3Boolean()
        self._early_return = fmi3Boolean()
        self._last_successful_time = fmi3Float64()
        self._step_flags = tuple(
            ctypes.byref(flag)
            for flag in (self._event_needed, self._terminate_requested, self._early_return, self._last_successful_time)
        )

    def _on_fmi3_message(self, environment, status, category, message) -> None:
        self._record_message(status, category, message)

    def _record_message(self, status: int, category: bytes | None, message: bytes | None) -> None:
        text = (message or b"").decode("utf-8", errors="replace")
        label = STATUS_LABELS[status] if 0 <= status < len(STATUS_LABELS) else str(status)
        self._messages.append(f"[{label}] {text}")
        del self._messages[:-_KEPT_MESSAGES]
        if status >= 2:
            # Surfaced in the FMUError raised for the failing call.
            self._errors.append(text)
            LOGGER.debug("%s: [%s] %s", self.name, label, text)
        elif status == 1:
            LOGGER.warning("%s: [%s] %s", self.name, label, text)
        else:
            LOGGER.debug("%s: [%s] %s", self.name, label, text)

    def _logged_suffix(self) -> str:
        if self._errors:
            text = "; ".join(self._errors)
            self._errors.clear()
            return f": {text}"
        if self._messages:
            return f" (last FMU message: {self._messages[-1]})"
        return " (the FMU logged no message)"

    def _failure(self, action: str, error: Exception, time_ns: int | None = None) -> FMUError:
        when = f" at t = {to_s(time_ns):.9g} s" if time_ns is not None else ""
        if isinstance(error, FMICallException):
            label = STATUS_LABELS[error.status] if 0 <= error.status < len(STATUS_LABELS) else str(error.status)
            what = f"{error.function} returned {label}"
        else:
            what = str(error)
        return FMUError(f"FMU instance {self.name!r} ({self.path.name}): {action}{when} failed, {what}{self._logged_suffix()}")

    # -------------------------------------------------------------- variables

    def _names_with(self, *causalities: str) -> list[str]:
        return [v.name for v in self.model_description.modelVariables if v.causality in causalities]

    @property
    def output_names(self) -> list[str]:
        """Names of the variables with causality ``output``, in model-description order."""
        return self._names_with("output")

    @property
    def input_names(self) -> list[str]:
        """Names of the variables with causality ``input``."""
        return self._names_with("input")

    @property
    def parameter_names(self) -> list[str]:
        """Names of the variables with causality ``parameter`` or ``structuralParameter``."""
        return self._names_with("parameter", "structuralParameter")

    @property
    def time_ns(self) -> int:
        """The instance's current communication point [ns]."""
        return self._time_ns

    def _owner(self) -> str:
        return f"FMU instance {self.name!r} ({self.path.name})"

    def variable(self, name: str):
        """The FMPy model variable called ``name`` (type, causality, variability, unit, start, dimensions).

        Raises
        ------
        FMUError
            No such variable; the message lists the closest names.
        """
        try:
            return self.variables[name]
        except KeyError:
            raise FMUError(unknown_variable_message(name, self._owner(), self.variables)) from None

    def variable_type(self, name: str) -> FmiType:
        """The :class:`~cosim.fmi.variables.FmiType` of a variable (FMUError naming it if unknown or unsupported)."""
        variable = self.variable(name)
        type_ = fmi_type(variable.type, self.fmi_version)
        if type_ is None:
            raise FMUError(f"{self._owner()}: variable {name!r} is of type {variable.type}, which is not supported")
        return type_

    def shape(self, name: str) -> tuple[int, ...]:
        """A variable's shape: ``()`` for a scalar, its dimensions for an FMI 3.0 array."""
        return variable_shape(self.variable(name))

    def block(self, names: Sequence[str]) -> VariableBlock:
        """Resolve variables of ONE type once, for batched access with one FMI call.

        Raises
        ------
        FMUError
            A name is unknown, its type is unsupported, or the names have different types.
        """
        types = [self.variable_type(name) for name in names]
        if len({t.name for t in types}) > 1:
            listing = ", ".join(f"{n} ({t.name})" for n, t in zip(names, types))
            raise FMUError(f"{self._owner()}: one block holds variables of one type, got {listing}")
        type_ = types[0] if types else fmi_type("Real" if self.fmi_version == "2.0" else "Float64", self.fmi_version)
        block = VariableBlock(names, [self.variables[n].valueReference for n in names], type_,
                              [self.shape(n) for n in names])
        self._bind(block)
        return block

    def _bind(self, block: VariableBlock) -> None:
        """Precompute the block's FMI get and set calls (one per block, the version difference resolved here)."""
        prefix = "fmi2" if self.fmi_version == "2.0" else "fmi3"
        getter = _unlogged(self._fmu, f"{prefix}Get{block.type.accessor}")
        setter = _unlogged(self._fmu, f"{prefix}Set{block.type.accessor}")
        head = (self._handle, block.c_references, block.size)
        if block.type.category == BINARY:
            values = (block.c_sizes, block.c_values, block.count)
        elif self.fmi_version == "2.0":
            values = (block.c_values,)
        else:
            values = (block.c_values, block.count)
        block.get = functools.partial(getter, *head, *values)
        block.set = functools.partial(setter, *head, *values)

    def _refused(self, verb: str, block: VariableBlock, status: int) -> FMICallException:
        """The error of ``block``'s get or set call whose status is past Warning (FMPy's rule, see :func:`_unlogged`)."""
        return FMICallException(function=f"{'fmi2' if self.fmi_version == '2.0' else 'fmi3'}{verb}{block.type.accessor}",
                                status=status)

    def real_block(self, names: Sequence[str]) -> VariableBlock:
        """Resolve Float64 / Real scalars once, for fast batched access (the master's and the plants' path).

        Raises
        ------
        FMUError
            A name is unknown, not a Float64 / Real variable, or an array.
        """
        for name in names:
            variable = self.variable(name)
            if not is_float64(variable.type):
                raise FMUError(
                    f"FMU instance {self.name!r}: variable {name!r} is of type {variable.type}, not Float64/Real"
                )
            if variable_shape(variable):
                raise FMUError(f"FMU instance {self.name!r}: array variable {name!r} has no fast path (use block())")
        return self.block(names)

    def read(self, block: VariableBlock) -> np.ndarray | list:
        """Fill ``block.values`` from the FMU and return it (no copy)."""
        if block.size:
            try:
                status = block.get()
                if status > fmi2Warning:  # (the check inline: reads and writes are the master's innermost calls)
                    raise self._refused("Get", block, status)
            except Exception as error:
                raise self._failure(f"reading {', '.join(block.names)}", error, self._time_ns) from error
            if block.text:
                block.decode()
        return block.values

    def write(self, block: VariableBlock) -> None:
        """Send ``block.values`` to the FMU."""
        if block.size:
            if block.text:
                block.encode()
            try:
                status = block.set()
                if status > fmi2Warning:
                    raise self._refused("Set", block, status)
            except Exception as error:
                raise self._failure(f"setting {', '.join(block.names)}", error, self._time_ns) from error

    def get_real(self, block: VariableBlock) -> np.ndarray:
        """The current values of a block, as a new array."""
        return self.read(block).copy()

    def set_real(self, block: VariableBlock, values: Sequence[float] | np.ndarray) -> None:
        """Set the values of a block (same order as ``block.names``)."""
        block.values[:] = values
        self.write(block)

    def get(self, name: str) -> Any:
        """One variable's value by name, of any type: a number, bool, str, bytes, or a numpy array (slow path)."""
        return self.read_values(self.block([name]))[0]

    def read_values(self, block: VariableBlock) -> list:
        """Read a block; one Python value per variable (see :meth:`~cosim.fmi.variables.VariableBlock.python_values`)."""
        self.read(block)
        return block.python_values()

    def set(self, name: str, value: Any) -> None:
        """Set one variable by name, of any type (slow path: setup, start values, tests).

        Raises
        ------
        FMUError
            Unknown name, a value that does not fit the type, or the FMU refused it.
        """
        block = self.block([name])
        try:
            converted = convert_value(self.variables[name], block.type, value)
        except ValueError as error:
            raise FMUError(f"FMU instance {self.name!r}: {error}") from None
        block.values[:] = converted if isinstance(converted, list) else [converted]
        if block.text:
            block.encode()
        try:
            status = block.set()
            if status > fmi2Warning:
                raise self._refused("Set", block, status)
        except Exception as error:
            raise self._failure(f"setting {name} = {value!r}", error, self._time_ns) from error

    # -------------------------------------------------------------- lifecycle

    def set_parameters(self, values: Mapping[str, Any]) -> None:
        """Set start values and parameters by name before :meth:`setup` (FMPy's rules of when).

        A value is set now if the variable may be set after instantiation (an
        input, or ``initial`` exact/approx), else in initialization mode
        (e.g. a tunable local); any other variable is refused before the FMU is called.

        Raises
        ------
        FMUError
            Unknown name, a variable that cannot take a start value, a value of
            the wrong type, called after setup, or the FMU rejected the value.
        """
        if self._initialized:
            raise FMUError(f"FMU instance {self.name!r}: parameters must be set before setup()")
        for name, value in values.items():
            variable = self.variable(name)
            if settable_before_initialization(variable) or self._in_initialization:
                self.set(name, value)
            elif settable_in_initialization(variable):
                self._deferred_start_values[name] = value
            else:
                raise FMUError(f"FMU instance {self.name!r}: {name!r} cannot be given a start value "
                               f"(causality {variable.causality}, variability {variable.variability}, "
                               f"initial {variable.initial})")

    def enter_initialization_mode(self, start_ns: int = 0, stop_ns: int | None = None,
                                  tolerance: float | None = None) -> None:
        """Start initialization at ``start_ns`` (FMI 2.0: setupExperiment first); deferred start values are set.

        ``stop_ns`` and ``tolerance`` (relative, for an FMU's internal solver) are handed over when given.
        """
        stop = to_s(stop_ns) if stop_ns is not None else None
        try:
            if self.fmi_version == "2.0":
                self._fmu.setupExperiment(tolerance=tolerance, startTime=to_s(start_ns), stopTime=stop)
                self._fmu.enterInitializationMode()
            else:
                self._fmu.enterInitializationMode(tolerance=tolerance, startTime=to_s(start_ns), stopTime=stop)
        except Exception as error:
            raise self._failure("initialization", error, start_ns) from error
        self._time_ns = start_ns
        self._in_initialization = True
        deferred, self._deferred_start_values = self._deferred_start_values, {}
        for name, value in deferred.items():
            self.set(name, value)

    def exit_initialization_mode(self) -> None:
        """End initialization: the FMU computes its initial outputs."""
        try:
            self._fmu.exitInitializationMode()
        except Exception as error:
            raise self._failure("initialization", error, self._time_ns) from error
        self._in_initialization = False
        self._initialized = True

    def setup(self, start_ns: int = 0, stop_ns: int | None = None) -> None:
        """Initialize the instance at ``start_ns`` (enter and exit initialization mode)."""
        self.enter_initialization_mode(start_ns, stop_ns)
        self.exit_initialization_mode()

    def do_step(self, t_ns: int, h_ns: int) -> bool:
        """Advance from the communication point ``t_ns`` by ``h_ns`` [ns].

        Returns ``True`` when the FMU asked to end the simulation (FMI 3.0
        ``terminateSimulation``; FMI 2.0 ``fmi2Discard`` with the
        ``fmi2Terminated`` status, the instance then standing at its
        ``fmi2LastSuccessfulTime``), as FMPy's co-simulation loop reads it.
        The master decides what that means (:class:`~cosim.fmi.master.System`).

        Raises
        ------
        FMUError
            The FMU returned Discard (without asking to terminate), Error or
            Fatal; the message carries what the FMU logged.
        """
        try:
            if self.fmi_version == "2.0":  # (inline, not a method of its own: the innermost call of every run)
                status = self._do_step_function(self._handle, t_ns / 1e9, h_ns / 1e9, self._no_set_prior)
                if status > fmi2Warning:  # (FMPy's rule, as in _unlogged)
                    return self._fmi2_step_refused(status)
                self._time_ns = t_ns + h_ns
                return False
            status = self._do_step_function(self._handle, t_ns / 1e9, h_ns / 1e9, True, *self._step_flags)
            if status > fmi2Warning:  # (FMPy's rule, as in _unlogged; fmi3Warning is 1 too)
                raise FMICallException(function="fmi3DoStep", status=status)
        except Exception as error:
            raise self._failure("doStep", error, t_ns) from error
        self._time_ns = t_ns + h_ns
        return bool(self._terminate_requested.value)

    def fmi2_step_call(self) -> tuple[int, int, int] | None:
        """For a caller of ``fmi2DoStep`` in C (:mod:`cosim.fmi.native`): its address, the instance's and
        ``noSetFMUStatePriorToCurrentPoint``.

        None unless the instance is FMI 2.0 and FMPy's call logger is off (with it on, every call goes
        through FMPy and is logged). After the C caller's steps, :meth:`stepped_to` or
        :meth:`step_refused` tell the instance what happened.
        """
        if self.fmi_version != "2.0" or self._fmu is None or self._fmu.fmiCallLogger is not None:
            return None
        # (the component is fmi2Instantiate's c_void_p result, which ctypes hands over as an int)
        return ctypes.cast(self._do_step_function, ctypes.c_void_p).value, self._handle, self._no_set_prior

    def stepped_to(self, t_ns: int) -> None:
        """Steps made by a C caller (:meth:`fmi2_step_call`) brought the instance to ``t_ns``."""
        self._time_ns = t_ns

    def step_refused(self, t_ns: int, status: int) -> bool:
        """A C caller's step from ``t_ns`` returned ``status`` past Warning: what :meth:`do_step` makes of it."""
        try:
            return self._fmi2_step_refused(status)
        except Exception as error:
            raise self._failure("doStep", error, t_ns) from error

    def _fmi2_step_refused(self, status: int) -> bool:
        """An ``fmi2DoStep`` status past Warning: True if the FMU asked to end the simulation (the
        instance then stands at its ``fmi2LastSuccessfulTime``), else the :class:`FMICallException`."""
        if status != fmi2Discard or not self._fmu.getBooleanStatus(fmi2Terminated):
            raise FMICallException(function="fmi2DoStep", status=status)
        self._time_ns = to_ns(self._fmu.getRealStatus(fmi2LastSuccessfulTime))
        return True

    def terminate(self) -> None:
        """End the simulation of this instance (idempotent)."""
        if self._terminated or self._fmu is None:
            return
        self._terminated = True
        if not self._initialized:
            return
        try:
            self._fmu.terminate()
        except Exception as error:
            raise self._failure("terminate", error, self._time_ns) from error

    def close(self) -> None:
        """Free the instance, unload the library and delete the extracted files (idempotent)."""
        if self._fmu is not None:
            fmu, self._fmu = self._fmu, None
            try:
                fmu.freeInstance()
            except Exception as error:  # freeing a failed instance may itself fail; keep closing
                LOGGER.debug("%s: freeInstance failed: %s", self.name, error)
            try:
                fmu.freeLibrary()
            except Exception as error:
                LOGGER.debug("%s: freeLibrary failed: %s", self.name, error)
        self._cleanup()

    def __enter__(self) -> FMUInstance:
        return self

    def __exit__(self, *exc_info) -> None:
        try:
            if exc_info[0] is None:
                self.terminate()
        finally:
            self.close()

    def __repr__(self) -> str:
        return f"FMUInstance({str(self.path)!r}, {self.name!r}, fmi={self.fmi_version})"


def _unlogged(fmu, name: str):
    """The FMI function ``name``: its C function itself when FMPy's call logger is off, else FMPy's wrapper.

    FMPy's wrapper looks the C function up, calls it, logs the call if its
    ``fmiCallLogger`` is on, and raises :class:`FMICallException` for a status
    past Warning. The step and the batched get and set are the master's
    innermost calls, so without a logger they call the C function directly and
    the caller checks the status as FMPy would. With a call logger every call
    goes through FMPy and is logged.
    """
    return getattr(fmu, name) if fmu.fmiCallLogger is not None else fmu._functions[name]


__all__ = [
    "FMUInstance",
    "VariableBlock",
    "archive_members",
    "extract_archive",  # defined in cosim.fmi.variables; the slaves of cosim.actuation.esc import it from here
    "read_fmu_description",
    "settable_before_initialization",
    "settable_in_initialization",
]

