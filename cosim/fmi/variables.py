"""FMI variable types, typed value buffers and the rules for connecting them.

The raw layer under :class:`~cosim.fmi.fmu.FMUInstance`, named as the FMI C API
names things (as FMPy's ``fmi2`` / ``fmi3`` modules do):

- :class:`FmiType`: one FMI type of one FMI version: the C element type of its
  buffers, the ``fmi2Get<Accessor>`` / ``fmi3Get<Accessor>`` it is read with
  (an FMI 2.0 Enumeration is an ``Integer``, an FMI 3.0 one an ``Int64``), and
  its category (float, integer, boolean, string, binary, enumeration).
  :data:`FMI2_TYPES` and :data:`FMI3_TYPES` list them; FMI 2.0 ``Real`` and
  ``Integer`` are the FMI 3.0 ``Float64`` and ``Int32`` (:attr:`FmiType.canonical`).
  An ``fmi2Boolean`` is a C ``int``, an ``fmi3Boolean`` a C ``bool``.
- :class:`VariableBlock`: value references of variables of ONE type and a
  preallocated ctypes buffer for all their values (an FMI 3.0 array variable
  takes as many values as it has elements), so one FMI call reads or writes
  the whole block. For numbers and Booleans :attr:`VariableBlock.values` is a
  numpy view of that buffer (reading a block costs no copy); Strings and
  Binaries are Python lists, converted at each call.
- :func:`connection_problem`: whether an output of one type may drive an input
  of another. Allowed: the same type (FMI 2.0 Real = FMI 3.0 Float64, Integer =
  Int32, either Boolean), any integer type to a float type ("Integer to
  Real": every integer has a float value), Float32 to Float64 (a widening);
  the shapes must be equal. Anything else is an error naming both types.
- :func:`convert_value`: a Python value (or the text of a start value) as the
  type of a variable, with an error naming the variable and the type.
"""

from __future__ import annotations

import ctypes
import difflib
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cosim.errors import FMUError

#: Most values one get or set of an FMU moves (every element of every array variable in it): 10^7 doubles are 80 MB.
MAX_BLOCK_VALUES = 10_000_000

FLOAT = "float"
INTEGER = "integer"
BOOLEAN = "boolean"
STRING = "string"
BINARY = "binary"
ENUMERATION = "enumeration"


@dataclass(frozen=True)
class FmiType:
    """One variable type of one FMI version.

    Attributes
    ----------
    name : str
        As the model description writes it (``"Real"``, ``"Float64"``, ``"Int8"``, ...).
    canonical : str
        The FMI 3.0 name (FMI 2.0 ``Real`` -> ``Float64``, ``Integer`` -> ``Int32``).
    category : str
        ``"float"``, ``"integer"``, ``"boolean"``, ``"string"``, ``"binary"`` or ``"enumeration"``.
    c_type : type
        The ctypes element type of a buffer of this type.
    accessor : str
        The suffix of the FMI getter and setter (``fmi2GetReal``, ``fmi3GetInt64``, ...).
    """

    name: str
    canonical: str
    category: str
    c_type: Any
    accessor: str

    @property
    def numeric(self) -> bool:
        """Numbers, Booleans and Enumerations: values live in a numpy view of the buffer."""
        return self.category not in (STRING, BINARY)

    def __str__(self) -> str:
        return self.name if self.name == self.canonical else f"{self.name} ({self.canonical})"


FMI2_TYPES: dict[str, FmiType] = {
    "Real": FmiType("Real", "Float64", FLOAT, ctypes.c_double, "Real"),
    "Integer": FmiType("Integer", "Int32", INTEGER, ctypes.c_int, "Integer"),
    "Boolean": FmiType("Boolean", "Boolean", BOOLEAN, ctypes.c_int, "Boolean"),
    "String": FmiType("String", "String", STRING, ctypes.c_char_p, "String"),
    "Enumeration": FmiType("Enumeration", "Enumeration", ENUMERATION, ctypes.c_int, "Integer"),
}
"""The FMI 2.0 types by model-description name."""

_FMI3_NUMBERS = (
    ("Float32", FLOAT, ctypes.c_float), ("Float64", FLOAT, ctypes.c_double),
    ("Int8", INTEGER, ctypes.c_int8), ("UInt8", INTEGER, ctypes.c_uint8),
    ("Int16", INTEGER, ctypes.c_int16), ("UInt16", INTEGER, ctypes.c_uint16),
    ("Int32", INTEGER, ctypes.c_int32), ("UInt32", INTEGER, ctypes.c_uint32),
    ("Int64", INTEGER, ctypes.c_int64), ("UInt64", INTEGER, ctypes.c_uint64),
)
FMI3_TYPES: dict[str, FmiType] = {
    **{name: FmiType(name, name, category, c_type, name) for name, category, c_type in _FMI3_NUMBERS},
    "Boolean": FmiType("Boolean", "Boolean", BOOLEAN, ctypes.c_bool, "Boolean"),
    "String": FmiType("String", "String", STRING, ctypes.c_char_p, "String"),
    "Binary": FmiType("Binary", "Binary", BINARY, ctypes.POINTER(ctypes.c_uint8), "Binary"),
    "Enumeration": FmiType("Enumeration", "Enumeration", ENUMERATION, ctypes.c_int64, "Int64"),
}
"""The FMI 3.0 types by model-description name (Clock is not supported)."""

