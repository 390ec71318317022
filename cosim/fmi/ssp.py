"""SSP (System Structure and Parameterization, SSP 1.0) systems of FMUs, in and out.

:func:`read_ssp` reads an ``.ssp`` archive into an :class:`SspSystem`, checked
against its FMUs before anything runs; :meth:`SspSystem.add_to` puts its
components and connections into a :class:`~cosim.fmi.master.System` (our
master; OMSimulator and libcosim/OSP read the same files). :func:`write_ssp`
writes one (:func:`cosim.plant.fmu_plant.export_vehicle_ssp` writes the shipped
vehicle with it).

What ``fmpy.ssp`` does here, and what it does not
-------------------------------------------------
``fmpy.ssp.ssd.read_ssd(path, validate=True)`` validates the SSD (and every
``.ssv`` it references) against the SSP 1.0 schemas and gives the elements,
their connectors (name and kind), the connections and the parameter bindings
(``.ssv`` sources and inline sets). It does not keep a connector's type
(``ssc:Real`` ...), parses no parameter value (all stay strings), ignores the
``prefix`` of a binding and the SSD's DefaultExperiment, and its own
``simulate_ssp`` does not apply the SSD's bindings at all (only a
``parameter_set`` argument), runs FMI 1.0/2.0 components only and, in
``get_connections``, silently reuses the previous connection for a component
input that nothing drives. So this module reads the SSD's XML itself for
connector types, the DefaultExperiment and typed parameter values (an error
names the file, the parameter and the type), resolves connections itself
(an unknown element or connector is an error) and takes FMI 2.0 and 3.0
components. Nested systems, signal dictionaries and parameter mappings
(``.ssm``) are refused with an error naming them.

Names: a component's variable is ``"<component>.<variable>"``; a system
connector is its bare name. Parameter bindings on the system name variables
``"<component>.<variable>"``; on a component, bare variable names; a binding's
``prefix`` is prepended to every name of its source (SSP 1.0).
"""

from __future__ import annotations

import re
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any
from urllib.parse import unquote
from xml.sax.saxutils import quoteattr

from fmpy.ssp.ssd import read_ssd
from lxml import etree

from cosim.errors import ConfigError, FMUError
from cosim.fmi.fmu import archive_members, extract_archive, read_fmu_description
from cosim.fmi.variables import (
    BINARY,
    BOOLEAN,
    ENUMERATION,
    FLOAT,
    INTEGER,
    STRING,
    connection_problem,
    fmi_type,
    near_matches,
    unknown_variable_message,
)
from cosim.scratch import ScratchFolder

