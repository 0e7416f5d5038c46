"""Exploration metrics (SPEC §10 ``explore.*``) from what a run recorded: every one recomputes
from the files of the run directory (``replans.csv``, ``readings.csv``, ``explore.csv``,
``maps.npz``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["explore_metrics", "time_to_localize"]


def time_to_localize(times: np.ndarray, errors: np.ndarray, radius: float) -> float | None:
    """First of ``times`` after which every error is within ``radius`` until the end; None if never.

    ``times`` are the replan times and the end time, ``errors`` the estimate's argmax distance to
    the true argmax at each.
    """
    ok = np.asarray(errors) <= radius
    if ok.size == 0 or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(times[0] if bad.size == 0 else times[bad[-1] + 1])


def explore_metrics(
    *,
    true_argmax: tuple[float, float],
    replans: Sequence[Mapping[str, Any]],
    readings: Mapping[str, np.ndarray],
    path_X: np.ndarray,
    path_Y: np.ndarray,
    localize_radius: float,
    replan_period: float,
    ergodic_metric_truth: float | None,
    control_effort: float | None,
) -> dict[str, Any]:
    """The ``explore.*`` metrics. ``replans``: one dict per replan and a last one at the end
    (keys ``t, hotspot_error_m, map_rmse, estimate_time_s, target_time_s, plan_time_s``)."""
    t = np.array([r["t"] for r in replans], dtype=float)
    err = np.array([r["hotspot_error_m"] for r in replans], dtype=float)
    rmse = np.array([r["map_rmse"] for r in replans], dtype=float)
    cost = np.array([r["estimate_time_s"] + r["target_time_s"] + r["plan_time_s"]
                     for r in replans[:-1]], dtype=float)  # the last row (the end) plans nothing
    warm = cost[1:]
    d = np.hypot(np.asarray(readings["X"]) - true_argmax[0], np.asarray(readings["Y"]) - true_argmax[1])
    tmax = float(warm.max()) if warm.size else None
    return {
        "true_argmax_X": float(true_argmax[0]),
        "true_argmax_Y": float(true_argmax[1]),
        "time_to_localize_s": time_to_localize(t, err, localize_radius),
        "hotspot_error_final_m": float(err[-1]),
        "map_rmse_final": float(rmse[-1]),
        "map_rmse_mean": float(rmse.mean()),
        "readings_near_hotspot": float(np.mean(d <= 2.0 * localize_radius)) if d.size else 0.0,
        "path_length_m": float(np.sum(np.hypot(np.diff(path_X), np.diff(path_Y)))),
        "control_effort": control_effort,
        "readings": int(d.size),
        "replan_time_first_s": float(cost[0]) if cost.size else None,
        "replan_time_median_s": float(np.median(warm)) if warm.size else None,
        "replan_time_max_s": tmax,
        "realtime_factor": (replan_period / tmax) if tmax else None,
        "ergodic_metric_truth": ergodic_metric_truth,
    }
