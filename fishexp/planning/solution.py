"""What a planning method returns, and its SPEC §7 ``plan.*`` metrics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fishexp.input_limits import u_and_jacobian
from fishexp.planning.problem import PlanProblem


@dataclass(frozen=True)
class PlanSolution:
    """A discrete plan and how it was obtained.

    ``z`` is ``(N+1, 8)`` = ``[vx, vy, omega, X, Y, psi, p1, p2]`` at the samples ``t``; ``w``
    (``(N, 2)``) are the rates held on each interval. ``history`` has one dict per iteration
    (iteration 0 = the initial guess) with keys ``iteration, objective, ergodic_metric,
    control_effort, step, dir_derivative``. ``compile_time_s`` is the part of ``build_time_s``
    spent compiling generated C code (0 when it was cached). ``info`` holds what the method
    reports beyond that (e.g. the global search's ``initial_guess`` and ``stages``): metrics.
    """

    t: np.ndarray
    z: np.ndarray
    w: np.ndarray
    history: list[dict[str, float]]
    converged: bool
    message: str
    solve_time_s: float
    build_time_s: float
    compile_time_s: float
    objective: float
    ergodic_metric: float
    control_effort: float
    barrier: float
    method: str
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def iterations(self) -> int:
        """Number of iterations performed (history entries after the initial guess)."""
        return max(len(self.history) - 1, 0)


def plan_metrics(problem: PlanProblem, solution: PlanSolution) -> dict[str, Any]:
    """SPEC §7 ``plan.*`` metrics of a solution; violations against the configured bounds (the
    real box, not the barrier edge), 0 when inside."""
    z, w = solution.z, solution.w
    L1, L2 = problem.domain
    X, Y = z[:, 3], z[:, 4]
    dom = np.maximum.reduce([-X, X - L1, -Y, Y - L2, np.zeros_like(X)])
    return {
        "ergodic_metric": float(solution.ergodic_metric),
        "objective": float(solution.objective),
        "control_effort": float(solution.control_effort),
        "barrier": float(solution.barrier),
        "iterations": int(solution.iterations),
        "converged": bool(solution.converged),
        "solve_time_s": float(solution.solve_time_s),
        "build_time_s": float(solution.build_time_s),
        "compile_time_s": float(solution.compile_time_s),
        "max_input_violation": problem.box.box_violation(z[:, 6:8]),
        **({"max_u_box_violation": problem.u_box.violation(u_and_jacobian(z[:, 6], z[:, 7])[0])}
           if problem.u_box is not None else {}),
        "max_rate_violation": problem.box.rate_violation(w),
        "max_domain_violation": float(dom.max(initial=0.0)),
        "path_length_m": float(np.sum(np.hypot(np.diff(X), np.diff(Y)))),
        "integration_error_m": integration_error(problem, z, w),
        **solution.info,
    }


def integration_error(problem: PlanProblem, z: np.ndarray, w: np.ndarray) -> float:
    """Largest position difference (m) between the plan and its re-integration from the first
    sample with twice the RK4 sub-steps: the plan's own integration error, what an accurate ODE
    solver re-integrating plan.csv would find (``inf`` when the finer one diverges)."""
    from fishexp.planning.dynamics import horizon

    hz, _ = horizon(problem.model, problem.inputs, problem.dt, 2 * problem.substeps,
                    problem.n_intervals, False)
    with np.errstate(all="ignore"):
        fine = hz.rollout(z[0], w)
        err = np.hypot(fine[:, 3] - z[:, 3], fine[:, 4] - z[:, 4])
    return float(err.max()) if np.all(np.isfinite(err)) else float("inf")
