"""What the IPOPT-based planners share: an iterate recorder and the per-iteration history."""

from __future__ import annotations

from typing import Any

import numpy as np

from fishexp.planning.problem import ObjectiveParts, PlanProblem, objective_parts


def iterate_recorder(nx: int, ng: int, npar: int) -> Any:
    """An IPOPT ``iteration_callback`` storing every primal iterate (``.iterates``)."""
    import casadi as ca

    class _Recorder(ca.Callback):
        def __init__(self) -> None:
            ca.Callback.__init__(self)
            self.iterates: list[np.ndarray] = []
            self.construct("plan_direct_iterates", {})

        def get_n_in(self) -> int:
            return ca.nlpsol_n_out()

        def get_n_out(self) -> int:
            return 1

        def get_name_in(self, i: int) -> str:
            return ca.nlpsol_out(i)

        def get_name_out(self, i: int) -> str:
            return "ret"

        def get_sparsity_in(self, i: int) -> Any:
            n = ca.nlpsol_out(i)
            if n in ("f",):
                return ca.Sparsity.dense(1, 1)
            if n in ("x", "lam_x"):
                return ca.Sparsity.dense(nx, 1)
            if n in ("g", "lam_g"):
                return ca.Sparsity.dense(ng, 1)
            if n == "lam_p":
                return ca.Sparsity.dense(npar, 1)
            return ca.Sparsity(0, 0)

        def eval(self, arg: Any) -> list[Any]:
            self.iterates.append(np.asarray(arg[0]).ravel().copy())
            return [0]

    return _Recorder()


def ipopt_history(
    problem: PlanProblem, stats: dict[str, Any], iterates: list[np.ndarray],
    z_init: np.ndarray, w_init: np.ndarray, final: ObjectiveParts,
) -> list[dict[str, float]]:
    """PlanSolution ``history`` of an IPOPT solve: the initial guess, then IPOPT's objective and
    primal step per iteration with ``E`` and the effort of each recorded iterate (decision
    vector ``[Z (column-major), W, ...]``; the iterates need not satisfy the dynamics before
    convergence); the last record is the returned plan's. ``dir_derivative`` is NaN."""
    n = problem.n_intervals
    nz = 8 * (n + 1)
    init = objective_parts(problem, z_init, w_init)
    history: list[dict[str, float]] = [{
        "iteration": 0, "objective": init.objective, "ergodic_metric": init.ergodic_metric,
        "control_effort": init.control_effort, "step": 0.0, "dir_derivative": float("nan"),
    }]
    its = stats.get("iterations", {})
    objs, steps = its.get("obj", []), its.get("alpha_pr", [])
    for i in range(1, len(objs)):
        E = effort = float("nan")
        if i < len(iterates) and len(objs) == len(iterates):
            zi = iterates[i][:nz].reshape(n + 1, 8)
            wi = iterates[i][nz:nz + 2 * n].reshape(n, 2)
            E = float(problem.basis.metric(zi[:, 3], zi[:, 4], problem.phi, problem.dt))
            effort = 0.5 * problem.dt * float(np.einsum("ij,jk,ik->", wi, problem.control_weight, wi))
        history.append({"iteration": i, "objective": float(objs[i]), "ergodic_metric": E,
                        "control_effort": effort, "step": float(steps[i]),
                        "dir_derivative": float("nan")})
    if len(history) > 1:
        history[-1].update(objective=final.objective, ergodic_metric=final.ergodic_metric,
                           control_effort=final.control_effort)
    return history
