"""Reading spec files: plain YAML only (safe loader, no python tags), duplicate keys refused,
and the line of every key path kept for the error messages."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from fishexp.errors import InputError


class UniqueKeyLoader(yaml.SafeLoader):
    """Safe loader that refuses duplicate keys (a silent last-one-wins hides typos)."""


def _construct_mapping(loader: UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> Any:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (first on line {seen[key] + 1})", key_node.start_mark
            )
        seen[key] = key_node.start_mark.line
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _line_map(node: yaml.Node | None, prefix: tuple[str, ...] = (),
              seen: set[int] | None = None) -> dict[tuple[str, ...], int]:
    """Map every key path of a YAML node tree to its 1-based line. A node reached again through
    an alias is not walked again (its keys have their lines under the anchor's path): nested
    aliases of aliases would make the walk exponential (a "billion laughs" file hung)."""
    seen = set() if seen is None else seen
    lines: dict[tuple[str, ...], int] = {}
    if id(node) in seen:
        return lines
    seen.add(id(node))
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            path = (*prefix, str(key_node.value))
            lines[path] = key_node.start_mark.line + 1
            lines.update(_line_map(value_node, path, seen))
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            path = (*prefix, str(i))
            lines[path] = item.start_mark.line + 1
            lines.update(_line_map(item, path, seen))
    return lines


#: At most this many values once the aliases are expanded (a spec has a few hundred).
MAX_EXPANDED_NODES = 1_000_000


def _cycle_line(root: yaml.Node | None) -> tuple[int | None, int | None]:
    """The line of a node that contains itself through an alias, and of the first node whose
    expansion exceeds :data:`MAX_EXPANDED_NODES` (None, None: neither). Iterative: a deep but
    finite nesting must not overflow here either."""
    if root is None:
        return None, None
    on_path: set[int] = set()
    size: dict[int, int] = {}  # expanded values under each node walked (a shared node: once)
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, leaving = stack.pop()
        if leaving:
            on_path.discard(id(node))
            size[id(node)] = 1 + sum(size[id(c)] for c in _children(node))
            if size[id(node)] > MAX_EXPANDED_NODES:
                return None, int(node.start_mark.line) + 1
            continue
        if id(node) in on_path:
            return int(node.start_mark.line) + 1, None
        if id(node) in size:
            continue
        on_path.add(id(node))
        stack.append((node, True))
        stack.extend((child, False) for child in _children(node))
    return None, None


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [c for pair in node.value for c in pair]
    return []


def yaml_problem(exc: yaml.YAMLError) -> tuple[str, str]:
    """A YAML error as ``("LINE:", "problem")`` for one line of output (``""`` for the line
    when the error has no position); PyYAML's own text spans several lines of context."""
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        line = f"{mark.line + 1}:" if mark is not None else ""
        problem = ": ".join(p for p in (exc.context, exc.problem) if p) or "malformed YAML"
        if "could not determine a constructor" in problem:
            tag = re.search(r"'([^']*)'", problem)
            problem = f"tag {tag.group(1) if tag else '?'} is not allowed (plain YAML only)"
        return line, problem
    return "", " ".join(str(exc).split())


def read_yaml(path: Path) -> tuple[dict[str, Any], dict[tuple[str, ...], int]]:
    """Read a YAML mapping and the line of each key path; InputError for every way it can fail."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, expected a YAML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read: {exc}") from None
    try:
        node = yaml.compose(text, Loader=UniqueKeyLoader)
        data = yaml.load(text, Loader=UniqueKeyLoader)
    except yaml.YAMLError as exc:
        line, problem = yaml_problem(exc)
        raise InputError(f"{path}:{line} YAML error: {problem}") from None
    except RecursionError:  # (thousands of nested brackets: was a RecursionError, exit 1)
        raise InputError(f"{path}:1: YAML error: nested too deeply") from None
    cycle, big = _cycle_line(node)
    if cycle is not None:  # `a: &a [*a]`: every later walk of the data would recurse for ever
        raise InputError(f"{path}:{cycle}: YAML error: an alias inside the node it refers to "
                         "(a recursive structure)")
    if big is not None:  # aliases of aliases: every walk of the data (a sweep's cases) explodes
        raise InputError(f"{path}:{big}: YAML error: its aliases expand to more than "
                         f"{MAX_EXPANDED_NODES:,} values")
    if data is None:
        raise InputError(f"{path}:1: the file is empty; expected a mapping of spec keys")
    if not isinstance(data, dict):
        raise InputError(f"{path}:1: expected a mapping of spec keys, got a {type(data).__name__}")
    return data, _line_map(node)