FLOAT64 = FMI3_TYPES["Float64"]
"""The type of the fast path (FMI 2.0 Real has the same buffers)."""


def fmi_type(type_name: str, fmi_version: str) -> FmiType | None:
    """The :class:`FmiType` of a model-description type name, or None if unsupported (Clock)."""
    return (FMI2_TYPES if fmi_version == "2.0" else FMI3_TYPES).get(type_name)


def is_float64(type_name: str) -> bool:
    """Whether a model-description type name is FMI 3.0 Float64 or FMI 2.0 Real."""
    return type_name in ("Real", "Float64")


def connection_problem(source: FmiType, destination: FmiType) -> str | None:
    """Why an output of type ``source`` cannot drive an input of type ``destination`` (None: it can)."""
    if source.canonical == destination.canonical:
        return None
    if source.category == INTEGER and destination.category == FLOAT:
        return None  # "Integer to Real": every value is representable (Int64 beyond 2**53 rounds)
    if source.canonical == "Float32" and destination.canonical == "Float64":
        return None
    return (f"cannot connect {source} to {destination} (allowed: equal types, an integer type to a float type, "
            "Float32 to Float64)")


class VariableBlock:
    """Variables of ONE type of one instance, resolved once, with one buffer for all their values.

    Created by :meth:`cosim.fmi.fmu.FMUInstance.block` (or by any slave's
    ``real_block``, which builds Float64 blocks); reading or writing a block
    costs one FMI call and no string work.

    Parameters
    ----------
    names : sequence of str
        The variable names, in the order of :attr:`values`.
    value_references : sequence of int
        Their value references (or any integer keys a slave understands).
    type_ : FmiType, optional
        Their type (default: Float64).
    shapes : sequence of tuple of int, optional
        Their shapes (``()`` for a scalar, the default).

    Attributes
    ----------
    names : tuple of str
        Variable names.
    value_references : tuple of int
        Value references in the same order.
    type : FmiType
        The variables' type.
    shapes : tuple of tuple of int
        The shape of each variable.
    size : int
        Number of variables (the FMI ``nValueReferences``).
    count : int
        Number of values (the FMI 3.0 ``nValues``: the elements of every variable).
    values : numpy.ndarray or list
        The values, flat, in order: a numpy view of the ctypes buffer for
        numbers and Booleans; a list of ``str`` or ``bytes`` for Strings and Binaries.
    text : bool
        Strings or Binaries: :meth:`decode` after a get, :meth:`encode` before a set.
    """

    __slots__ = ("names", "value_references", "type", "shapes", "size", "count", "c_references", "c_values",
                 "c_sizes", "values", "text", "get", "set", "_kept")

    def __init__(self, names: Sequence[str], value_references: Sequence[int], type_: FmiType = FLOAT64,
                 shapes: Sequence[tuple[int, ...]] | None = None) -> None:
        self.names = tuple(names)
        self.value_references = tuple(int(vr) for vr in value_references)
        self.type = type_
        self.size = len(self.names)
        self.shapes = tuple(tuple(shape) for shape in shapes) if shapes is not None else ((),) * self.size
        self.count = sum(math.prod(shape) for shape in self.shapes)
        if self.count > MAX_BLOCK_VALUES:
            sizes = ", ".join(f"{n} {'x'.join(map(str, s))}" for n, s in zip(self.names, self.shapes) if s)
            raise FMUError(f"variables of {self.count} values in all ({sizes}), more than {MAX_BLOCK_VALUES}: "
                           "an array dimension beyond any memory (check the modelDescription's Dimension)")
        self.c_references = (ctypes.c_uint32 * self.size)(*self.value_references)
        self.c_values = (type_.c_type * self.count)()
        self.c_sizes = (ctypes.c_size_t * self.count)() if type_.category == BINARY else None
        self._kept: list = []  # buffers a String / Binary write hands to the FMU
        self.text = not type_.numeric  # values converted at each call (the hot path tests this plain attribute)
        if type_.category == STRING:
            self.values: Any = [""] * self.count
        elif type_.category == BINARY:
            self.values = [b""] * self.count
        else:
            self.values = np.ctypeslib.as_array(self.c_values) if self.count else np.zeros(0)
        # The FMI calls (set by the instance that resolved the block).
        self.get: Any = None
        self.set: Any = None

    def decode(self) -> None:
        """After a get: the C strings / binaries of the buffer into :attr:`values`."""
        if self.type.category == STRING:
            self.values[:] = [(value or b"").decode("utf-8", errors="replace") for value in self.c_values]
        elif self.type.category == BINARY:
            self.values[:] = [ctypes.string_at(pointer, size) if pointer else b""
                              for pointer, size in zip(self.c_values, self.c_sizes)]

    def encode(self) -> None:
        """Before a set: :attr:`values` into C strings / binaries (kept alive until the next set)."""
        if self.type.category == STRING:
            for index, value in enumerate(self.values):
                self.c_values[index] = str(value).encode("utf-8")
        elif self.type.category == BINARY:
            self._kept = [(ctypes.c_uint8 * max(len(value), 1)).from_buffer_copy(bytes(value) or b"\0")
                          for value in self.values]
            for index, (buffer, value) in enumerate(zip(self._kept, self.values)):
                self.c_values[index] = ctypes.cast(buffer, ctypes.POINTER(ctypes.c_uint8))
                self.c_sizes[index] = len(value)

    def python_values(self) -> list:
        """One Python value per variable: a number, bool, str or bytes; a numpy array (a copy) for an array variable."""
        out, start = [], 0
        for shape in self.shapes:
            n = math.prod(shape)
            chunk = self.values[start:start + n]
            if shape:
                out.append(np.array(chunk).reshape(shape) if self.type.numeric else list(chunk))
            else:
                value = chunk[0]
                out.append(value.item() if isinstance(value, np.generic) else value)
            start += n
        return out

    def __repr__(self) -> str:
        return f"VariableBlock({list(self.names)!r}, {self.type.name})"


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