NS = {
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
SSD_NAME = "SystemStructure.ssd"
SSP_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")
#: The FMI type categories an SSP connector type stands for.
SSP_CATEGORIES = {"Real": (FLOAT,), "Integer": (INTEGER,), "Boolean": (BOOLEAN,), "String": (STRING,),
                  "Enumeration": (ENUMERATION,), "Binary": (BINARY,)}
FMU_MIME_TYPE = "application/x-fmu-sharedlibrary"


@dataclass(frozen=True)
class SspConnector:
    """A connector: its name, kind (input, output, parameter, ...) and SSP type (None if undeclared)."""

    name: str
    kind: str
    type: str | None = None


@dataclass
class SspComponent:
    """An FMU of the system: its name, where it is, its connectors and the start values its bindings give."""

    name: str
    source: str
    fmu_path: Path
    description: Any
    connectors: dict[str, SspConnector]
    parameters: dict[str, Any] = field(default_factory=dict)

    @property
    def fmi_version(self) -> str:
        return "2.0" if self.description.fmiVersion == "2.0" else "3.0"

    def variable(self, name: str, where: str):
        """The FMPy model variable ``name`` (ConfigError naming ``where``, the FMU and near matches if unknown)."""
        for variable in self.description.modelVariables:
            if variable.name == name:
                return variable
        names = [v.name for v in self.description.modelVariables]
        raise ConfigError(f"{where}: " + unknown_variable_message(name, f"component {self.name!r} ({self.source})", names))


class SspSystem:
    """A flat SSP system, checked against its FMUs; the archive stays extracted until :meth:`close`.

    Attributes
    ----------
    path : pathlib.Path
        The ``.ssp`` file.
    name : str
        The system's name.
    connectors : dict
        The system's own connectors by name.
    components : dict
        :class:`SspComponent` by name, in file order.
    connections : list of tuple
        ``(start, end)`` qualified names between components (``"A.x"``, ``"B.y"``).
    inputs : dict
        System input connector -> the qualified component inputs it drives.
    outputs : dict
        System output connector -> the qualified component output it shows.
    start_time, stop_time : float or None
        The SSD's DefaultExperiment.
    """

    def __init__(self, path: Path, extracted: ScratchFolder) -> None:
        self.path = path
        self.unzip_dir = extracted.path
        self._cleanup = extracted.close
        self.name = ""
        self.connectors: dict[str, SspConnector] = {}
        self.components: dict[str, SspComponent] = {}
        self.connections: list[tuple[str, str]] = []
        self.inputs: dict[str, list[str]] = {}
        self.outputs: dict[str, str] = {}
        self.start_time: float | None = None
        self.stop_time: float | None = None

    def resolve(self, name: str, causality: str = "output") -> list[str]:
        """The component variables a name stands for: a system connector's, or ``"<component>.<variable>"`` itself.

        Raises
        ------
        ConfigError
            Unknown component or variable (near matches listed).
        """
        if causality == "input" and name in self.inputs:
            return list(self.inputs[name])
        if causality == "output" and name in self.outputs:
            return [self.outputs[name]]
        component, dot, variable = name.partition(".")
        if not dot or component not in self.components:
            known = list(self.connectors) + [f"{c}.<variable>" for c in self.components]
            matches = near_matches(name, list(self.connectors) + list(self.components))
            hint = f"; did you mean {', '.join(repr(m) for m in matches)}?" if matches else ""
            raise ConfigError(f"{self.path.name}: no system connector or component variable {name!r}{hint} "
                              f"(names are {', '.join(known)})")
        self.components[component].variable(variable, f"{self.path.name}")
        return [name]

    def add_to(self, system, step_ns: int, prefix: str = "", parameters: Mapping[str, Any] | None = None) -> None:
        """Add every component (instance ``prefix + name``, step ``step_ns``) and connection to ``system``.

        ``parameters`` (``"<component>.<variable>"``, or a system input
        connector for every input it drives -> value) override the SSD's
        bindings. Connections are type-checked by the master.
        """
        extra: dict[str, dict[str, Any]] = {}
        for qualified, value in (parameters or {}).items():
            for target in self.resolve(qualified, "input"):
                component, _, variable = target.partition(".")
                extra.setdefault(component, {})[variable] = value
        for component in self.components.values():
            values = {**component.parameters, **extra.get(component.name, {})}
            system.add_fmu(prefix + component.name, component.fmu_path, step_ns, parameters=values)
        for start, end in self.connections:
            system.connect(prefix + start, prefix + end)

    def close(self) -> None:
        """Delete the extracted archive (idempotent)."""
        self._cleanup()

    def __enter__(self) -> SspSystem:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ------------------------------------------------------------------ reading


def _open_archive(path: Path) -> ScratchFolder:
    if SSD_NAME not in archive_members(path, "SSP", ConfigError):
        raise ConfigError(f"{path}: not an SSP (no {SSD_NAME} in the archive)")
    return extract_archive(path, "SSP", ConfigError)


def _connector_types(element) -> dict[str, SspConnector]:
    out = {}
    for connector in element.findall("ssd:Connectors/ssd:Connector", NS):
        type_name = None
        for child in connector:
            if not isinstance(child.tag, str):  # a comment
                continue
            tag = etree.QName(child).localname
            if tag in SSP_TYPES:
                type_name = tag
        out[connector.get("name")] = SspConnector(connector.get("name"), connector.get("kind"), type_name)
    return out


def _parse_parameter(entry, where: str) -> tuple[str, str, Any]:
    """One ``ssv:Parameter``: (name, SSP type, value converted from its text)."""
    name = entry.get("name")
    for child in entry:
        if not isinstance(child.tag, str):  # a comment
            continue
        kind = etree.QName(child).localname
        if kind not in SSP_TYPES:
            continue
        text = child.get("value")
        try:
            if kind == "Real":
                return name, kind, float(text)
            if kind == "Integer":
                return name, kind, int(text)
            if kind == "Boolean":
                if text.strip() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                return name, kind, text.strip() in ("true", "1")
            if kind == "Binary":
                return name, kind, bytes.fromhex(text)
            return name, kind, text  # String, or an Enumeration item's name
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: parameter {name!r}: {text!r} is not a valid {kind}") from None
    raise ConfigError(f"{where}: parameter {name!r} has no value of a known type ({', '.join(SSP_TYPES)})")


def member_path(unzip_dir: Path, source: str | None, what: str) -> Path:
    """The file a ``source`` of the archive names, which must lie inside the archive.

    A source is a relative reference into the ``.ssp``: an absolute path, a URI
    with a scheme (``file:``, ``http:``) or a path through ``..`` is refused
    (also one that would come back inside: the archive's member names have no ``..``).

    Raises
    ------
    ConfigError
        ``what`` (e.g. ``"component 'v1': its source"``) and the source, in one line.
    """
    if not source:
        raise ConfigError(f"{what} is missing or empty")
    text = unquote(source)
    outside = (PurePosixPath(text).is_absolute() or "\\" in text or re.match(r"^[A-Za-z][A-Za-z0-9+.-]*:", text)
               or "\0" in text or ".." in PurePosixPath(text).parts)
    root = Path(unzip_dir).resolve()
    if not outside:
        target = (root / text).resolve()
        outside = target != root and root not in target.parents
    if outside:
        raise ConfigError(f"{what} {source!r} lies outside the archive (an absolute path, a URI or a path "
                          "through '..'); a source must be a relative path inside the .ssp, without '..'")
    return root / text


def _binding_values(binding, unzip_dir: Path, where: str) -> list[tuple[str, str, Any]]:
    """Every (name, type, value) of one ParameterBinding: from its ``.ssv`` source or inline, prefix applied."""
    if binding.find("ssd:ParameterMapping", NS) is not None:
        raise ConfigError(f"{where}: parameter mappings (.ssm) are not supported")
    source = binding.get("source")
    prefix = binding.get("prefix") or ""
    if source is not None:
        file = member_path(unzip_dir, source, f"{where}: parameter source")
        if not file.is_file():
            raise ConfigError(f"{where}: parameter source {source!r} is not in the archive")
        try:
            root = etree.parse(str(file)).getroot()
        except etree.XMLSyntaxError as error:
            raise ConfigError(f"{where}: {source}: not valid XML: {error}") from None
        entries, label = root.findall("ssv:Parameters/ssv:Parameter", NS), f"{where}: {source}"
    else:
        entries = binding.findall("ssd:ParameterValues/ssv:ParameterSet/ssv:Parameters/ssv:Parameter", NS)
        label = f"{where} (inline parameter values)"
    return [(prefix + name, kind, value) for name, kind, value in (_parse_parameter(e, label) for e in entries)]


def read_ssp(path: str | Path) -> SspSystem:
    """Read, validate and check an ``.ssp`` archive against its FMUs (nothing is instantiated).

    Raises
    ------
    ConfigError
        The file is not an SSP, does not validate against the SSP 1.0 schema,
        has a parameter value that does not parse, a connection naming an
        unknown element or connector, a connector whose FMU variable is missing
        or of another type or causality, or a parameter naming no variable.
    FMUError
        A component's FMU is not a usable co-simulation FMU.
    """
    path = Path(path)
    ssp = SspSystem(path, _open_archive(path))
    try:
        _read_into(ssp)
    except BaseException:
        ssp.close()
        raise
    return ssp


def _bindings(element, unzip_dir: Path, where: str) -> list:
    return [v for b in element.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS)
            for v in _binding_values(b, unzip_dir, where)]


