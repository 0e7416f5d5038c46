"""From a spec file (and ``--set`` overrides) to a validated :class:`ExperimentSpec`, and back."""

from __future__ import annotations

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


def load_spec(path: Path | str, overrides: Sequence[str] | str | None = None,
              command: str | None = None) -> ExperimentSpec:
    """Read, override and validate a spec file (:class:`~fishexp.errors.InputError` with one
    line per problem otherwise). ``overrides``: ``KEY=VALUE`` strings as ``--set`` takes them
    (one string is one override); ``command``: see :func:`validate_data`."""
    path = Path(path)
    data, lines = read_yaml(path)
    items = [overrides] if isinstance(overrides, str) else list(overrides or [])
    data, touched = apply_overrides(data, items)
    return validate_data(data, str(path), lines, path.parent, touched, command)


def dump_spec(spec: ExperimentSpec) -> str:
    """The resolved spec as YAML; loading it again gives the same spec."""
    return yaml.safe_dump(spec.resolved(), sort_keys=False, default_flow_style=None, width=100)
