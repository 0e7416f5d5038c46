"""Direct transcription of the planning problem (SPEC §4 ``direct``): CasADi multiple shooting
solved by IPOPT.

Decision variables ``Z`` (``8 x (N+1)``) and ``W`` (``2 x N``), gap constraints
``Z_{i+1} - F(Z_i, W_i) = 0`` through one mapped call of the cached step function, hard bounds
on inputs, rates and the domain (and, with ``PlanProblem.u_box``, rows keeping ``u(alpha)`` in
the u box) instead of the barrier. The bounds sit at the barrier edges
(``barrier_margin`` inside the real bounds), so the returned plan has zero barrier and its
objective is directly comparable with PTO's.

The ergodic metric is written with MX matrix products (``c = Cx^T diag(w) Cy / h``), which
keeps the graph small; the NLP (with ``phi, q, R`` as parameters) is built once per problem
shape and cached at module level.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from fishexp import interrupts
from fishexp.model import alpha_to_u
from fishexp.planning.dynamics import horizon, step_functions
from fishexp.planning.guesses import initial_guess
from fishexp.planning.ipopt import ipopt_history
from fishexp.planning.ipopt import iterate_recorder as _iterate_recorder
from fishexp.planning.options import DirectOptions
from fishexp.planning.problem import PlanningError, PlanProblem, objective_parts
from fishexp.planning.solution import PlanSolution

_NLP_CACHE: dict[tuple[Any, ...], Any] = {}


def _trapezoid(n_samples: int) -> np.ndarray:
    """Weights of ``(1/T) integral`` by the trapezoid rule (sum 1), as in ``ergodic.py``."""
    from fishexp.ergodic import trapezoid_weights

    return np.asarray(trapezoid_weights(n_samples, 1.0), dtype=float)


def _build(problem: PlanProblem, max_iter: int, tol: float) -> Any:
    import casadi as ca

    n, basis = problem.n_intervals, problem.basis
    K = basis.K
    L1, L2 = problem.domain
    step, _ = step_functions(problem.model, problem.inputs, problem.dt, problem.substeps, False)
    Z = ca.MX.sym("Z", 8, n + 1)
    W = ca.MX.sym("W", 2, n)
    phi = ca.MX.sym("phi", K + 1, K + 1)
    qR = ca.MX.sym("qR", 5)  # q, R (column-major 2x2)
    gaps = step.F_sym.map(n)(Z[:, :-1], W) - Z[:, 1:]
    k = np.arange(K + 1, dtype=float)
    X, Y = Z[3, :].T, Z[4, :].T
    Cx = ca.cos(ca.mtimes(X, ca.DM(np.pi * k / L1).T))
    Cy = ca.cos(ca.mtimes(Y, ca.DM(np.pi * k / L2).T))
    wts = ca.DM(_trapezoid(n + 1))
    c = ca.mtimes(Cx.T, ca.mtimes(ca.diag(wts), Cy)) / ca.DM(np.asarray(basis.h))
    d = c - phi
    E = ca.sum1(ca.sum2(ca.DM(np.asarray(basis.lam)) * d * d))
    R = ca.reshape(qR[1:5], 2, 2)
    effort = 0.5 * problem.dt * ca.sum1(ca.sum2(W * ca.mtimes(R, W)))
    J = qR[0] * E + effort
    x = ca.veccat(Z, W)
    p = ca.veccat(phi, qR)
    g = ca.vec(gaps)
    if problem.u_box is not None:  # u(alpha) in the eq. 45 box, samples 1..N
        u1, u2 = alpha_to_u(Z[6, 1:], Z[7, 1:])
        g = ca.vertcat(g, ca.vec(ca.vertcat(u1, u2)))
    nlp = {"x": x, "p": p, "f": J, "g": g}
    recorder = _iterate_recorder(x.numel(), g.numel(), p.numel())
    opts = {
        "iteration_callback": recorder,
        "show_eval_warnings": False,  # NaN at rejected IPOPT trial points is routine
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.linear_solver": "mumps",
        "ipopt.tol": tol,
        "ipopt.max_iter": int(max_iter),
        "ipopt.sb": "yes",
    }
    return ca.nlpsol("plan_direct", "ipopt", nlp, opts), recorder


def _solver(problem: PlanProblem, options: DirectOptions) -> tuple[tuple[Any, Any], float]:
    """Cached NLP solver for this problem shape with its iterate recorder, and the time it took
    to build (0 if cached)."""
    tol = min(max(options.tolerance, 1e-10), 1e-6)
    key = (
        problem.model, problem.inputs, float(problem.dt), int(problem.substeps),
        problem.n_intervals, problem.basis.K, problem.domain, int(options.max_iterations), tol,
        problem.u_box is not None,
    )
    if key in _NLP_CACHE:
        return _NLP_CACHE[key], 0.0
    t0 = time.perf_counter()
    solver = _build(problem, options.max_iterations, tol)
    _NLP_CACHE[key] = solver
    return solver, time.perf_counter() - t0


def solve_direct(
    problem: PlanProblem, options: DirectOptions,
    callback: Callable[[dict[str, float]], None] | None = None,
) -> PlanSolution:
    """Solve the transcribed problem with IPOPT, warm-started from PTO's initial guess.

    ``history`` holds IPOPT's per-iteration objective (without barrier: hard bounds), primal
    step, and ``ergodic_metric``/``control_effort`` of each iterate (recorded through IPOPT's
    iteration callback; the iterates need not satisfy the dynamics before convergence);
    ``dir_derivative`` is NaN (IPOPT has none).
    ``callback`` receives the records after the solve.
    """
    t_build = time.perf_counter()
    (solver, recorder), _ = _solver(problem, options)
    hz, compile_s = horizon(problem.model, problem.inputs, problem.dt, problem.substeps,
                            problem.n_intervals, options.jit)
    build = time.perf_counter() - t_build  # ~0 when both were cached

    t0 = time.perf_counter()
    n = problem.n_intervals
    z_init, w_init = initial_guess(problem, options.initial_rates, hz)
    b = problem.bounds
    zlo = np.full((n + 1, 8), -np.inf)
    zhi = np.full((n + 1, 8), np.inf)
    zlo[:, b.z_index], zhi[:, b.z_index] = b.z_lo, b.z_hi
    zlo[0], zhi[0] = problem.z0, problem.z0
    # Keep the warm start inside the bounds IPOPT will enforce.
    z_init = np.clip(z_init, zlo, zhi)
    w_init = np.clip(w_init, b.w_lo, b.w_hi)
    wlo = np.broadcast_to(b.w_lo, (n, 2))
    whi = np.broadcast_to(b.w_hi, (n, 2))
    # veccat is column-major: Z columns (time samples) first, then W columns.
    lbx = np.concatenate([zlo.ravel(), wlo.ravel()])
    ubx = np.concatenate([zhi.ravel(), whi.ravel()])
    x0 = np.concatenate([z_init.ravel(), w_init.ravel()])
    p = np.concatenate([problem.phi.ravel(order="F"), [problem.ergodic_weight],
                        problem.control_weight.ravel(order="F")])
    lbg, ubg = np.zeros(8 * n), np.zeros(8 * n)
    if b.u_lo is not None and b.u_hi is not None:  # the u box rows, (u1, u2) per sample, at the barrier edges
        lbg = np.concatenate([lbg, np.tile(b.u_lo, n)])
        ubg = np.concatenate([ubg, np.tile(b.u_hi, n)])
    recorder.iterates = []
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, p=p)
    interrupts.check()  # Ctrl-C inside IPOPT makes it return as a failed solve
    stats = solver.stats()
    xs = np.asarray(sol["x"]).ravel()
    if not np.all(np.isfinite(xs)):
        raise PlanningError(f"direct: IPOPT returned non-finite values ({stats['return_status']})")
    z = xs[: 8 * (n + 1)].reshape(n + 1, 8)
    w = xs[8 * (n + 1):].reshape(n, 2)
    parts = objective_parts(problem, z, w)
    history = ipopt_history(problem, stats, recorder.iterates, z_init, w_init, parts)
    recorder.iterates = []
    if callback is not None:
        for h in history:
            callback(h)
    status = str(stats["return_status"])
    converged = bool(stats.get("success", False))
    return PlanSolution(
        t=problem.t, z=z, w=w, history=history, converged=converged,
        message=f"IPOPT: {status}", solve_time_s=time.perf_counter() - t0, build_time_s=build,
        compile_time_s=compile_s,
        objective=parts.objective, ergodic_metric=parts.ergodic_metric,
        control_effort=parts.control_effort, barrier=parts.barrier, method="direct",
    )