def _read_into(ssp: SspSystem) -> None:
    where = ssp.path.name
    try:
        root = etree.parse(str(ssp.unzip_dir / SSD_NAME)).getroot()
    except etree.XMLSyntaxError as error:
        raise ConfigError(f"{where}: {SSD_NAME} is not valid XML: {error}") from None
    system = root.find("ssd:System", NS)
    if system is None:
        raise ConfigError(f"{where}: {SSD_NAME} has no ssd:System")
    holder = system.find("ssd:Elements", NS)
    elements = [e for e in (holder if holder is not None else []) if isinstance(e.tag, str)]  # no comments
    # Parameter values first: an unparsable value gets its own message, not a schema dump.
    values = [(None, v) for v in _bindings(system, ssp.unzip_dir, where)]
    for element in elements:
        label = f"{where}: component {element.get('name')!r}"
        values += [(element.get("name"), v) for v in _bindings(element, ssp.unzip_dir, label)]
    try:
        ssd = read_ssd(str(ssp.path), validate=True)
    except Exception as error:  # fmpy raises bare exceptions with the schema's messages
        raise ConfigError(f"{where}: {error}") from None
    ssp.name = ssd.system.name
    experiment = root.find("ssd:DefaultExperiment", NS)
    if experiment is not None:
        ssp.start_time = float(experiment.get("startTime")) if experiment.get("startTime") else None
        ssp.stop_time = float(experiment.get("stopTime")) if experiment.get("stopTime") else None
    ssp.connectors = _connector_types(system)
    for element in elements:
        tag = etree.QName(element).localname
        if tag != "Component":
            raise ConfigError(f"{where}: {tag} {element.get('name')!r}: nested systems and signal dictionaries "
                              "are not supported (flatten the system)")
        component = _component(ssp, element, where)
        ssp.components[component.name] = component
    _apply_parameters(ssp, values, where)
    _resolve_connections(ssp, [c for c in system.findall("ssd:Connections/ssd:Connection", NS)], where)


