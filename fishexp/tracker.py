"""NMPC trajectory tracking (SPEC §5): the public entry points.

The implementation lives in :mod:`fishexp.nmpc` (problem, transcription, solvers) and
:mod:`fishexp.closed_loop` (plant simulation, result, metrics); this module re-exports them.
"""

from __future__ import annotations

from fishexp.closed_loop import (
    SETTLE_THRESHOLD_M,
    SOLVER_COLUMNS,
    TRACK_COLUMNS,
    TrackingError,
    TrackResult,
    plant_rhs,
    simulate_closed_loop,
    track_metrics,
)
from fishexp.nmpc import NMPC, SOLVERS, Reference, StepResult, TrackProblem, build_backend

__all__ = [
    "NMPC",
    "SETTLE_THRESHOLD_M",
    "SOLVERS",
    "SOLVER_COLUMNS",
    "TRACK_COLUMNS",
    "Reference",
    "StepResult",
    "TrackProblem",
    "TrackResult",
    "TrackingError",
    "build_backend",
    "plant_rhs",
    "simulate_closed_loop",
    "track_metrics",
]
