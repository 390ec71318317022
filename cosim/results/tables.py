"""Result tables: Parquet files whose schema carries each column's unit and the run id.

The units come from the controllers' one vehicle model (states and inputs) and
from the column names' suffixes; :mod:`cosim.results.files` does the atomic
writing and knows nothing of docking.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from controllers.model import INPUT_NAMES, INPUT_UNITS, STATE_NAMES, STATE_UNITS
from cosim.results.files import write_atomic


def write_parquet_atomic(path: Path, table: pa.Table, run_id: str | None = None) -> None:
    """``table`` as Parquet, with units (and ``run_id``, if given) in its schema metadata."""
    annotated = with_metadata(table, run_id)
    write_atomic(path, lambda tmp: pq.write_table(annotated, tmp))


def columns_to_table(columns: dict[str, list | np.ndarray]) -> pa.Table:
    """A table from named columns of equal length (in insertion order)."""
    return pa.table({k: np.asarray(v) for k, v in columns.items()})


# -- units -----------------------------------------------------------------------

COUNT = "count"
"""The one unit name of every count in the records."""
COUNTS = ("stale_rounds", "fallbacks", "steps", "solves", "case", "dual_updates", "records", "attempts")
"""Counted columns whose name does not say so (besides ``*_count``, ``messages_*``, ``frames_*``)."""
_SIGNAL_UNITS = dict(zip(STATE_NAMES + INPUT_NAMES, STATE_UNITS + INPUT_UNITS))
_SUFFIX_UNITS = (
    ("_bits_per_s", "bit/s"), ("_bps", "bit/s"), ("_mps", "m/s"), ("_deg", "deg"), ("_rad", "rad"),
    ("_bytes", "byte"), ("_ns", "ns"), ("_ms", "ms"), ("_s", "s"), ("_m", "m"), ("_hz", "Hz"),
)


def column_unit(name: str) -> str:
    """The unit of a result column from its name: a vehicle signal (``v1.psi``: rad), or a unit suffix.

    ``<vehicle>.cmd<k>`` are normalized thruster commands (1); counts
    (:data:`COUNT`: ``stale_rounds``, ``dual_updates``, ``fragment_count``,
    ``messages_*``, ...) are ``count`` and flags (``deadline_miss``) ``bool``;
    prices (duals), identifiers, indices and unlabelled names are dimensionless (``1``).
    """
    signal = name.rsplit(".", 1)[-1]
    if signal in _SIGNAL_UNITS:
        return _SIGNAL_UNITS[signal]
    if re.fullmatch(r"cmd\d+", signal):
        return "1"
    if signal in COUNTS or signal.endswith("_count") or signal.startswith(("messages_", "frames_")):
        return COUNT
    if signal in ("deadline_miss", "docked"):
        return "bool"
    return next((unit for suffix, unit in _SUFFIX_UNITS if signal.endswith(suffix)), "1")


def with_metadata(table: pa.Table, run_id: str | None = None) -> pa.Table:
    """``table`` with each field's ``unit`` and the schema's ``units`` (and ``run_id``) metadata."""
    units = {f.name: column_unit(f.name) for f in table.schema}
    fields = [f.with_metadata({**(f.metadata or {}), b"unit": units[f.name].encode()}) for f in table.schema]
    metadata = dict(table.schema.metadata or {})
    metadata[b"units"] = json.dumps(units, sort_keys=True).encode()
    if run_id is not None:
        metadata[b"run_id"] = run_id.encode()
    return pa.Table.from_arrays(table.columns, schema=pa.schema(fields, metadata=metadata))
