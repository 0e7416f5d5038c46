"""Dotted keys: ``--set plan.dt=0.05`` on the command line and the keys of a sweep's grid go
through the same code path."""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping
from typing import Any

import yaml

from fishexp.config.yamlio import UniqueKeyLoader, yaml_problem
from fishexp.errors import InputError


def set_dotted(data: dict[str, Any], key: str, value: Any) -> tuple[str, ...]:
    """Set ``data[a][b]... = value`` for ``key = "a.b..."`` in place, creating missing mappings;
    an integer part indexes an existing list (``pdf.components.0.weight``). Returns the key's
    parts. ``ValueError`` when the key is malformed or passes through a value that is neither."""
    parts = tuple(key.strip().split("."))
    if not key.strip() or any(not part for part in parts):
        raise ValueError(f"{key!r} is not a dotted key like plan.dt")
    node: Any = data
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        where = ".".join(parts[:i])
        if isinstance(node, list):
            if not (re.fullmatch(r"[0-9]+", part) and int(part) < len(node)):  # (not "²".isdigit())
                raise ValueError(f"{where} is a list of {len(node)}: {part!r} is not an index in it")
            if last:
                node[int(part)] = value
            else:
                node = node[int(part)]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                child = node.get(part)
                if child is None:
                    child = node[part] = {}
                node = child
        else:
            raise ValueError(f"{where} is not a mapping or a list")
    return parts


def flatten_dotted(data: Any, prefix: str = "") -> dict[str, Any]:
    """The leaves of nested mappings under their dotted keys (``{"plan": {"dt": 0.1}}`` ->
    ``{"plan.dt": 0.1}``); lists are leaves."""
    if isinstance(data, Mapping):
        out: dict[str, Any] = {}
        for k, v in data.items():
            out.update(flatten_dotted(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: data}


def apply_overrides(
    data: dict[str, Any], overrides: list[str]
) -> tuple[dict[str, Any], set[tuple[str, ...]]]:
    """Apply ``--set a.b=VALUE`` overrides (VALUE parsed as YAML) to a copy of ``data``; returns
    it and the key paths that were set (their errors then point at ``--set``)."""
    data = copy.deepcopy(data)
    touched: set[tuple[str, ...]] = set()
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep:
            raise InputError(f"--set {item}: expected KEY=VALUE with KEY like plan.dt")
        try:
            value = yaml.load(raw, Loader=UniqueKeyLoader)
        except yaml.YAMLError as exc:
            raise InputError(f"--set {item}: VALUE is not valid YAML: {yaml_problem(exc)[1]}") from None
        except RecursionError:  # (hundreds of nested brackets: was a RecursionError, exit 1)
            raise InputError(f"--set {key}: VALUE is nested too deeply") from None
        try:
            touched.add(set_dotted(data, key, value))
        except ValueError as exc:
            raise InputError(f"--set {item}: {exc}") from None
    return data, touched
