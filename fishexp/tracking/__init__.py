"""NMPC trajectory tracking (SPEC §5): the control problem (:class:`ControlProblem`), how it is
solved (:class:`NmpcOptions`: ipopt, fatrop or rti), the controller (:class:`NMPC`), the
offset-free NMPC's estimator (:class:`EkfOptions` with the :class:`ParametricModel` of the problem)
and the closed loop against the plant in a :class:`Scenario`."""

from __future__ import annotations

from fishexp.tracking.backends import needs_compile
from fishexp.tracking.closed_loop import ClosedLoop, ClosedLoopSolution, TrackingError, simulate_closed_loop
from fishexp.tracking.controller import NMPC, StepResult
from fishexp.tracking.estimation import EKF, EkfOptions
from fishexp.tracking.metrics import SETTLE_THRESHOLD_M, track_metrics
from fishexp.tracking.options import SOLVERS, NmpcOptions
from fishexp.tracking.parametric import ParametricModel
from fishexp.tracking.problem import ControlProblem
from fishexp.tracking.reference import Reference
from fishexp.tracking.scenario import Scenario

__all__ = [
    "EKF",
    "NMPC",
    "SETTLE_THRESHOLD_M",
    "SOLVERS",
    "ClosedLoop",
    "ClosedLoopSolution",
    "ControlProblem",
    "EkfOptions",
    "NmpcOptions",
    "ParametricModel",
    "Reference",
    "Scenario",
    "StepResult",
    "TrackingError",
    "needs_compile",
    "simulate_closed_loop",
    "track_metrics",
]
