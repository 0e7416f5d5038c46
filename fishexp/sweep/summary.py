"""``summary.csv`` of a sweep: one row per case, the swept values, status, every numeric metric."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from fishexp.csvio import csv_text
from fishexp.rundir import atomic_write_text
from fishexp.sweep.spec import Sweep


def flatten(metrics: Mapping[str, Any], prefix: str = "") -> dict[str, float | int]:
    """``{"plan": {"ergodic_metric": 0.5, "iterations": 9}}`` -> ``{"plan.ergodic_metric": 0.5,
    "plan.iterations": 9}`` (numbers only: integers stay integers, booleans become 0 / 1 and a
    null NaN, so that every column of ``summary.csv`` stays numeric and sortable)."""
    flat: dict[str, float | int] = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{name}."))
        elif isinstance(value, bool | int):
            flat[name] = int(value)
        elif isinstance(value, float):
            flat[name] = value
        elif value is None:  # e.g. a hotspot never localised: the column stays, as NaN
            flat[name] = float("nan")
    return flat


def summary_columns(sweep: Sweep, rows: Mapping[str, dict[str, Any]]) -> dict[str, list[Any]]:
    """One row per case (``pending`` until it ran): swept values, status, metrics, error."""
    metric_names = sorted({k for r in rows.values() for k in r.get("flat", {})})
    cols: dict[str, list[Any]] = {"case": [], "index": [], **{k: [] for k in sweep.swept_keys},
                                  "status": [], **{m: [] for m in metric_names}, "error": []}
    for case in sweep.cases:
        row = rows.get(case.key, {"status": "pending"})
        cols["case"].append(case.key)
        cols["index"].append(case.index)
        for k in sweep.swept_keys:
            v = case.overrides.get(k)
            cols[k].append(json.dumps(v) if isinstance(v, list | dict) else v)
        cols["status"].append(row["status"])
        for m in metric_names:
            cols[m].append(row.get("flat", {}).get(m, float("nan")))
        cols["error"].append(row.get("error") or "")
    return cols


def write_summary(out: Path, sweep: Sweep, rows: Mapping[str, dict[str, Any]]) -> None:
    atomic_write_text(out / "summary.csv", csv_text(summary_columns(sweep, rows)))
