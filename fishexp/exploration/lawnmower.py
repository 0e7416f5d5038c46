"""The lawnmower pattern (SPEC §10 ``lawnmower``): rows along the tank's long side joined by half
circles the fish can turn, the default spacing, and a pure-pursuit course law along it."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = ["default_row_spacing", "lawnmower_waypoints", "pass_time", "pattern_length", "pursuit_course"]


def _long_side_along_x(size: tuple[float, float]) -> tuple[tuple[float, float], bool]:
    """The tank in a frame whose X is its long side, and whether that swaps the axes."""
    return ((size[1], size[0]), True) if size[1] > size[0] else ((size[0], size[1]), False)


def _rows(size: tuple[float, float], spacing: float) -> tuple[np.ndarray, float, float]:
    # Rows `spacing` apart from spacing / 2, as many as cover the width; when the last would lie on
    # or beyond the far wall (the width not a multiple), the rows are spread evenly between
    # spacing / 2 from either wall, no farther apart than `spacing` (two rows 0.8 m apart in a
    # 2 m tank left its last 0.4 m unswept; moving only the last row made turns the fish cannot).
    n = max(1, math.ceil(size[1] / spacing - 1e-9))
    ys = spacing / 2 + spacing * np.arange(n)
    if n == 1:
        ys = np.array([size[1] / 2])
    elif ys[-1] > size[1] - 1e-9:
        ys = np.linspace(spacing / 2, size[1] - spacing / 2, n)
    xm = spacing / 2 + 0.05  # the turn (a half circle of radius spacing / 2) stays inside
    return ys, xm, size[0] - xm


def lawnmower_waypoints(size: tuple[float, float], spacing: float, step: float = 0.05) -> np.ndarray:
    """Polyline ``(m, 2)`` of the pattern: rows along the tank's long side joined by half
    circles, then back."""
    frame, swapped = _long_side_along_x(size)
    ys, x0, x1 = _rows(frame, spacing)
    pts = []
    for j, y in enumerate(ys):
        xa, xb = (x0, x1) if j % 2 == 0 else (x1, x0)
        n = max(2, math.ceil(abs(xb - xa) / step) + 1)
        pts.append(np.column_stack([np.linspace(xa, xb, n), np.full(n, y)]))
        if j + 1 < len(ys):
            r = (ys[j + 1] - y) / 2
            side = 1.0 if j % 2 == 0 else -1.0  # turn outward at the row's end
            th = np.linspace(-np.pi / 2, np.pi / 2, max(3, math.ceil(np.pi * r / step)))
            pts.append(np.column_stack([xb + side * r * np.cos(th), y + r + r * np.sin(th)])[1:-1])
    forward = np.vstack(pts)
    both = np.vstack([forward, forward[::-1][1:]])  # and back, if time is left
    return both[:, ::-1].copy() if swapped else both


def pattern_length(size: tuple[float, float], spacing: float) -> float:
    """Length of one pass of the pattern (rows and turns)."""
    ys, x0, x1 = _rows(_long_side_along_x(size)[0], spacing)
    return len(ys) * (x1 - x0) + float(np.sum(np.diff(ys))) * math.pi / 2  # half circles between rows


def pass_time(size: tuple[float, float], spacing: float, speed: float,
              start: tuple[float, float] | None = None) -> float:
    """Seconds to swim one pass at ``speed``, with the way from ``start`` to the first row."""
    transit = 0.0
    if start is not None:  # to the first row's start (the pattern's first point)
        frame, swapped = _long_side_along_x(size)
        ys, x0, _ = _rows(frame, spacing)
        first = (ys[0], x0) if swapped else (x0, ys[0])
        transit = math.hypot(first[0] - start[0], first[1] - start[1])
    return (transit + pattern_length(size, spacing)) / speed


def default_row_spacing(size: tuple[float, float], duration: float, speed: float,
                        localize_radius: float, start: tuple[float, float] | None = None) -> float:
    """SPEC §10: the narrowest spacing (1 cm steps, at least ``2 localize_radius``) whose
    pattern, from ``start``, finishes within the duration at ``speed`` (the speed the baseline's
    reference swims: the fish's cruise speed)."""
    s = 2.0 * localize_radius
    while s < min(size) and pass_time(size, s, speed, start) > duration:
        s += 0.01
    return round(s, 2)


def pursuit_course(waypoints: np.ndarray, lookahead: float = 0.15) -> Callable[[float, float, float], float]:
    """Course law of pure pursuit along a polyline, with monotone progress."""
    seg = np.diff(waypoints, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    state = {"i": 0}

    def course(X: float, Y: float, psi: float) -> float:
        i = state["i"]
        hi = min(len(waypoints), i + 40)
        d = np.hypot(waypoints[i:hi, 0] - X, waypoints[i:hi, 1] - Y)
        i = state["i"] = i + int(np.argmin(d))
        s = cum[i] + lookahead
        k = min(int(np.searchsorted(cum, s)), len(waypoints) - 1)
        return math.atan2(waypoints[k, 1] - Y, waypoints[k, 0] - X)

    return course
