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


def at_path(path: str, message: str) -> ValueError:
    """A ValueError whose message carries a sub-path of the field that failed.

    Cross-field validators can only raise at the level of the model that holds both fields;
    the prefix lets the error formatter point at the exact key anyway."""
    return ValueError(f"[{path}] {message}")


class Spec(BaseModel):
    """Frozen, unknown keys refused, defaults validated, no NaN or infinity anywhere."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _no_bool_as_number(cls, data: Any) -> Any:
        # Pydantic's lax mode reads `true` as 1 in a number field (`plan.harmonics: true` gave
        # K = 1); a boolean is only valid where the field itself is one. (A model validator:
        # pydantic allows no before-validator on the discriminator fields.)
        if isinstance(data, dict):
            for name, v in data.items():
                field = cls.model_fields.get(name) if isinstance(name, str) else None
                if field is not None and _has_bool(v) and not _accepts_bool(field.annotation):
                    raise at_path(name, "expected a number, got a boolean (true/false)")
        return data


def _has_bool(v: Any) -> bool:
    return isinstance(v, bool) or (isinstance(v, list | tuple) and any(_has_bool(x) for x in v))


def _accepts_bool(tp: Any) -> bool:
    return tp is bool or tp is Any or any(_accepts_bool(a) for a in typing.get_args(tp))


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
