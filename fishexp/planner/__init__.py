"""Ergodic trajectory planners (SPEC §4): ``pto`` (projection-based trajectory optimisation,
``newton`` or ``riccati`` descent metric) and ``direct`` (CasADi multiple shooting + IPOPT).

All methods optimise the same discrete objective (:mod:`fishexp.planner.problem`).
"""

from __future__ import annotations

from typing import Literal

from fishexp.planner.problem import PlanningError, PlanProblem, PlanResult, plan_metrics
from fishexp.planner.pto import Callback

__all__ = ["PlanProblem", "PlanResult", "PlanningError", "plan_metrics", "solve"]

Method = Literal["pto", "direct"]


def solve(
    problem: PlanProblem, method: Method = "pto", callback: Callback | None = None
) -> PlanResult:
    """Plan with ``method``; ``callback`` receives each iteration's record (PTO: per iteration
    including the initial guess; direct: per IPOPT iteration)."""
    if method == "pto":
        from fishexp.planner.pto import solve_pto

        return solve_pto(problem, callback)
    if method == "direct":
        from fishexp.planner.direct import solve_direct

        return solve_direct(problem, callback)
    raise ValueError(f"unknown planning method {method!r} (expected 'pto' or 'direct')")
