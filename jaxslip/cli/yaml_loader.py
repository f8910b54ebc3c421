"""Reading config files: a YAML loader that reads numbers the way people write them.

PyYAML implements YAML 1.1, whose float pattern requires a dot: ``1e-6`` and ``1E+3`` are
read as *strings* and ``-.5`` too. :class:`ConfigLoader` is a ``yaml.SafeLoader`` whose
float resolver follows YAML 1.2 (``1e-6``, ``1E+3``, ``.5``, ``-2e3``, ``1.`` are floats)
while keeping YAML 1.1's ``.inf``, ``.nan``, ``1_000.5`` and sexagesimal forms. It also
refuses duplicate keys (PyYAML silently keeps the last one), and :func:`load_yaml`
records the line of every key so that config errors can point into the file.

A config is bounded (see :mod:`jaxslip.io.limits`): :func:`load_yaml` reads only a regular
file of at most ``JAXSLIP_MAX_CONFIG_MB``; the loader refuses nesting deeper than
``JAXSLIP_MAX_YAML_DEPTH`` levels (checked while the document is composed, so a deep
document never reaches Python's recursion limit), more than ``JAXSLIP_MAX_YAML_ALIASES``
aliases, more than ``JAXSLIP_MAX_YAML_NODES`` values once the aliases are expanded (a
"billion laughs" bomb is refused before anything is built from it) and recursive aliases.
Each is a located YAML error, like a syntax error.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from jaxslip.cli.errors import ConfigError, Problem, UsageError
from jaxslip.io.limits import FileReadError, limit, read_bounded

__all__ = ["ConfigLoader", "FLOAT_PATTERN", "YAMLLimitError", "load_yaml", "load_yaml_text"]

_FLOAT_TAG = "tag:yaml.org,2002:float"
_MERGE_TAG = "tag:yaml.org,2002:merge"

FLOAT_PATTERN = re.compile(
    r"""^(?:
        [-+]?[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?    # 1.5  1.  1.5e-3
      | [-+]?[0-9][0-9_]*[eE][-+]?[0-9]+                  # 1e-6  1E+3  -2e3
      | [-+]?\.[0-9][0-9_]*(?:[eE][-+]?[0-9]+)?           # .5  -.5  .5e3
      | [-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*       # 190:20:30.15 (YAML 1.1)
      | [-+]?\.(?:inf|Inf|INF)
      | \.(?:nan|NaN|NAN)
    )$""",
    re.VERBOSE,
)
"""Plain scalars that :class:`ConfigLoader` reads as floats."""


class YAMLLimitError(yaml.composer.ComposerError):
    """A config over one of the YAML limits (nesting, aliases, expanded size)."""


class ConfigLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` with YAML 1.2 floats, an error on duplicate keys, and the limits
    of :mod:`jaxslip.io.limits` on nesting depth and aliases (checked as the document is
    composed)."""

    def __init__(self, stream: Any):
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0
        self._max_depth = limit("yaml_depth").value()
        self._max_aliases = limit("yaml_aliases").value()

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node:
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > self._max_aliases:
                raise YAMLLimitError(
                    None,
                    None,
                    f"more than {self._max_aliases} aliases ({limit('yaml_aliases').hint()})",
                    self.peek_event().start_mark,
                )
        self._depth += 1
        try:
            if self._depth > self._max_depth:
                raise YAMLLimitError(
                    None,
                    None,
                    f"nested deeper than {self._max_depth} levels ({limit('yaml_depth').hint()})",
                    self.peek_event().start_mark,
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, yaml.Node] = {}
            for key_node, _ in node.value:
                if key_node.tag == _MERGE_TAG:
                    continue  # merged keys may legitimately be overridden
                key = self.construct_object(key_node, deep=deep)
                try:
                    first = seen.get(key)
                except TypeError:  # unhashable key: SafeConstructor reports it
                    continue
                if first is not None:
                    raise yaml.constructor.ConstructorError(
                        "while constructing a mapping",
                        node.start_mark,
                        f"found duplicate key {key!r} (first given on line "
                        f"{first.start_mark.line + 1})",
                        key_node.start_mark,
                    )
                seen[key] = key_node
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        try:
            return super().construct_yaml_int(node)
        except ValueError:  # more digits than Python converts (sys.get_int_max_str_digits)
            raise yaml.constructor.ConstructorError(
                None,
                None,
                f"an integer of {len(str(node.value))} digits, too long to read",
                node.start_mark,
            ) from None


ConfigLoader.add_constructor("tag:yaml.org,2002:int", ConfigLoader.construct_yaml_int)

# Replace (for this class only) YAML 1.1's float resolver by the corrected one.
ConfigLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != _FLOAT_TAG]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
ConfigLoader.add_implicit_resolver(_FLOAT_TAG, FLOAT_PATTERN, list("-+0123456789."))


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


def check_expanded_size(root: yaml.Node) -> int:
    """The number of values (nodes) of a composed document once its aliases are expanded,
    counted without expanding them; :class:`YAMLLimitError` over ``JAXSLIP_MAX_YAML_NODES``
    or for a recursive alias (one inside the node it refers to)."""
    max_nodes = limit("yaml_nodes").value()
    sizes: dict[int, int] = {}
    open_: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if done:
            open_.discard(key)
            size = 1 + sum(sizes[id(c)] for c in _children(node))
            if size > max_nodes:
                raise YAMLLimitError(
                    None,
                    None,
                    f"more than {max_nodes} values once its aliases are expanded "
                    f"({limit('yaml_nodes').hint()})",
                    node.start_mark,
                )
            sizes[key] = size
            continue
        if key in sizes:
            continue
        open_.add(key)
        stack.append((node, True))
        for child in _children(node):
            if id(child) in open_:
                raise YAMLLimitError(
                    None,
                    None,
                    "a recursive alias (an alias inside the node it refers to)",
                    child.start_mark,
                )
            if id(child) not in sizes:
                stack.append((child, False))
    return sizes[id(root)]


def _record_lines(node: yaml.Node, loc: tuple, lines: dict[tuple, int]) -> None:
    lines.setdefault(loc, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            if isinstance(key_node, yaml.ScalarNode) and key_node.tag != _MERGE_TAG:
                child = (*loc, key_node.value)
                lines[child] = key_node.start_mark.line + 1
                _record_lines(value_node, child, lines)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _record_lines(item, (*loc, i), lines)


def load_yaml_text(text: str, source: str = "<string>") -> tuple[Any, dict[tuple, int]]:
    """Parse one YAML document.

    Returns:
        ``(data, lines)``: the Python data and, for every key path (a tuple of keys and
        list indices), the 1-based line where it is written.

    Raises:
        ConfigError: on a YAML syntax error, located as ``source:line:column``.
    """
    loader = None
    lines: dict[tuple, int] = {}
    try:
        loader = ConfigLoader(text)  # checks every character of the text
        node = loader.get_single_node()
        if node is None:
            return None, lines
        check_expanded_size(node)
        _record_lines(node, (), lines)
        return loader.construct_document(node), lines
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        problem = e.problem or e.context or "invalid YAML"
        context = f" ({e.context})" if e.context and e.problem else ""
        where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark else source
        if isinstance(e, YAMLLimitError):
            kind = "YAML over a limit"
        elif isinstance(e, yaml.constructor.ConstructorError):
            kind = "YAML error"
        else:
            kind = "YAML syntax error"
        raise ConfigError(
            [Problem((), f"{kind}: {problem}{context}", file=where)], source
        ) from None
    except yaml.reader.ReaderError as e:  # a character YAML does not allow (e.g. NUL)
        line = text[: e.position].count("\n") + 1 if isinstance(text, str) else None
        where = f"{source}:{line}" if line is not None else source
        what = f"character #x{e.character:04x}" if isinstance(e.character, int) else "byte"
        raise ConfigError(
            [Problem((), f"YAML error: unacceptable {what}: {e.reason}", file=where)], source
        ) from None
    except yaml.YAMLError as e:
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ConfigError([Problem((), f"YAML error: {first}", file=source)], source) from None
    finally:
        if loader is not None:
            loader.dispose()


def load_yaml(path: str | Path) -> tuple[Any, dict[tuple, int]]:
    """Read and parse a YAML file (see :func:`load_yaml_text`).

    Raises:
        UsageError: if the file is missing, unreadable, not a regular file or over
            ``JAXSLIP_MAX_CONFIG_MB`` (see :mod:`jaxslip.io.limits`).
        ConfigError: on a YAML syntax error or a YAML limit.
    """
    path = Path(path)
    try:
        if path.is_dir():
            raise IsADirectoryError(path)
        text = read_bounded(path, "config_bytes").decode("utf-8")
    except FileNotFoundError:
        raise UsageError(f"config file not found: {path}") from None
    except IsADirectoryError:
        raise UsageError(f"config path is a directory, not a file: {path}") from None
    except PermissionError:
        raise UsageError(f"config file is not readable (permission denied): {path}") from None
    except FileReadError as e:
        raise UsageError(f"config file {e}") from None
    except UnicodeDecodeError as e:
        raise UsageError(f"config file is not UTF-8 text: {path} ({e.reason})") from None
    except OSError as e:
        raise UsageError(f"cannot read config file {path}: {e.strerror or e}") from None
    return load_yaml_text(text, str(path))
