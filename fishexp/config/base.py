"""Shared pieces of the spec models: the frozen, strict base model and small validators."""

from __future__ import annotations

import math
import re
import typing
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, model_validator

Pair = tuple[float, float]
Weight2 = float | tuple[float, float]
Weight3 = float | tuple[float, float, float]

#: Prefix of a cross-field error message naming the sub-path it is about.
PATH_TAG = re.compile(r"^\[([A-Za-z0-9_.]+)\] ")
#: Prefix of an error message about its key *and* a sibling key (``[~horizon] ``): the error is
#: reported at the sibling when only the sibling came from ``--set``.
SIBLING_TAG = re.compile(r"^\[~([A-Za-z0-9_]+)\] ")


def at_path(path: str, message: str) -> ValueError:
    """A ValueError whose message carries a sub-path of the field that failed.

    Cross-field validators can only raise at the level of the model that holds both fields;
    the prefix lets the error formatter point at the exact key anyway."""
    return ValueError(f"[{path}] {message}")


def with_sibling(sibling: str, message: str) -> str:
    """``message`` about its key and the sibling key ``sibling`` (see :data:`SIBLING_TAG`)."""
    return f"[~{sibling}] {message}"


def raise_all(problems: list[ValueError]) -> None:
    """Raise every problem a cross-field validator found, at once: one ValueError with one
    ``at_path`` message per line (the error formatter reports each at its own key), so that a
    spec with three problems is not fixed one run at a time."""
    if problems:
        raise ValueError("\n".join(str(p) for p in problems))


class FrozenDict(dict[str, Any]):
    """A mapping field's value after validation: a ``dict`` (pydantic serialises it as one) that
    refuses changes, so that a spec is immutable all the way down."""

    def _refuse(self, *args: Any, **kwargs: Any) -> Any:
        raise TypeError("a spec cannot be changed after validation (make a new one with --set or "
                        "load_spec overrides)")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = __ior__ = _refuse

    def __hash__(self) -> int:  # type: ignore[override]
        return hash(tuple(sorted(self.items())))

    def __reduce__(self) -> Any:  # pickle and copy rebuild it whole, not item by item
        return (FrozenDict, (dict(self),))

    def __deepcopy__(self, memo: Any) -> FrozenDict:
        return self


class Boolean:
    """Stands in for a YAML ``true``/``false`` given where a number is expected. Pydantic's lax
    mode would read it as 1 or 0 (`plan.harmonics: true` gave K = 1); no validator accepts this
    object, so pydantic reports the key ("Input should be a valid integer") together with every
    other problem of the model."""

    def __init__(self, value: bool) -> None:
        self.value = value

    def __repr__(self) -> str:
        return "true" if self.value else "false"


class NoBoolAsNumber(BaseModel):
    """Booleans refused in number fields (also inside lists and mappings of numbers)."""

    @model_validator(mode="before")
    @classmethod
    def _no_bool_as_number(cls, data: Any) -> Any:
        # (A model validator: pydantic allows no before-validator on discriminator fields.)
        if not isinstance(data, dict):
            return data
        out = dict(data)
        for name, v in data.items():
            field = cls.model_fields.get(name) if isinstance(name, str) else None
            if field is not None and _wants_numbers(field.annotation):
                out[name] = _marked(v)
        return out


def _marked(v: Any) -> Any:
    if isinstance(v, bool):
        return Boolean(v)
    if isinstance(v, list | tuple):
        return [_marked(x) for x in v]
    if isinstance(v, dict):
        return {k: _marked(x) for k, x in v.items()}
    return v


def _wants_numbers(tp: Any) -> bool:
    """``tp`` holds numbers, no booleans and no nested model (which checks its own fields)."""
    seen: list[Any] = []

    def walk(t: Any) -> None:
        seen.append(t)
        for a in typing.get_args(t):
            walk(a)

    walk(tp)
    if any(t is bool or t is Any or (isinstance(t, type) and issubclass(t, BaseModel)) for t in seen):
        return False
    return any(t is float or t is int for t in seen)


class Spec(NoBoolAsNumber):
    """Frozen all the way down (sequences are tuples, mappings :class:`FrozenDict`), unknown
    keys refused, defaults validated, no NaN or infinity anywhere, no boolean read as a number."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True, allow_inf_nan=False)


def ordered(v: Pair, what: str = "bounds") -> Pair:
    if not v[0] < v[1]:
        raise ValueError(f"{what} [{v[0]}, {v[1]}]: the low end must be below the high end")
    return v


def diag_weight(v: float | tuple[float, ...], n: int) -> np.ndarray:
    return np.diag(np.full(n, float(v)) if isinstance(v, int | float) else np.asarray(v, dtype=float))


def non_negative_weights(v: Any) -> Any:
    values = [v] if isinstance(v, int | float) else list(v)
    if any(not (math.isfinite(x) and x >= 0) for x in values):
        raise ValueError(f"weights must be finite and non-negative, got {v}")
    return v


def divides(step: float, span: float) -> bool:
    """``span`` is an integer multiple of ``step`` (up to rounding)."""
    n = span / step
    return abs(n - round(n)) < 1e-9 * max(1.0, n)