def variable_shape(variable) -> tuple[int, ...]:
    """The shape of an FMPy model variable: ``()`` for a scalar (FMPy resolves dimensions from start values)."""
    return tuple(getattr(variable, "shape", None) or ())


def variable_unit(variable) -> str | None:
    """The unit of an FMPy model variable, its own or its declared type's."""
    unit = getattr(variable, "unit", None)
    declared = getattr(variable, "declaredType", None)
    return unit if unit is not None else getattr(declared, "unit", None)


def convert_value(variable, type_: FmiType, value: Any) -> Any:
    """``value`` as the type of ``variable``: a Python scalar, or a flat list for an array variable.

    Accepts numbers, bools, strings (a start value as text: ``"true"``, ``"3"``,
    ``"1 2 3"`` for an array, hex digits for a Binary) and sequences.

    Raises
    ------
    ValueError
        The value does not fit; the message names the variable and its type.
    """
    shape = variable_shape(variable)
    try:
        if shape:
            items = value.split() if isinstance(value, str) else list(np.asarray(value, dtype=object).ravel())
            if len(items) != math.prod(shape):
                raise ValueError(f"expected {math.prod(shape)} elements (shape {shape}), got {len(items)}")
            return [_scalar(type_, item) for item in items]
        return _scalar(type_, value)
    except (TypeError, ValueError, OverflowError) as error:
        detail = f" ({error})" if str(error) and str(error) != str(value) else ""
        raise ValueError(f"{value!r} is not a valid {type_.name} value for {variable.name!r}{detail}") from None


def _integer_range(c_type) -> tuple[int, int]:
    bits = 8 * ctypes.sizeof(c_type)
    if c_type(-1).value < 0:
        return -(2 ** (bits - 1)), 2 ** (bits - 1) - 1
    return 0, 2**bits - 1


def _scalar(type_: FmiType, value: Any) -> Any:
    category = type_.category
    if category == FLOAT:
        if isinstance(value, bool):
            raise TypeError("a bool is not a float")
        return float(value)
    if category == BOOLEAN:
        if isinstance(value, str):
            if value.strip().lower() not in ("true", "false", "1", "0"):
                raise ValueError(value)
            return value.strip().lower() in ("true", "1")
        if isinstance(value, (bool, np.bool_)) or value in (0, 1):
            return bool(value)
        raise ValueError(value)
    if category == STRING:
        if not isinstance(value, str):
            raise TypeError("not a string")
        return value
    if category == BINARY:
        if isinstance(value, (bytes, bytearray)):
            return bytes(value)
        return bytes.fromhex(str(value))
    if isinstance(value, (bool, np.bool_)):
        raise TypeError("a bool is not an integer")
    if isinstance(value, (int, np.integer)):
        number = int(value)
    else:
        text = str(value).strip()
        try:
            number = int(text)
        except ValueError:
            real = float(text)
            if not real.is_integer():
                raise ValueError(value) from None
            number = int(real)
    low, high = _integer_range(type_.c_type)
    if not low <= number <= high:
        raise ValueError(f"outside [{low}, {high}]")
    return number
