"""``cosim fmu info``: what an FMU or an SSP holds, as ``fmpy info`` prints it (with types and shapes).

For an FMU: the model information (FMI version and type, name, description,
platforms, generation tool and date), the DefaultExperiment and a table of the
variables: name, type, causality, variability, start, unit, shape,
description. For an SSP: its components, connectors, connections, parameters
and DefaultExperiment.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import fmpy

from cosim.fmi.fmu import read_fmu_description
from cosim.fmi.ssp import read_ssp
from cosim.fmi.variables import variable_shape, variable_unit

#: The causalities listed by default (every one but local variables, as a plant author needs them).
DEFAULT_CAUSALITIES = ("input", "output", "parameter", "calculatedParameter", "structuralParameter", "independent")
_COLUMNS = ("Name", "Type", "Causality", "Variability", "Start", "Unit", "Shape", "Description")


def _table(rows: list[tuple[str, ...]]) -> list[str]:
    widths = [max(len(row[k]) for row in [_COLUMNS, *rows]) for k in range(len(_COLUMNS) - 1)]
    out = []
    for row in [_COLUMNS, *rows]:
        out.append("  " + "  ".join(cell.ljust(width) for cell, width in zip(row, widths)) + "  " + row[-1])
    return out


def fmu_info(path: str | Path, causalities: Sequence[str] = DEFAULT_CAUSALITIES) -> str:
    """The information of one FMU as text (FMUError naming the file if it is not a usable FMU)."""
    md = read_fmu_description(path)
    types = [name for name, part in (("Co-Simulation", md.coSimulation), ("Model Exchange", md.modelExchange)) if part]
    lines = ["Model Info", "",
             f"  FMI Version        {md.fmiVersion}",
             f"  FMI Type           {', '.join(types)}",
             f"  Model Name         {md.modelName}",
             f"  Model Identifier   {md.coSimulation.modelIdentifier}",
             f"  Description        {md.description or ''}",
             f"  Platforms          {', '.join(fmpy.supported_platforms(str(path)))}",
             f"  Variables          {len(md.modelVariables)}",
             f"  Generation Tool    {md.generationTool or ''}",
             f"  Generation Date    {md.generationDateAndTime or ''}"]
    experiment = md.defaultExperiment
    if experiment is not None:
        lines += ["", "Default Experiment", ""]
        for label, value in (("Start Time", experiment.startTime), ("Stop Time", experiment.stopTime),
                             ("Tolerance", experiment.tolerance), ("Step Size", experiment.stepSize)):
            if value is not None:
                lines.append(f"  {label:<18} {value}")
    rows = []
    for v in md.modelVariables:
        if v.causality not in causalities:
            continue
        shape = "x".join(str(n) for n in variable_shape(v)) or "scalar"
        declared = f" ({v.declaredType.name})" if v.declaredType is not None and v.type == "Enumeration" else ""
        rows.append((v.name, v.type + declared, v.causality, v.variability or "", "" if v.start is None else str(v.start),
                     variable_unit(v) or "", shape, v.description or ""))
    lines += ["", f"Variables ({', '.join(causalities)})", "", *_table(rows)]
    return "\n".join(lines)


def ssp_info(path: str | Path) -> str:
    """The structure of one SSP as text (ConfigError naming the file if it does not read or check)."""
    with read_ssp(path) as ssp:
        lines = ["System Info", "", f"  Name               {ssp.name}", f"  Components         {len(ssp.components)}"]
        if ssp.start_time is not None or ssp.stop_time is not None:
            lines += [f"  Start Time         {ssp.start_time if ssp.start_time is not None else ''}",
                      f"  Stop Time          {ssp.stop_time if ssp.stop_time is not None else ''}"]
        lines += ["", "Connectors", ""]
        lines += [f"  {c.name:<18} {c.kind:<10} {c.type or ''}" for c in ssp.connectors.values()]
        lines += ["", "Components", ""]
        for component in ssp.components.values():
            lines.append(f"  {component.name:<18} {component.source} (FMI {component.fmi_version})")
            for name, value in component.parameters.items():
                lines.append(f"      {name} = {value!r}")
        lines += ["", "Connections", ""]
        lines += [f"  {name} -> {', '.join(targets)}" for name, targets in ssp.inputs.items()]
        lines += [f"  {start} -> {end}" for start, end in ssp.connections]
        lines += [f"  {source} -> {name}" for name, source in ssp.outputs.items()]
        return "\n".join(lines)
