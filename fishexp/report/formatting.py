"""How metric values are shown to people (``fishexp show``, reports, ``fishexp compare``)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

#: The figures of a run a reader looks at first: the ones ``make run`` prints, per section.
HEADLINE: dict[str, tuple[str, ...]] = {
    "plan": ("ergodic_metric", "objective", "iterations", "solve_time_s"),
    "track": ("rmse_position", "rmse_position_late", "final_position_error", "solve_time_median_s",
              "solver_failures"),
    "simulate": ("steady_speed", "turning_radius"),
    "explore": ("time_to_localize_s", "hotspot_error_final_m", "map_rmse_final", "realtime_factor"),
}


#: Units of metrics whose name does not end in one (``_s``, ``_m``, ``_deg``); SI throughout.
UNITS: dict[str, str] = {
    "rmse_position": "m", "rmse_position_late": "m", "final_position_error": "m",
    "max_position_error": "m", "rmse_heading": "rad", "settle_time": "s", "steady_speed": "m/s",
    "turning_radius": "m", "max_alpha_rate": "rad/s", "max_domain_violation": "m",
    "true_argmax_X": "m", "true_argmax_Y": "m",
}


def unit_of(name: str) -> str:
    """The unit of a metric ``section.key`` (``""``: dimensionless or unknown)."""
    key = name.rsplit(".", 1)[-1]
    if key in UNITS:
        return UNITS[key]
    for suffix, unit in (("_s", "s"), ("_m", "m"), ("_deg", "deg")):
        if key.endswith(suffix):
            return unit
    return ""


def with_unit(name: str) -> str:
    """``name [unit]`` where the metric has one."""
    unit = unit_of(name)
    return f"{name} [{unit}]" if unit else name


def format_value(value: Any) -> str:
    """A metric as text: floats to 6 significant digits (an integral one of 1e6 or more, e.g. a
    seed read back from summary.csv, with every digit), a null (or NaN) as a dash (e.g. a
    hotspot never localised), everything else as Python prints it."""
    if value is None or (isinstance(value, float | np.floating) and np.isnan(value)):
        return "\u2014"  # (a sweep's summary.csv holds a null as NaN)
    if isinstance(value, bool | np.bool_):
        return str(bool(value))
    if isinstance(value, float | np.floating):
        number = float(value)
        if number.is_integer() and 1e6 <= abs(number) < 2**53:
            return str(int(number))  # a seed or a count read back as a float: every digit
        return f"{value:.6g}"
    return str(value)


def metric_rows(metrics: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """``(section.key, value)`` for every entry of a ``metrics.json``, in file order."""
    rows: list[tuple[str, Any]] = []
    for section, values in metrics.items():
        if isinstance(values, Mapping):
            rows.extend((f"{section}.{key}", value) for key, value in values.items())
        else:
            rows.append((section, values))
    return rows


def headline_rows(metrics: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """The headline metrics present in ``metrics`` (see :data:`HEADLINE`)."""
    out: list[tuple[str, Any]] = []
    for section, keys in HEADLINE.items():
        values = metrics.get(section)
        if isinstance(values, Mapping):
            out.extend((f"{section}.{k}", values[k]) for k in keys if k in values)
    return out