def _component(ssp: SspSystem, element, where: str) -> SspComponent:
    name, source = element.get("name"), element.get("source")
    kind = element.get("type") or FMU_MIME_TYPE
    if kind != FMU_MIME_TYPE:
        raise ConfigError(f"{where}: component {name!r} is of type {kind!r}; only FMUs ({FMU_MIME_TYPE}) are supported")
    fmu_path = member_path(ssp.unzip_dir, source, f"{where}: component {name!r}: its source")
    if not fmu_path.is_file():
        raise ConfigError(f"{where}: component {name!r}: its source {source!r} is not in the archive")
    try:
        description = read_fmu_description(fmu_path)
    except FMUError as error:
        raise FMUError(f"{where}: component {name!r}: {error}") from None
    component = SspComponent(name, source, fmu_path, description, _connector_types(element))
    for connector in component.connectors.values():
        _check_connector(component, connector, f"{where}: component {name!r} connector {connector.name!r}")
    return component


def _check_connector(component: SspComponent, connector: SspConnector, where: str) -> None:
    variable = component.variable(connector.name, where)
    type_ = fmi_type(variable.type, component.fmi_version)
    if connector.type is not None and (type_ is None or type_.category not in SSP_CATEGORIES[connector.type]):
        raise ConfigError(f"{where}: declared {connector.type}, but the FMU's variable is of type {variable.type}")
    expected = {"input": ("input", "parameter"), "output": ("output",),
                "parameter": ("parameter",), "calculatedParameter": ("calculatedParameter", "output")}
    allowed = expected.get(connector.kind)
    if allowed is not None and variable.causality not in allowed:
        raise ConfigError(f"{where}: a connector of kind {connector.kind!r} needs a variable of causality "
                          f"{' or '.join(allowed)}, but the FMU's is {variable.causality!r}")


