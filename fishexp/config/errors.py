"""Pydantic validation errors as one line per problem: ``FILE:LINE: key.path: message``."""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from pydantic import ValidationError

from fishexp.config.base import PATH_TAG, SIBLING_TAG, Boolean

Lines = Mapping[tuple[str, ...], int]


def format_errors(
    exc: ValidationError,
    source: str,
    data: Mapping[str, Any],
    lines: Lines,
    overridden: set[tuple[str, ...]] = frozenset(),  # type: ignore[assignment]
    union_message: str = "pdf kind must be one of gaussian, mixture, uniform, grid",
) -> list[str]:
    """One line per error, pointing at the key's line in ``source`` (or at ``--set`` when the
    key was overridden on the command line). Pydantic's locations (which may include union tags
    and field names instead of aliases) are mapped onto the path in ``data``."""
    problems = []
    errors = [(err, *_mapped(err, data)) for err in exc.errors(include_url=False)]
    alternatives: dict[tuple[str, ...], list[str]] = {}  # path -> union members that failed
    for _, path, _, tag in errors:
        if tag is not None:
            alternatives.setdefault(tuple(path), []).append(tag)
    merged: set[tuple[str, ...]] = set()
    paths = [tuple(p) for _, p, _, _ in errors]
    for err, path, node, tag in errors:
        if err["type"] == "too_short" and any(len(q) > len(path) and q[: len(path)] == tuple(path)
                                              for q in paths):
            continue  # (`[foo]` is an invalid item, not also a list "with 0 items after validation")
        if tag is not None and len(alternatives[tuple(path)]) > 1:
            # `Q: [1, 1]` fails every member of `float | tuple[float, float, float]`: one problem.
            if tuple(path) in merged:
                continue
            merged.add(tuple(path))
            members = dict.fromkeys(_member(t) for t in alternatives[tuple(path)])  # (ordered, unique)
            err = {**err, "msg": "expected " + " or ".join(members), "type": "union"}
        msg = err["msg"].removeprefix("Value error, ")
        if isinstance(err.get("input"), Boolean):
            msg += f", got {err['input']!r}"
        parts = msg.split("\n")
        if len(parts) > 1 and not all(PATH_TAG.match(p) for p in parts):
            parts = [" ".join(msg.split())]  # a value's own newlines: one line (raise_all tags each)
        for part in parts:
            problems.append(_line(err, list(path), node, part, source, lines, overridden, union_message))
    return problems


def _line(err: Any, path: list[str], node: Any, msg: str, source: str, lines: Lines,
          overridden: set[tuple[str, ...]], union_message: str) -> str:
    """One problem as ``WHERE: key.path: message``."""
    tagged = PATH_TAG.match(msg)
    if tagged:
        path.extend(tagged.group(1).split("."))
        msg = msg[tagged.end():]
    sibling = SIBLING_TAG.match(msg)
    if sibling:
        msg = msg[sibling.end():]
        other = [*path[:-1], sibling.group(1)]
        if path and not _overridden(path, overridden) and _overridden(other, overridden):
            path = other  # (`--set plan.horizon=5.05` broke it, not the file's plan.dt)
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif err["type"] in ("union_tag_invalid", "union_tag_not_found"):
        msg = union_message
        if isinstance(node, Mapping) and "kind" in node:
            path.append("kind")
    keypath = ".".join(path) or "(top level)"
    if _overridden(path, overridden):
        where = "--set"
    elif not lines:  # a mapping made in Python: no file lines to point at
        where = source
    else:
        line = next((lines[tuple(path[:n])] for n in range(len(path), 0, -1)
                     if tuple(path[:n]) in lines), 1)
        where = f"{source}:{line}"
    return f"{where}: {keypath}: {msg}"


def _overridden(path: list[str], overridden: set[tuple[str, ...]]) -> bool:
    """Whether ``path`` came from ``--set``: the key itself, a key above it, or (``--set
    track.Q.0=5`` on a list the file lacks) one below it."""
    return any(tuple(path[: len(p)]) == p or (bool(path) and p[: len(path)] == tuple(path))
               for p in overridden)


#: How pydantic names the members of a union of plain types in an error's location.
_TYPE_TAG = re.compile(r"^(float|int|str|bool|none|(list|tuple|dict)\[.*\])$")


def _mapped(err: Any, data: Mapping[str, Any]) -> tuple[list[str], Any, str | None]:
    """The error's location as a path in ``data``, the value there, and the union member the
    location names when nothing below that member is in ``data`` (an alternative of a
    scalar-or-list union such as ``float | tuple[float, float, float]``), else None."""
    path: list[str] = []
    node: Any = data
    tag: str | None = None
    for part in err["loc"]:
        key = str(part)
        if isinstance(node, Mapping) and key in node:
            path.append(key)
            node = node[key]
            tag = None  # the member's own fields are in the data: not an alternative
        elif isinstance(node, list) and isinstance(part, int) and part < len(node):
            path.append(key)
            node = node[part]
            tag = None
        elif err["type"] in ("extra_forbidden", "missing") and part == err["loc"][-1]:
            if not (tag is not None and isinstance(node, list)):  # (a tuple member's item: no key)
                path.append(key)
                tag = None
        elif isinstance(part, str) and tag is None and _TYPE_TAG.match(part):
            tag = part  # (other skipped parts: a discriminated union's tag, a filled-in default)
        elif node is data and not path and isinstance(part, str):
            # A section the file leaves out (filled in by default): still its key, so that a
            # cross-section rule inside it reads `track.duration`, not `duration`.
            path.append(key)
            node = {}
    return path, node, tag


def _member(tag: str) -> str:
    """A union member's type as a user reads it."""
    names = {"float": "a number", "int": "an integer", "str": "a string", "bool": "true or false"}
    if tag in names:
        return names[tag]
    if tag.startswith("tuple[") and tag.endswith("]"):
        items = [t.strip() for t in tag[6:-1].split(",")]
        if items and all(t == items[0] for t in items) and items[0] in ("float", "int"):
            return f"a list of {len(items)} numbers"
    return tag
