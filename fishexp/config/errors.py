"""Pydantic validation errors as one line per problem: ``FILE:LINE: key.path: message``."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pydantic import ValidationError

from fishexp.config.base import PATH_TAG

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
    for err in exc.errors(include_url=False):
        path: list[str] = []
        node: Any = data
        for part in err["loc"]:
            key = str(part)
            if isinstance(node, Mapping) and key in node:
                path.append(key)
                node = node[key]
            elif isinstance(node, list) and isinstance(part, int) and part < len(node):
                path.append(key)
                node = node[part]
            elif err["type"] in ("extra_forbidden", "missing") and part == err["loc"][-1]:
                path.append(key)
        msg = err["msg"].removeprefix("Value error, ")
        tagged = PATH_TAG.match(msg)
        if tagged:
            path.extend(tagged.group(1).split("."))
            msg = msg[tagged.end():]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif err["type"] in ("union_tag_invalid", "union_tag_not_found"):
            msg = union_message
            if isinstance(node, Mapping) and "kind" in node:
                path.append("kind")
        keypath = ".".join(path) or "(top level)"
        if any(tuple(path[: len(p)]) == p for p in overridden):
            where = "--set"
        else:
            line = next((lines[tuple(path[:n])] for n in range(len(path), 0, -1)
                         if tuple(path[:n]) in lines), 1)
            where = f"{source}:{line}"
        problems.append(f"{where}: {keypath}: {msg}")
    return problems
