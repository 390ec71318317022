"""What every config file of the project shares: the strict model base, YAML reading,
``--set`` overrides, and named files shipped in a package.

Loading goes file -> dict -> overrides applied to the dict -> validation, so an
override is validated exactly like the file. Errors are
:class:`~cosim.errors.ConfigError` naming the file, the field path and what was
expected; nothing is written before a config is valid.
"""

from __future__ import annotations

import difflib
import re
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, TypeVar

from pydantic import AfterValidator, BaseModel, ConfigDict, Strict, ValidationError

from cosim.config.yaml_reader import MAX_FILE_BYTES, load_yaml
from cosim.errors import ConfigError
from links.errors import format_validation_error


class StrictModel(BaseModel):
    """Frozen; an unknown field is an error (a misspelt key never passes silently); every number is finite.

    (NaN and infinity pass YAML as ``.nan`` / ``.inf``; no field of a scenario,
    HIL or campaign file means anything with them.)
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


Model = TypeVar("Model", bound=BaseModel)

#: Largest magnitude of any real number in a config file (fields may bound theirs tighter): beyond it no
#: field means anything, and squares or products of such values overflow (``keep_within: 1e308``).
MAX_FLOAT = 1e9
#: Largest magnitude of any whole number in a config file (an int64 for CasADi and NumPy, exact as a float).
MAX_INT = 2**53
#: A number a user writes: ``1`` and ``1.5`` are accepted, ``true`` and ``"2"`` are not (pydantic would coerce
#: them), nor any beyond +-:data:`MAX_FLOAT`.
def _magnitude_at_most(bound: float):
    def check(value):
        if abs(value) > bound:
            raise ValueError(f"{value:g} is beyond +-{bound:g}, the largest magnitude a config number may have")
        return value
    return AfterValidator(check)


Float = Annotated[float, Strict(), _magnitude_at_most(MAX_FLOAT)]
#: A whole number a user writes: ``2`` is accepted, ``true``, ``2.0`` and ``"2"`` are not, nor any beyond +-:data:`MAX_INT`.
Int = Annotated[int, Strict(), _magnitude_at_most(MAX_INT)]
#: Shortest time step of any config (plant, thruster, emulator, control period), in seconds: the clock counts
#: nanoseconds, and a shorter step would be billions of FMU steps per control period.
MIN_STEP_S = 1e-6


def _at_least_min_step(value: float) -> float:
    if value < MIN_STEP_S:
        raise ValueError(f"a time step of {value:g} s is shorter than {MIN_STEP_S:g} s, the shortest step accepted")
    return value


def _identifier(value: str) -> str:
    if not value or len(value) > 64 or not value.isprintable() or any(c in value for c in ". /\\=") :
        raise ValueError("a name is 1 to 64 printable characters without '.', '/', '\\', '=' or spaces "
                         "(it is a --set path segment, a column and a file name), got " + repr(value)[:80])
    return value


#: The name of a vehicle, object or camera: a ``--set`` path segment (``vehicles.v1.x0``), a column prefix.
Identifier = Annotated[str, AfterValidator(_identifier)]


#: A time step in seconds: at least :data:`MIN_STEP_S`.
StepSeconds = Annotated[Float, AfterValidator(_at_least_min_step)]


def validate(model: type[Model], data: Any, source: str, overridden: dict[str, str] | None = None) -> Model:
    """``model`` validated from ``data``; errors name ``source``, the field path and the problem.

    An unknown field gets the nearest known ones as a suggestion. ``overridden`` maps the field paths
    that ``--set`` items gave (as :func:`apply_overrides` records them) to those items: an error in
    such a field names the ``--set``, not the file.
    """
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        lines = []
        for err, line in zip(exc.errors(), format_validation_error(exc, source).splitlines()):
            loc = err["loc"] or tuple(err["msg"].removeprefix("Value error, ").split(": ", 1)[0].split("."))
            where = _overriding_item(loc, overridden or {})
            lines.append(f"{where}: {line.removeprefix(source + ': ')}" if where else line)
        hints = [hint for err in exc.errors() if err["type"] == "extra_forbidden" if (hint := _field_hint(model, err["loc"]))]
        raise ConfigError("\n".join([*lines, *hints])) from None


def _overriding_item(loc: tuple, overridden: dict[str, str]) -> str | None:
    """The ``--set`` item that gave the field at ``loc`` (or a section around it), if one did."""
    path = ".".join(str(part) for part in loc)
    for given in sorted(overridden, key=len, reverse=True):
        if path == given or path.startswith(given + "."):
            return overridden[given]
    return None


def _field_hint(model: type[BaseModel], loc: tuple) -> str | None:
    """'did you mean ...' for an unknown field at ``loc`` of ``model`` (None if nothing is close)."""
    fields: dict = model.model_fields
    for part in loc[:-1]:
        field = fields.get(part) if isinstance(part, str) else None
        if field is None:
            continue  # a list index or a named list item: the same model below it
        inner = [a for a in getattr(field.annotation, "__args__", ()) if isinstance(a, type)] + [field.annotation]
        sub = next((t for t in inner if isinstance(t, type) and issubclass(t, BaseModel)), None)
        if sub is None:
            return None
        fields = sub.model_fields
    close = difflib.get_close_matches(str(loc[-1]), list(fields), n=3, cutoff=0.6)
    if not close:
        return None
    where = ".".join(str(p) for p in loc)
    return f"  {where}: did you mean {' or '.join(repr(c) for c in close)}?"


def sized(n: int, meaning: str, lower: float | None = None, strict: bool = False):
    """A list of exactly ``n`` floats (stored as a tuple); the error says what the values mean."""

    def check(values: tuple[float, ...]) -> tuple[float, ...]:
        if len(values) != n:
            raise ValueError(f"expected {n} values {meaning}, got {len(values)}")
        if lower is not None:
            bad = [v for v in values if (v <= lower if strict else v < lower)]
            if bad:
                raise ValueError(f"every value must be {'>' if strict else '>='} {lower:g}, got {list(values)}")
        return tuple(values)

    return Annotated[tuple[Float, ...], AfterValidator(check)]


Vec3 = sized(3, "[X, Y, N]")
PositiveVec3 = sized(3, "[X, Y, N]", 0.0, strict=True)
NonNegVec3 = sized(3, "[X, Y, N]", 0.0)
State6 = sized(6, "[N, E, psi, u, v, r]")
Point2 = sized(2, "[N, E]")


def folder_slug(name: str, fallback: str) -> str:
    """``name`` as one safe folder name for a default output path (``results/<slug>``): never a path.

    Anything but ASCII letters, digits, ``_`` and ``-`` becomes ``-`` (so ``/etc`` is ``etc`` and
    ``../../root/.ssh`` is ``root-ssh``), at most 64 characters; ``fallback`` if nothing is left.
    """
    slug = re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-_")[:64].strip("-_")
    return slug or fallback


# -- files -----------------------------------------------------------------------

SCENARIO_PACKAGE = "cosim.scenarios"
"""Where the shipped scenarios (``cosim run NAME``) live."""
CAMPAIGN_PACKAGE = "cosim.campaigns"
"""Where the shipped campaigns (``cosim campaign NAME``) live."""


def shipped_names(package: str) -> list[str]:
    """Names of the YAML files shipped in ``package`` (e.g. ``cosim.scenarios``)."""
    return sorted(p.name[:-5] for p in resources.files(package).iterdir() if p.name.endswith(".yaml"))


def resolve_named_file(name_or_path: str | Path, package: str, kind: str) -> Path:
    """A file shipped in ``package`` by its bare name, else a path; unknown names list the shipped ones.

    The order, which nothing in the working directory can change: a bare name
    (no ``.yaml``/``.yml`` suffix, no folder part, not starting with ``.``) that
    a shipped file has is that shipped file, even beside a folder or a file of
    the same name (write ``./docking`` for a file called ``docking``); anything
    else is a path to a file. ``kind`` names what is looked for in errors.
    """
    text = str(name_or_path)
    path = Path(text)
    bare = path.suffix not in (".yaml", ".yml") and len(path.parts) == 1 and not text.startswith(".")
    shipped = shipped_names(package)
    if bare and text in shipped:
        return Path(str(resources.files(package) / f"{text}.yaml"))
    if path.is_file():
        return path
    if path.exists():
        raise ConfigError(f"{text}: a folder, not a {kind} file")
    if not bare:
        raise ConfigError(f"{text}: no such {kind} file")
    close = difflib.get_close_matches(text, shipped, n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    raise ConfigError(f"unknown {kind} {text!r}; {hint}shipped {kind}s: {', '.join(shipped)}")


def read_yaml(path: Path) -> dict:
    """A YAML mapping from ``path``; a parse error names the file and line (see :func:`load_yaml` for the limits)."""
    try:
        size = Path(path).stat().st_size
        if size > MAX_FILE_BYTES:
            raise ConfigError(f"{path}: {size} bytes; a config file is at most {MAX_FILE_BYTES} bytes")
        data = load_yaml(Path(path).read_text(encoding="utf-8"), str(path))
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a UTF-8 text file (byte {exc.start}: {exc.reason})") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


# -- overrides -------------------------------------------------------------------


def parse_override(text: str) -> tuple[str, Any]:
    """``dotted.path=YAML_VALUE`` -> (path, value)."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected dotted.path=VALUE")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"--set {text!r}: empty field path")
    return key, load_yaml(raw, f"--set {key}")


