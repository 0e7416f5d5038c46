"""NMPC trajectory tracking (SPEC §5): the control problem (:class:`ControlProblem`), how it is
solved (:class:`NmpcOptions`: ipopt, fatrop or rti), the controller (:class:`NMPC`) and the
closed loop against the plant in a :class:`Scenario`."""

from __future__ import annotations

from fishexp.tracking.closed_loop import ClosedLoopSolution, TrackingError, simulate_closed_loop
from fishexp.tracking.controller import NMPC, StepResult
from fishexp.tracking.metrics import SETTLE_THRESHOLD_M, track_metrics
from fishexp.tracking.options import SOLVERS, NmpcOptions
from fishexp.tracking.problem import ControlProblem
from fishexp.tracking.reference import Reference
from fishexp.tracking.scenario import Scenario

__all__ = [
    "NMPC",
    "SETTLE_THRESHOLD_M",
    "SOLVERS",
    "ClosedLoopSolution",
    "ControlProblem",
    "NmpcOptions",
    "Reference",
    "Scenario",
    "StepResult",
    "TrackingError",
    "simulate_closed_loop",
    "track_metrics",
]
