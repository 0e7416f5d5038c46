"""What a planning method returns, and its SPEC §7 ``plan.*`` metrics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fishexp.input_limits import u_and_jacobian
from fishexp.planning.problem import PlanProblem, domain_excess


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
    X, Y = z[:, 3], z[:, 4]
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
        "max_domain_violation": domain_excess(problem, z),
        "path_length_m": float(np.sum(np.hypot(np.diff(X), np.diff(Y)))),
        **integration_errors(problem, z, w),
        **solution.info,
    }


def integration_errors(problem: PlanProblem, z: np.ndarray, w: np.ndarray) -> dict[str, float]:
    """How exactly the plan's RK4 steps integrate the model, against RK4 with twice the sub-steps
    (the coarse step's error is 16/15 of the difference for a fourth-order method):

    ``integration_error_m``
        the largest position error of one interval, each re-integrated from its own sample (what
        re-integrating plan.csv row by row with an accurate ODE solver finds);
    ``integration_drift_m``
        the largest position difference of the whole plan re-integrated from its first sample
        (the fish is open-loop unstable: explore.yaml's 90 s plan, 4e-7 m per interval, drifts
        2.2 mm).

    ``inf`` when the finer integration diverges."""
    from fishexp.planning.dynamics import horizon

    hz, _ = horizon(problem.model, problem.inputs, problem.dt, 2 * problem.substeps,
                    problem.n_intervals, False)
    with np.errstate(all="ignore"):
        step = np.asarray(hz.F.map(problem.n_intervals)(z[:-1].T, w.T)).T
        local = np.hypot(step[:, 3] - z[1:, 3], step[:, 4] - z[1:, 4]) * (16.0 / 15.0)
        fine = hz.rollout(z[0], w)
        drift = np.hypot(fine[:, 3] - z[:, 3], fine[:, 4] - z[:, 4])
    inf = float("inf")
    return {"integration_error_m": float(local.max()) if np.all(np.isfinite(local)) else inf,
            "integration_drift_m": float(drift.max()) if np.all(np.isfinite(drift)) else inf}