def _apply_parameters(ssp: SspSystem, values: list, where: str) -> None:
    for owner, (name, kind, value) in values:
        if owner is None:
            component_name, dot, variable_name = name.partition(".")
            if not dot or component_name not in ssp.components:
                raise ConfigError(f"{where}: parameter {name!r} names no component variable "
                                  f"(system bindings name '<component>.<variable>'; components: "
                                  f"{', '.join(ssp.components)})")
        else:
            component_name, variable_name = owner, name
        component = ssp.components[component_name]
        variable = component.variable(variable_name, f"{where}: parameter {name!r}")
        type_ = fmi_type(variable.type, component.fmi_version)
        if type_ is None or type_.category not in SSP_CATEGORIES[kind] + ((FLOAT,) if kind == "Integer" else ()):
            raise ConfigError(f"{where}: parameter {name!r} is a {kind}, but {component_name}.{variable_name} "
                              f"is of type {variable.type}")
        if type_.category == ENUMERATION and isinstance(value, str):
            value = _enumeration_value(variable, value, f"{where}: parameter {name!r}")
        component.parameters[variable_name] = value


def _enumeration_value(variable, item: str, where: str) -> int:
    declared = getattr(variable, "declaredType", None)
    items = {i.name: int(i.value) for i in getattr(declared, "items", [])}
    if item in items:
        return items[item]
    try:
        return int(item)
    except ValueError:
        raise ConfigError(f"{where}: {item!r} is not an item of {getattr(declared, 'name', 'the enumeration')} "
                          f"({', '.join(items)})") from None


def _endpoint(ssp: SspSystem, element: str | None, connector: str, where: str) -> str | None:
    """``"<component>.<connector>"`` (None for a system connector), checking both exist."""
    if element is None:
        if connector not in ssp.connectors:
            raise ConfigError(f"{where}: the system has no connector {connector!r} "
                              f"(connectors: {', '.join(ssp.connectors) or 'none'})")
        return None
    if element not in ssp.components:
        raise ConfigError(f"{where}: no element {element!r} (components: {', '.join(ssp.components)})")
    component = ssp.components[element]
    if connector not in component.connectors:
        matches = near_matches(connector, component.connectors)
        hint = f"; did you mean {', '.join(repr(m) for m in matches)}?" if matches else ""
        raise ConfigError(f"{where}: component {element!r} has no connector {connector!r}{hint} "
                          f"(connectors: {', '.join(component.connectors) or 'none'})")
    return f"{element}.{connector}"


def _resolve_connections(ssp: SspSystem, connections: Sequence, where: str) -> None:
    for connection in connections:
        start_element, start = connection.get("startElement"), connection.get("startConnector")
        end_element, end = connection.get("endElement"), connection.get("endConnector")
        label = f"{where}: connection {start_element or ssp.name}.{start} -> {end_element or ssp.name}.{end}"
        if connection.find("ssc:LinearTransformation", NS) is not None or connection.find("ssd:LinearTransformation", NS) is not None:
            raise ConfigError(f"{label}: connection transformations are not supported")
        source, target = _endpoint(ssp, start_element, start, label), _endpoint(ssp, end_element, end, label)
        if source is None and target is None:
            raise ConfigError(f"{label}: a connection between two system connectors is not supported")
        if source is None:
            ssp.inputs.setdefault(start, []).append(target)
        elif target is None:
            ssp.outputs[end] = source
        else:
            _check_types(ssp, source, target, label)
            ssp.connections.append((source, target))


def _check_types(ssp: SspSystem, source: str, target: str, label: str) -> None:
    """A connection's FMU variable types must be compatible (the master's rule), before anything is instantiated."""
    types = []
    for qualified in (source, target):
        component, _, variable_name = qualified.partition(".")
        variable = ssp.components[component].variable(variable_name, label)
        types.append(fmi_type(variable.type, ssp.components[component].fmi_version))
    problem = connection_problem(*types) if None not in types else "a variable type is not supported"
    if problem is not None:
        raise ConfigError(f"{label}: {problem}")


# ------------------------------------------------------------------ writing


@dataclass(frozen=True)
class ComponentSpec:
    """A component to write: name, FMU file, connectors ``(name, kind, SSP type, unit)``."""

    name: str
    fmu: Path
    connectors: tuple[tuple[str, str, str, str | None], ...]


