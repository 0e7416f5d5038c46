"""Ergodic trajectory planning (SPEC §4): the problem (:class:`PlanProblem`), kept apart from the
methods that solve it, chosen by their options: :class:`PtoOptions` (projection-based trajectory
optimisation, ``newton`` or ``riccati`` descent metric) or :class:`DirectOptions` (CasADi
multiple shooting + IPOPT, the Fourier coefficients lifted or the dense transcription). All
methods optimise the same discrete objective (:mod:`fishexp.planning.problem`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fishexp.planning.options import DirectOptions, PtoOptions
from fishexp.planning.problem import PlanningError, PlanProblem
from fishexp.planning.solution import PlanSolution, plan_metrics

__all__ = [
    "DirectOptions",
    "PlanProblem",
    "PlanSolution",
    "PlanningError",
    "PtoOptions",
    "plan_metrics",
    "solve",
]

Callback = Callable[[dict[str, float]], None]
SearchCallback = Callable[[dict[str, Any]], None]


def solve(
    problem: PlanProblem, options: PtoOptions | DirectOptions, callback: Callback | None = None,
    search_callback: SearchCallback | None = None,
) -> PlanSolution:
    """Plan with the method that ``options`` configure; ``callback`` receives each iteration's
    record (PTO: per iteration including the initial guess; direct: per IPOPT iteration);
    ``search_callback`` the global search's progress records (PTO on long horizons, and the
    lifted direct method's PTO start there: each stage's start and end and the finalists'
    polish, see :func:`fishexp.planning.pto.solve_pto`)."""
    if isinstance(options, PtoOptions):
        from fishexp.planning.pto import solve_pto

        return solve_pto(problem, options, callback, search_callback)
    if isinstance(options, DirectOptions):
        if options.formulation == "lifted":  # c_k lifted: sparse, build linear in N (lifted.py)
            from fishexp.planning.lifted import solve_lifted

            return solve_lifted(problem, options, callback, search_callback=search_callback)
        from fishexp.planning.direct import solve_direct

        return solve_direct(problem, options, callback)
    raise TypeError(f"options must be PtoOptions or DirectOptions, got {type(options).__name__}")
