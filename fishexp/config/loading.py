"""From a spec file (and ``--set`` overrides) to a validated :class:`ExperimentSpec`, and back."""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from fishexp.config.errors import format_errors
from fishexp.config.experiment import ExperimentSpec
from fishexp.config.overrides import apply_overrides
from fishexp.config.yamlio import read_yaml
from fishexp.errors import InputError


def validate_data(
    data: dict[str, Any],
    source: str = "<spec>",
    lines: Mapping[tuple[str, ...], int] | None = None,
    base_dir: Path | None = None,
    overridden: set[tuple[str, ...]] | None = None,
    command: str | None = None,
) -> ExperimentSpec:
    """Validate a spec mapping; InputError lists every problem, one line each. ``command``
    (``"explore"``) adds the rules only that command has (what the exploration cannot use)."""
    context = {"base_dir": str(base_dir or Path(".")), "command": command}
    try:
        return ExperimentSpec.model_validate(data, context=context)
    except ValidationError as exc:
        raise InputError(format_errors(exc, source, data, lines or {}, overridden or set())) from None


#: The sections of a spec (``name`` and ``seed`` are a sweep's keys too).
SPEC_SECTIONS = frozenset(ExperimentSpec.model_fields) - {"name", "seed"}
#: Keys only a sweep file has.
SWEEP_KEYS = frozenset({"base", "grid", "zip", "repeats", "command"})


def is_sweep_file(data: dict[str, Any]) -> bool:
    """Whether a YAML mapping is a sweep file rather than a spec: it names a base spec, or has a
    sweep's keys and no spec section (a missing ``base`` or a stray section: the sweep's
    validation says so)."""
    keys = set(data)
    return "base" in keys or (bool(keys & SWEEP_KEYS) and not keys & SPEC_SECTIONS)


def load_spec(path: Path | str | Mapping[str, Any], overrides: Sequence[str] | str | None = None,
              command: str | None = None) -> ExperimentSpec:
    """Read, override and validate a spec file, or a mapping with the file's structure
    (:class:`~fishexp.errors.InputError` with one line per problem otherwise; a mapping's lines
    read ``<spec mapping>: key.path: ...``). ``overrides``: ``KEY=VALUE`` strings as ``--set``
    takes them (one string is one override); ``command``: see :func:`validate_data`."""
    items = [overrides] if isinstance(overrides, str) else list(overrides or [])
    lines: Mapping[tuple[str, ...], int]
    if isinstance(path, Mapping):
        data, lines, source, base = copy.deepcopy(dict(path)), {}, "<spec mapping>", None
    else:
        path = Path(path)
        (data, lines), source, base = read_yaml(path), str(path), path.parent
    if is_sweep_file(data):  # (each sweep key was an "unknown key", with no word of `sweep`)
        raise InputError(f"{source}: a sweep file, not an experiment spec: run it with fishexp sweep "
                         f"{path if base is not None else 'FILE'}")
    data, touched = apply_overrides(data, items)
    return validate_data(data, source, lines, base, touched, command)


def dump_spec(spec: ExperimentSpec) -> str:
    """The resolved spec as YAML; loading it again gives the same spec."""
    return yaml.safe_dump(spec.resolved(), sort_keys=False, default_flow_style=None, width=100)
