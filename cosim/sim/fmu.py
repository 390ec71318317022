"""One FMU instance over FMPy: the Pythonic layer above FMPy's ctypes layer.

FMPy's ``FMU2Slave`` / ``FMU3Slave`` are the raw layer (methods named exactly
as the FMI C API). :class:`FMUInstance` sits above it and works for any FMI 2.0
or FMI 3.0 co-simulation FMU:

- loading checks the file and the co-simulation interface and raises
  :class:`~cosim.errors.FMUError` naming the path;
- variable names are resolved to value references once
  (:meth:`FMUInstance.real_block`); an unknown name raises ``FMUError`` naming
  it with the closest matches;
- the hot path reads and writes Float64 (FMI 2.0 ``Real``) values in batches
  through pre-resolved :class:`VariableBlock` handles, whose ctypes buffers are
  passed straight to ``fmi2GetReal`` / ``fmi3GetFloat64`` (the FMI 2.0 / 3.0
  difference is hidden);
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

import ctypes
import difflib
import logging
import shutil
import weakref
from collections.abc import Iterable, Mapping, Sequence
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
    fmi2True,
)
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64
from fmpy.model_description import read_model_description

from cosim.clock import to_s
from cosim.errors import FMUError

LOGGER = logging.getLogger(__name__)

STATUS_LABELS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_REAL_TYPES = {"Real", "Float64"}
#: How many FMU log messages an instance keeps for error reports.
_KEPT_MESSAGES = 20


class VariableBlock:
    """A pre-resolved batch of Float64 variables of one instance.

    Created by :meth:`FMUInstance.real_block` (or by any slave's
    ``real_block``); reading and writing a block costs one FMI call and no
    string work.

    Parameters
    ----------
    names : sequence of str
        The variable names, in the order of :attr:`values`.
    value_references : sequence of int
        Their value references (or any integer keys a slave understands).

    Attributes
    ----------
    names : tuple of str
        Variable names.
    value_references : tuple of int
        Value references in the same order.
    values : numpy.ndarray
        The block's float64 buffer (shared with the ctypes buffer handed to
        the FMU): :meth:`FMUInstance.read` fills it, :meth:`FMUInstance.write`
        sends it.
    """

    __slots__ = ("names", "value_references", "c_references", "c_values", "values", "size")

    def __init__(self, names: Sequence[str], value_references: Sequence[int]) -> None:
        self.names = tuple(names)
        self.value_references = tuple(int(vr) for vr in value_references)
        self.size = len(self.names)
        self.c_references = (ctypes.c_uint32 * self.size)(*self.value_references)
        self.c_values = (ctypes.c_double * self.size)()
        self.values = np.ctypeslib.as_array(self.c_values) if self.size else np.zeros(0)

    def __repr__(self) -> str:
        return f"VariableBlock({list(self.names)!r})"


def near_matches(name: str, candidates: Iterable[str], count: int = 5) -> list[str]:
    """The names among ``candidates`` closest to ``name`` (for error messages)."""
    candidates = list(candidates)
    matches = difflib.get_close_matches(name, candidates, n=count, cutoff=0.5)
    if not matches:
        lowered = name.lower()
        matches = [c for c in candidates if lowered in c.lower() or c.lower() in lowered][:count]
    return matches


def unknown_variable_message(name: str, owner: str, candidates: Iterable[str]) -> str:
    """``"<owner> has no variable 'x'; did you mean ...?"``."""
    matches = near_matches(name, candidates)
    hint = f"; did you mean {', '.join(repr(m) for m in matches)}?" if matches else ""
    return f"{owner} has no variable {name!r}{hint}"


class FMUInstance:
    """One co-simulation instance of an FMI 2.0 or FMI 3.0 FMU.

    The FMU is extracted to a private temporary folder and instantiated at
    construction; parameters may then be set until :meth:`setup`.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.fmu`` file.
    instance_name : str, optional
        Name of the instance (default: the model identifier); used in messages.
    logging_on : bool
        Ask the FMU for debug logging (messages go to the ``cosim.sim.fmu`` logger).

    Raises
    ------
    FMUError
        The file is missing or not an FMU, the FMU has no co-simulation
        interface, is FMI 1.0, or cannot be instantiated.
    """

    def __init__(self, path: str | Path, instance_name: str | None = None, logging_on: bool = False) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise FMUError(f"FMU file not found: {self.path}")
        try:
            description = read_model_description(str(self.path), validate=False)
        except Exception as error:  # FMPy raises bare exceptions for broken files
            raise FMUError(f"{self.path}: cannot read the model description: {error}") from error
        if description.coSimulation is None:
            raise FMUError(f"{self.path}: the FMU has no co-simulation interface (only model exchange)")
        if description.fmiVersion not in ("2.0",) and not description.fmiVersion.startswith("3."):
            raise FMUError(f"{self.path}: FMI {description.fmiVersion} is not supported (only 2.0 and 3.0)")

        self.model_description = description
        self.fmi_version = "2.0" if description.fmiVersion == "2.0" else "3.0"
        self.model_identifier = description.coSimulation.modelIdentifier
        self.name = instance_name or self.model_identifier
        self.variables = {variable.name: variable for variable in description.modelVariables}
        self._errors: list[str] = []
        self._messages: list[str] = []
        self._fmu: Any = None
        self._handle: Any = None
        self._terminated = False
        self._initialized = False
        self._time_ns = 0
        self._unzip_dir = Path(fmpy.extract(str(self.path)))
        self._cleanup = weakref.finalize(self, shutil.rmtree, str(self._unzip_dir), True)
        try:
            self._instantiate(logging_on)
        except FMUError:
            self._cleanup()
            raise

    # ------------------------------------------------------------------ loading

    def _instantiate(self, logging_on: bool) -> None:
        common = dict(
            guid=self.model_description.guid,
            unzipDirectory=str(self._unzip_dir),
            modelIdentifier=self.model_identifier,
            instanceName=self.name,
        )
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

    def _instantiate_fmi2(self, common: dict, logging_on: bool) -> None:
        self._fmu = FMU2Slave(**common)
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(self._on_fmi2_message)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(callbacks))  # formats the variadic FMI 2.0 messages
        except Exception:  # the proxy is optional; unformatted messages are still readable
            LOGGER.debug("FMPy logger proxy not available")
        self._callbacks = callbacks
        self._fmu.instantiate(callbacks=callbacks, loggingOn=logging_on)
        self._get_real = self._fmu.fmi2GetReal
        self._set_real = self._fmu.fmi2SetReal
        self._do_step_function = self._fmu.fmi2DoStep
        self._no_set_prior = fmi2True

    def _instantiate_fmi3(self, common: dict, logging_on: bool) -> None:
        self._fmu = FMU3Slave(**common)
        self._fmu.instantiate(loggingOn=logging_on, logMessage=self._on_fmi3_message)
        get_float64 = self._fmu.fmi3GetFloat64
        set_float64 = self._fmu.fmi3SetFloat64
        self._get_real = lambda handle, refs, n, values: get_float64(handle, refs, n, values, n)
        self._set_real = lambda handle, refs, n, values: set_float64(handle, refs, n, values, n)
        self._do_step_function = self._fmu.fmi3DoStep
        self._event_needed = fmi3Boolean()
        self._terminate_requested = fmi3Boolean()
        self._early_return = fmi3Boolean()
        self._last_successful_time = fmi3Float64()
        self._step_flags = tuple(
            ctypes.byref(flag)
            for flag in (self._event_needed, self._terminate_requested, self._early_return, self._last_successful_time)
        )

    def _on_fmi2_message(self, environment, instance_name, status, category, message) -> None:
        self._record_message(status, category, message)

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

    @property
    def output_names(self) -> list[str]:
        """Names of the variables with causality ``output``, in model-description order."""
        return [v.name for v in self.model_description.modelVariables if v.causality == "output"]

    @property
    def input_names(self) -> list[str]:
        """Names of the variables with causality ``input``."""
        return [v.name for v in self.model_description.modelVariables if v.causality == "input"]

    @property
    def parameter_names(self) -> list[str]:
        """Names of the variables with causality ``parameter`` or ``structuralParameter``."""
        return [
            v.name for v in self.model_description.modelVariables if v.causality in ("parameter", "structuralParameter")
        ]

    @property
    def time_ns(self) -> int:
        """The instance's current communication point [ns]."""
        return self._time_ns

    def variable(self, name: str):
        """The FMPy model variable called ``name``.

        Raises
        ------
        FMUError
            No such variable; the message lists the closest names.
        """
        try:
            return self.variables[name]
        except KeyError:
            raise FMUError(unknown_variable_message(name, f"FMU instance {self.name!r} ({self.path.name})", self.variables)) from None

    def real_block(self, names: Sequence[str]) -> VariableBlock:
        """Resolve Float64 / Real variables once, for fast batched access.

        Raises
        ------
        FMUError
            A name is unknown or not a Float64 / Real variable.
        """
        references = []
        for name in names:
            variable = self.variable(name)
            if variable.type not in _REAL_TYPES:
                raise FMUError(
                    f"FMU instance {self.name!r}: variable {name!r} is of type {variable.type}, not Float64/Real"
                )
            if getattr(variable, "dimensions", None):
                raise FMUError(f"FMU instance {self.name!r}: array variable {name!r} is not supported (scalars only)")
            references.append(variable.valueReference)
        return VariableBlock(names, references)

    def read(self, block: VariableBlock) -> np.ndarray:
        """Fill ``block.values`` from the FMU and return it (no copy)."""
        if block.size:
            try:
                self._get_real(self._handle, block.c_references, block.size, block.c_values)
            except Exception as error:
                raise self._failure(f"reading {', '.join(block.names)}", error, self._time_ns) from error
        return block.values

    def write(self, block: VariableBlock) -> None:
        """Send ``block.values`` to the FMU."""
        if block.size:
            try:
                self._set_real(self._handle, block.c_references, block.size, block.c_values)
            except Exception as error:
                raise self._failure(f"setting {', '.join(block.names)}", error, self._time_ns) from error

    def get_real(self, block: VariableBlock) -> np.ndarray:
        """The current values of a block, as a new array."""
        return self.read(block).copy()

    def set_real(self, block: VariableBlock, values: Sequence[float] | np.ndarray) -> None:
        """Set the values of a block (same order as ``block.names``)."""
        block.values[:] = values
        self.write(block)

    def get(self, name: str) -> float | int | bool | str:
        """One variable's value by name, of any type (slow path, for setup and tests)."""
        variable = self.variable(name)
        getter = self._typed_accessor("get", variable.type)
        try:
            return getter([variable.valueReference])[0]
        except Exception as error:
            raise self._failure(f"reading {name}", error, self._time_ns) from error

    def set(self, name: str, value: Any) -> None:
        """Set one variable by name, of any type (slow path, for setup and tests)."""
        variable = self.variable(name)
        setter = self._typed_accessor("set", variable.type)
        try:
            setter([variable.valueReference], [self._convert(variable, value)])
        except FMUError:
            raise
        except Exception as error:
            raise self._failure(f"setting {name} = {value!r}", error, self._time_ns) from error

    def _typed_accessor(self, prefix: str, type_name: str):
        if self.fmi_version == "2.0":
            method = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean",
                      "String": "String"}.get(type_name)
        else:
            method = {"Enumeration": "Int64"}.get(type_name, type_name)
        accessor = getattr(self._fmu, f"{prefix}{method}", None) if method else None
        if accessor is None:
            raise FMUError(f"FMU instance {self.name!r}: variables of type {type_name} are not supported")
        return accessor

    def _convert(self, variable, value: Any) -> Any:
        try:
            if variable.type in ("Real", "Float64", "Float32"):
                return float(value)
            if variable.type == "Boolean":
                if isinstance(value, str):
                    if value.lower() not in ("true", "false", "1", "0"):
                        raise ValueError(value)
                    return value.lower() in ("true", "1")
                return bool(value)
            if variable.type == "String":
                return str(value)
            number = float(value)
            if number != int(number):
                raise ValueError(value)
            return int(number)
        except (TypeError, ValueError):
            raise FMUError(
                f"FMU instance {self.name!r}: {value!r} is not a valid {variable.type} value for {variable.name!r}"
            ) from None

    # -------------------------------------------------------------- lifecycle

    def set_parameters(self, values: Mapping[str, Any]) -> None:
        """Set parameters (or any start values) by name before :meth:`setup`.

        Raises
        ------
        FMUError
            Unknown name, a value of the wrong type, called after setup, or
            the FMU rejected the value.
        """
        if self._initialized:
            raise FMUError(f"FMU instance {self.name!r}: parameters must be set before setup()")
        for name, value in values.items():
            self.set(name, value)

    def setup(self, start_ns: int = 0) -> None:
        """Initialize the instance at ``start_ns`` (enter and exit initialization mode)."""
        try:
            if self.fmi_version == "2.0":
                self._fmu.setupExperiment(startTime=to_s(start_ns))
                self._fmu.enterInitializationMode()
                self._fmu.exitInitializationMode()
            else:
                self._fmu.enterInitializationMode(startTime=to_s(start_ns))
                self._fmu.exitInitializationMode()
        except Exception as error:
            raise self._failure("initialization", error, start_ns) from error
        self._time_ns = start_ns
        self._initialized = True

    def do_step(self, t_ns: int, h_ns: int) -> None:
        """Advance from the communication point ``t_ns`` by ``h_ns`` [ns].

        Raises
        ------
        FMUError
            The FMU returned Discard/Error/Fatal (the message carries what the
            FMU logged) or, in FMI 3.0, asked to terminate the simulation.
        """
        try:
            if self.fmi_version == "2.0":
                self._do_step_function(self._handle, t_ns / 1e9, h_ns / 1e9, self._no_set_prior)
            else:
                self._do_step_function(self._handle, t_ns / 1e9, h_ns / 1e9, True, *self._step_flags)
                if self._terminate_requested.value:
                    raise FMUError("the FMU requested to terminate the simulation")
        except Exception as error:
            raise self._failure("doStep", error, t_ns) from error
        self._time_ns = t_ns + h_ns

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