def _connector_xml(name: str, kind: str, type_name: str, unit: str | None, indent: str) -> str:
    unit_attribute = f" unit={quoteattr(unit)}" if unit and type_name == "Real" else ""
    return (f"{indent}<ssd:Connector name={quoteattr(name)} kind={quoteattr(kind)}>"
            f"<ssc:{type_name}{unit_attribute}/></ssd:Connector>")


def _parameter_xml(name: str, value: Any) -> str:
    if isinstance(value, bool):
        kind, text = "Boolean", "true" if value else "false"
    elif isinstance(value, int):
        kind, text = "Integer", str(value)
    elif isinstance(value, float):
        kind, text = "Real", repr(value)
    elif isinstance(value, bytes):
        kind, text = "Binary", value.hex()
    else:
        kind, text = "String", str(value)
    return f"    <ssv:Parameter name={quoteattr(name)}><ssv:{kind} value={quoteattr(text)}/></ssv:Parameter>"


def write_ssp(out: Path, name: str, components: Sequence[ComponentSpec],
              system_connectors: Sequence[tuple[str, str, str, str | None]], connections: Sequence[tuple[str, str]],
              parameters: Mapping[str, Any], stop_time: float | None = None) -> Path:
    """Write an ``.ssp``: the FMUs under ``resources/``, the parameters in ``resources/<name>.ssv``.

    ``connections`` are ``(start, end)`` with ``"<component>.<connector>"`` or
    a bare system connector name; ``parameters`` are named ``"<component>.<variable>"``
    (a system-level binding). Written atomically (temp file + rename).
    """
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssd:SystemStructureDescription xmlns:ssc="{NS["ssc"]}" xmlns:ssd="{NS["ssd"]}" '
             f'xmlns:ssv="{NS["ssv"]}" version="1.0" name={quoteattr(name)}>',
             f"  <ssd:System name={quoteattr(name)}>", "    <ssd:Connectors>"]
    lines += [_connector_xml(*connector, "      ") for connector in system_connectors]
    lines += ["    </ssd:Connectors>", "    <ssd:ParameterBindings>",
              f'      <ssd:ParameterBinding source="resources/{name}.ssv"/>', "    </ssd:ParameterBindings>",
              "    <ssd:Elements>"]
    for component in components:
        lines.append(f"      <ssd:Component name={quoteattr(component.name)} type=\"{FMU_MIME_TYPE}\" "
                     f"source=\"resources/{component.fmu.name}\">")
        lines += ["        <ssd:Connectors>", *(_connector_xml(*c, "          ") for c in component.connectors),
                  "        </ssd:Connectors>", "      </ssd:Component>"]
    lines += ["    </ssd:Elements>", "    <ssd:Connections>"]
    for start, end in connections:
        attributes = []
        for role, endpoint in (("start", start), ("end", end)):
            element, dot, connector = endpoint.rpartition(".")
            if dot:
                attributes.append(f"{role}Element={quoteattr(element)}")
            attributes.append(f"{role}Connector={quoteattr(connector)}")
        lines.append(f"      <ssd:Connection {' '.join(attributes)}/>")
    lines += ["    </ssd:Connections>", "  </ssd:System>"]
    if stop_time is not None:
        lines.append(f'  <ssd:DefaultExperiment startTime="0" stopTime="{stop_time!r}"/>')
    lines += ["</ssd:SystemStructureDescription>", ""]
    ssv = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<ssv:ParameterSet xmlns:ssv="{NS["ssv"]}" version="1.0" name={quoteattr(name)}>', "  <ssv:Parameters>",
           *(_parameter_xml(n, v) for n, v in parameters.items()), "  </ssv:Parameters>", "</ssv:ParameterSet>", ""]
    files: dict[str, Path] = {}
    for component in components:  # components of one FMU share its file
        if files.setdefault(component.fmu.name, component.fmu).resolve() != component.fmu.resolve():
            raise ConfigError(f"{out}: two different FMU files are called {component.fmu.name!r}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(out.name + ".partial")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(SSD_NAME, "\n".join(lines))
        archive.writestr(f"resources/{name}.ssv", "\n".join(ssv))
        for file_name, path in files.items():
            archive.write(path, f"resources/{file_name}")
    partial.replace(out)
    return out