def apply_overrides(data: dict, overrides: list[str] | tuple[str, ...], applied: dict[str, str] | None = None) -> dict:
    """Apply ``dotted.path=YAML_VALUE`` items to ``data`` in order, in place; returns ``data``.

    ``applied``, if given, gets each field path set (list items by index, as validation errors name
    them) -> ``--set ITEM``, for :func:`validate`.
    """
    for text in overrides:
        key, value = parse_override(text)
        path = apply_override(data, key, value)
        if applied is not None:  # (a check of the whole model names a field as written: vehicles.v1.x0)
            applied[path] = applied[key] = f"--set {key}"
    return data


def apply_override(data: dict, dotted: str, value: Any) -> str:
    """Set ``dotted`` in a nested dict/list structure, in place; the path set, list items by index.

    A path segment selects a mapping key, a list index, or (for lists of
    mappings with a ``name``) the item of that name: ``vehicles.v1.x0``.
    Intermediate mappings are created as needed.
    """
    parts = dotted.split(".")
    node: Any = data
    resolved: list[str] = []
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            index = _list_index(node, part, where)
            resolved.append(str(index % len(node)))
            if last:
                node[index] = value
                return ".".join(resolved)
            node = node[index]
        elif isinstance(node, dict):
            resolved.append(part)
            if last:
                node[part] = value
                return ".".join(resolved)
            if part not in node or node[part] is None:
                node[part] = {}
            node = node[part]
        else:
            raise ConfigError(f"--set {dotted}: {'.'.join(parts[:depth])} is a value, not a section")


def _list_index(items: list, part: str, where: str) -> int:
    if re.fullmatch(r"-?[0-9]+", part):  # (ASCII digits: str.isdigit() takes '²', which int() refuses)
        index = int(part)
        if not -len(items) <= index < len(items):
            raise ConfigError(f"--set {where}: index {index} out of range (list has {len(items)} items)")
        return index
    for k, item in enumerate(items):
        if isinstance(item, dict) and item.get("name") == part:
            return k
    names = [item.get("name") for item in items if isinstance(item, dict)]
    raise ConfigError(f"--set {where}: no item named {part!r}; have {names}")
