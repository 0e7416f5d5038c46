"""Shared pieces of the spec models: the frozen, strict base model and small validators."""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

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
