"""The one YAML reader of config files and ``--set`` values: bounded, and strict about what YAML leaves loose.

PyYAML's ``safe_load`` is safe against code, not against size or ambiguity:

* an *alias bomb* (a 1 KB document whose aliases expand to 10^9 values) loads
  in no time as shared lists, then costs hours and gigabytes in whatever walks
  it (validation, ``deepcopy``, the ``repr`` of an error);
* a document nested 1,000 deep raises ``RecursionError``;
* a key given twice silently keeps its last value.

:func:`load_yaml` refuses each with a one-line :class:`~cosim.errors.ConfigError`
before any value is built: at most :data:`MAX_DEPTH` levels of nesting, at most
:data:`MAX_NODES` values once every alias is expanded, no recursive alias, no
duplicate key (naming the key and both lines). Numbers follow YAML 1.2 as well
as 1.1: ``1e-3`` is a float (PyYAML's YAML 1.1 resolver reads it as a string).
"""

from __future__ import annotations

import re

import yaml

from cosim.errors import ConfigError

#: Deepest nesting of mappings and lists accepted (a scenario nests about 6 deep).
MAX_DEPTH = 64
#: Most values (scalars, lists and mappings, every alias expanded) in one document (a scenario has a few hundred).
MAX_NODES = 200_000
#: Largest config file read, in bytes.
MAX_FILE_BYTES = 4 * 1024 * 1024

_YAML12_FLOAT = re.compile(r"""^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$""")


class _ConfigLoader(yaml.SafeLoader):
    """``SafeLoader`` with bounded depth and expansion, duplicate keys refused, and YAML 1.2 exponents."""

    def __init__(self, stream, source: str) -> None:
        super().__init__(stream)
        self.source = source
        self._depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise ConfigError(f"{self.source}: line {mark.line + 1}: nested more than {MAX_DEPTH} levels deep")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def compose_document(self):
        node = super().compose_document()
        _check_expanded_size(node, self.source)
        return node

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            _check_duplicate_keys(node, self.source)
        return super().construct_mapping(node, deep=deep)


_ConfigLoader.yaml_implicit_resolvers = {k: list(v) for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_ConfigLoader.add_implicit_resolver("tag:yaml.org,2002:float", _YAML12_FLOAT, list("-+0123456789"))


def _check_duplicate_keys(node: yaml.MappingNode, source: str) -> None:
    """A key given twice in one mapping: an error naming it and both lines (merge keys ``<<`` excepted)."""
    first_line: dict = {}
    for key_node, _ in node.value:
        if not isinstance(key_node, yaml.ScalarNode) or key_node.tag == "tag:yaml.org,2002:merge":
            continue
        key = (key_node.tag, key_node.value)
        line = key_node.start_mark.line + 1
        if key in first_line:
            raise ConfigError(f"{source}: line {line}: duplicate key {key_node.value!r} (first given on line "
                              f"{first_line[key]}); a later value would silently replace the first")
        first_line[key] = line


def _check_expanded_size(root, source: str) -> None:
    """Refuse a document whose aliases expand past :data:`MAX_NODES` values, or refer to themselves."""
    sizes: dict[int, int] = {}
    in_progress: set[int] = set()

    def size(node) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in in_progress:
            raise ConfigError(f"{source}: line {node.start_mark.line + 1}: an alias refers to the value that contains it")
        in_progress.add(key)
        total = 1
        if isinstance(node, yaml.SequenceNode):
            children = node.value
        elif isinstance(node, yaml.MappingNode):
            children = [part for pair in node.value for part in pair]
        else:
            children = []
        for child in children:
            total += size(child)
            if total > MAX_NODES:
                raise ConfigError(f"{source}: more than {MAX_NODES} values once its aliases are expanded "
                                  "(an alias bomb?); a config is far smaller")
        in_progress.discard(key)
        sizes[key] = total
        return total

    if root is not None:
        size(root)


def load_yaml(text: str, source: str):
    """The value of the YAML document ``text``; every problem is a one-line error naming ``source`` (and the line)."""
    loader = _ConfigLoader(text, source)
    try:
        return loader.get_single_data()
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: invalid YAML: {' '.join(str(exc).split())}") from None
    except RecursionError:  # (bounded by MAX_DEPTH; kept as a last guard)
        raise ConfigError(f"{source}: nested too deeply") from None
    finally:
        loader.dispose()
