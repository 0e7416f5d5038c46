"""Projection-based trajectory optimisation (Miller & Murphey), discrete time (SPEC §4 ``pto``).

Each iterate ``(z, w)`` is a feasible trajectory of ``z_{i+1} = F(z_i, w_i)``. One iteration:

1. linearise ``A_i = dF/dz``, ``B_i = dF/dw`` (exact CasADi Jacobians, one mapped call);
2. LQR gains ``K_i`` along the iterate define the projection operator
   ``w_i = mu_i + K_i (alpha_i - z_i)``, ``z_{i+1} = F(z_i, w_i)``, with the rate saturated so
   that inputs and rates stay inside their (barrier-edge) boxes;
3. descent direction ``zeta = (dz, dw)`` minimising ``DJ . zeta + 1/2 <zeta, zeta>`` subject to
   ``dz_{i+1} = A_i dz_i + B_i dw_i``, ``dz_0 = 0``, with the metric either ``riccati`` (the
   paper's ``Q = I``, ``R``; :mod:`fishexp.planning.lq`) or ``newton`` (the exact ergodic
   Gauss-Newton Hessian, condensed over the horizon: :mod:`fishexp.planning.condensing`, plus an
   adaptive Levenberg-Marquardt term, with hard bounds through :mod:`fishexp.planning.qp`);
4. Armijo backtracking on ``gamma`` (expanding past 1 while ``J`` keeps decreasing), each
   trial curve ``(z, w) + gamma zeta`` mapped back onto the dynamics by the projection.

Without a user guess, ``newton`` starts from the candidate guesses of
:mod:`fishexp.planning.guesses` and keeps the best after a few iterations (successive halving);
the candidates of a round, and of a search stage, run on the machine's cores
(:mod:`fishexp.planning.parallel`, ``PtoOptions.workers``), with the same plan as on one.

Long horizons (hooks, each in a module of its own): from ``StructuredOptions.min_n`` intervals
the Newton direction is the ``O(N)`` one of :mod:`fishexp.planning.structured` (no condensed
matrices, no QP); from ``SearchOptions.min_n`` the starts are the finalists of the global
search of :mod:`fishexp.planning.search` (each polished, the lowest kept), whose iterations
count against the budget. ``riccati`` uses the scaled metric of
:mod:`fishexp.planning.firstorder` unless ``RiccatiOptions.metric == "paper"``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from fishexp import interrupts, parallel
from fishexp.planning import coarse, extrapolation, firstorder, guesses, halving, search, structured
from fishexp.planning.condensing import newton_system
from fishexp.planning.dynamics import horizon, lqr_gains
from fishexp.planning.lq import projection_weights, riccati_direction
from fishexp.planning.options import PtoOptions
from fishexp.planning.problem import (
    Derivatives,
    ObjectiveParts,
    PlanningError,
    PlanProblem,
    check_finite,
    derivatives,
    domain_excess,
    objective_parts,
)
from fishexp.planning.qp import constrained_direction, pd_solve
from fishexp.planning.solution import PlanSolution

Callback = Callable[[dict[str, float]], None]
Trial = tuple[np.ndarray, np.ndarray, ObjectiveParts]  # a trial plan (z, w) and its J's terms


def _record(it: int, parts: ObjectiveParts, step: float, dder: float) -> dict[str, float]:
    return {
        "iteration": it,
        "objective": parts.objective,
        "ergodic_metric": parts.ergodic_metric,
        "control_effort": parts.control_effort,
        "step": step,
        "dir_derivative": dder,
    }


class _Context:
    """What every run of one problem shares: dynamics, weights, limits."""

    def __init__(self, problem: PlanProblem, options: PtoOptions) -> None:
        self.problem, self.options = problem, options
        n = self.n = problem.n_intervals
        self.hz, self.compile_time_s = horizon(
            problem.model, problem.inputs, problem.dt, problem.substeps, n, options.jit)
        dt = problem.dt
        self.Rd = dt * problem.control_weight
        qp, rp = projection_weights(problem, options)
        self.Qp, self.Rp = dt * np.diag(qp), dt * np.diag(rp)
        self.Qd = dt * np.eye(8)  # paper metric: Q = I on the state
        # Levenberg-Marquardt shape (box-normalised inputs and rates).
        self.lm_shape_p = (problem.box.hi - problem.box.lo) ** -2.0
        self.lm_shape_w = (problem.box.rate_hi - problem.box.rate_lo) ** -2.0
        bnd = problem.bounds
        ni = 2 if problem.domain_barrier else 0  # input entries follow X, Y in the bounds
        self.limits = np.concatenate([bnd.z_lo[ni:], bnd.z_hi[ni:], bnd.w_lo, bnd.w_hi])
        self.newton = options.descent == "newton"
        self.scaled = not self.newton and options.riccati.metric == "scaled"
        self.structured = self.newton and n >= options.structured.min_n
        if self.structured or self.scaled:  # their Riccati sweeps, compiled once per machine
            self.compile_time_s += structured.prepare(n, options.jit)

    @property
    def saturates(self) -> bool:
        """Whether the projection saturates inputs and rates (else only the barrier holds them)."""
        return self.newton or (self.scaled and self.options.riccati.saturate)

    def project(self, alpha: np.ndarray, mu: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # The paper's metric ignores the bounds, so its steps cross them by a lot and a
        # saturated projection would no longer follow the direction: barrier only there.
        return self.hz.project(self.problem.z0, alpha, mu, K, self.limits if self.saturates else None)

    def trial(self, alpha: np.ndarray, mu: np.ndarray, K: np.ndarray) -> Trial | None:
        """The projected plan of ``(alpha, mu)`` and its objective terms; ``None`` when it is not
        finite (a diverged trial step: the line search and the pattern moves reject it)."""
        z, w = self.project(alpha, mu, K)
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(w))):
            return None
        parts = objective_parts(self.problem, z, w)
        return (z, w, parts) if np.isfinite(parts.objective) else None


class _Run:
    """One PTO descent from one initial guess, advanced an iteration at a time."""

    def __init__(self, ctx: _Context, z: np.ndarray, w: np.ndarray) -> None:
        self.ctx = ctx
        self.z, self.w = z, w
        self.parts = objective_parts(ctx.problem, z, w)
        self.history = [_record(0, self.parts, 0.0, float("nan"))]
        self.lm = ctx.options.lm_initial
        self.sigma = 1.0  # scale of the scaled riccati metric, adapted every step
        self.done: str | None = None  # stopping message once finished
        self.converged = False
        self.error: PlanningError | None = None
        self.retries = 0  # consecutive line-search failures (newton: LM raised each time)
        self.anchor = (z, w, 1)  # the plan and history length of the last pattern move
        self.gains: np.ndarray | None = None  # the last iteration's LQR gains

    @property
    def objective(self) -> float:
        return self.parts.objective

    def state(self) -> dict[str, Any]:
        """Everything but the shared context: what a forked worker sends back."""
        return {k: v for k, v in vars(self).items() if k != "ctx"}

    def advanced(self, iterations: int) -> dict[str, Any]:
        """:meth:`state` after up to ``iterations`` more iterations (within the budget)."""
        for _ in range(min(iterations, self.ctx.options.max_iterations - len(self.history) + 1)):
            self.iterate()
        return self.state()

    def polish(self, budget: int, after_each: Callable[[], None] | None = None) -> None:
        """Iterate until done or ``budget`` iterations in the history (a Levenberg-Marquardt
        retry adds none): the rule of every polish, the winner's and the finalists'."""
        while self.done is None and len(self.history) <= budget:
            self.iterate()
            if after_each is not None:
                after_each()

    def _finish(self, converged: bool, message: str) -> None:
        self.converged, self.done = converged, message

    def _newton(
        self, A: np.ndarray, B: np.ndarray, K: np.ndarray, d: Derivatives
    ) -> tuple[np.ndarray, np.ndarray, float]:
        ctx, opts, n = self.ctx, self.ctx.options, self.ctx.n
        if d.hess_gn is None or d.hess_blocks is None:
            raise PlanningError("pto: the newton descent needs the ergodic Hessian")
        check_finite("pto ergodic Hessian", d.hess_gn, d.hess_blocks)
        # Positive definite by construction: the LM term goes straight into the system.
        lm_z = np.zeros(8)
        lm_z[6:8] = self.lm * ctx.lm_shape_p
        if ctx.structured:  # Hook (structured.py): O(N) Riccati + Woodbury, barrier bounds
            return structured.newton_direction(A, B, d, ctx.Rd, lm_z, self.lm * ctx.lm_shape_w,
                                               opts.structured, opts.jit)
        M, g, Sm, Tm = newton_system(A, B, K, d, ctx.Rd, lm_z, self.lm * ctx.lm_shape_w,
                                     opts.condensing, opts.sweep_min_n)
        dv = None
        if 2 * n <= opts.qp_max_variables:
            dv = constrained_direction(ctx.problem, opts, self.z, self.w, M, g, Sm, Tm)
        if dv is None:
            dv = pd_solve(M, -g)
        pred = -float(g @ dv + 0.5 * dv @ M @ dv)
        return (Sm @ dv).reshape(n + 1, 8), (Tm @ dv).reshape(n, 2), pred

    def iterate(self) -> None:
        """One PTO iteration (no-op once finished); failures end the run with ``error``."""
        if self.done is not None:
            return
        try:
            # Overflow in a diverging iterate is caught by the finiteness checks (a PlanningError
            # naming the stage), not printed as numpy warnings.
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                self._iterate()
                if extrapolation.move_run(self):  # Hook (extrapolation.py): a pattern move
                    h = self.history[-1]  # (not an iteration: the last record takes its values)
                    self.history[-1] = _record(int(h["iteration"]), self.parts, h["step"],
                                               h["dir_derivative"])
        except PlanningError as e:
            self.error = e
            self._finish(False, str(e))
        interrupts.check()  # Ctrl-C inside a QP solve makes it return as a failed solve

    def _line_search(
        self, dz: np.ndarray, dw: np.ndarray, dder: float, K: np.ndarray
    ) -> tuple[float, Trial | None]:
        """Armijo backtracking, then (newton, full step accepted) an expanding search: along
        directions of negative or small curvature the PD model under-steps."""
        ctx, opts = self.ctx, self.ctx.options
        z, w, parts = self.z, self.w, self.parts
        gamma, accepted = 1.0, None
        for _ in range(opts.max_backtracks):
            t = ctx.trial(z + gamma * dz, w + gamma * dw, K)
            if t is not None and t[2].objective <= parts.objective + opts.armijo_slope * gamma * dder:
                accepted = t
                break
            gamma *= opts.armijo_shrink
        if accepted is not None and gamma >= 0.999 and (ctx.newton or ctx.scaled):
            for _ in range(opts.expand):
                t = ctx.trial(z + 2.0 * gamma * dz, w + 2.0 * gamma * dw, K)
                if t is None or not t[2].objective < accepted[2].objective:
                    break
                gamma, accepted = 2.0 * gamma, t
        return gamma, accepted

    def _iterate(self) -> None:
        ctx, problem, opts = self.ctx, self.ctx.problem, self.ctx.options
        z, w, parts = self.z, self.w, self.parts
        it = len(self.history)
        # A search candidate regridded from a diverged coarse roll-out can arrive non-finite:
        # that ends this run (the search ranks it last), it is not a ValueError for the user.
        check_finite("pto trajectory", z, w)
        A, B = ctx.hz.linearize(z, w)
        newton, scaled = ctx.newton, ctx.scaled
        d = derivatives(problem, z, w, hessian=newton or scaled)
        check_finite("pto linearisation", A, B, d.gz, d.gw)
        K = self.gains = lqr_gains(A, B, ctx.Qp, ctx.Rp, opts.jit)
        if newton:
            dz, dw, pred = self._newton(A, B, K, d)
        elif scaled:  # Hook (firstorder.py): the Riccati metric scaled to the problem
            dz, dw, pred = firstorder.direction(
                problem, z, A, B, d, self.sigma, opts.riccati, opts.jit)
        else:
            dz, dw = riccati_direction(A, B, d, ctx.Qd, ctx.Rd)
            pred = float("nan")
        check_finite("pto descent direction", dz, dw)
        dder = float(np.sum(d.gz * dz) + np.sum(d.gw * dw))
        # (scaled riccati: the tolerance applies to the unit metric, sigma = 1)
        if abs(dder) * (self.sigma if scaled else 1.0) < opts.tolerance:
            self._finish(True, f"|DJ.zeta| = {abs(dder):.3g} < tolerance")
            return
        if dder > 0:
            raise PlanningError(f"pto: not a descent direction (DJ.zeta = {dder:.3g}) at iteration {it}")
        gamma, accepted = self._line_search(dz, dw, dder, K)
        if accepted is None:
            # Near a stationary point rounding alone can defeat Armijo: that is convergence.
            if abs(dder) <= 1e-8 * max(abs(parts.objective), 1e-300):
                self._finish(True, "line search at rounding level")
                return
            if newton and self.retries < opts.lm_retries:
                # Shorter, better-modelled steps: raise the LM weight and try again.
                self.retries += 1
                self.lm = min(max(self.lm * 100.0, 1e-3), opts.lm_max)
                return
            raise PlanningError(
                f"pto: the line search cannot decrease J at iteration {it} "
                f"(J = {parts.objective:.6g}, DJ.zeta = {dder:.3g})"
            )
        if scaled:
            self.sigma = firstorder.update_sigma(
                self.sigma, gamma, parts.objective - accepted[2].objective, pred, opts.riccati)
        if newton:
            # Trust-region bookkeeping on the ratio of actual to predicted decrease.
            rho = (parts.objective - accepted[2].objective) / max(pred, 1e-300)
            if gamma >= 0.999 and rho > 0.75:  # (gamma > 1: expanded)
                self.lm = max(self.lm / 4.0, opts.lm_min)
            elif not (gamma >= 0.999 and rho > 0.25):
                self.lm = min(self.lm * (4.0 if gamma < 0.1 else 2.0), opts.lm_max)
        self.retries = 0
        J_old = parts.objective
        self.z, self.w, self.parts = accepted
        self.history.append(_record(it, self.parts, gamma, dder))
        if gamma >= 0.999 and abs(J_old - self.parts.objective) <= opts.rel_change_tol * abs(J_old):
            self._finish(True, "relative objective change below 1e-10")


def solve_pto(
    problem: PlanProblem, options: PtoOptions, callback: Callback | None = None,
    search_callback: search.SearchCallback | None = None,
) -> PlanSolution:
    """Run PTO on ``problem``; see the module docstring.

    With the ``newton`` metric and no user guess, the descent starts from the candidate guesses
    and keeps the best ones after a few iterations (``options.multi_start``); the returned
    history is that of the winning start. On long horizons the starts are the finalists of the
    global search (:func:`fishexp.planning.search.global_search`), each polished and the lowest
    kept, recorded in ``info``; ``search_callback`` then receives its progress records (each
    stage's start and end, see ``global_search``; the coarse polish's start and end,
    :func:`fishexp.planning.coarse.coarse_polished`; ``event: "polish"`` with the ``finalists``'
    names and ``harmonics`` before their polish, and after a polish of several finalists side
    by side ``event: "polish_done"`` with their ``objectives``, the ``winner`` and ``time_s``).
    """
    from fishexp.planning.blas import single_thread

    dense = not (options.descent == "newton" and problem.n_intervals >= options.structured.min_n)
    if problem.n_intervals > options.single_thread_max_n and dense:  # big dense products: threads
        return _solve_pto(problem, options, callback, search_callback)
    with single_thread():
        return _solve_pto(problem, options, callback, search_callback)


def _solve_pto(problem: PlanProblem, options: PtoOptions, callback: Callback | None,
               search_callback: search.SearchCallback | None) -> PlanSolution:
    t_build = time.perf_counter()
    ctx = _Context(problem, options)
    build_time = time.perf_counter() - t_build

    t0 = time.perf_counter()
    if search.use_search(problem, options):
        # Hook (search.py): coarse-to-fine global search; its finalists are polished with what
        # the stages left of the iteration budget, the lowest kept.
        report = search.global_search(problem, options, _Context, _Run, search_callback)
        best = _best_finalist(ctx, report, search_callback)
        return _polish(ctx, best, callback, t0, build_time, report)
    n_starts = options.n_starts(problem.n_intervals)
    multi = (ctx.newton or ctx.scaled) and options.initial_rates is None and n_starts > 1
    # One start: the lowest-J candidate (as riccati and direct); several: by priority.
    found = guesses.starts(problem, options.initial_rates, ctx.hz, by_priority=multi,
                           limit=n_starts if multi else None)
    if not found:
        raise PlanningError("pto: every initial guess gives a non-finite trajectory")
    check_finite("pto initial guess", *found[0])
    if multi:
        found = found[:n_starts]
        multi = len(found) > 1
    runs = [_Run(ctx, z, w) for z, w in (found if multi else found[:1])]
    if multi:
        # Independent descents, on several cores when there are (halving.py; same numbers).
        rounds = options.riccati.multi_start if ctx.scaled else options.multi_start
        alive = halving.halved(runs, rounds, lambda i, it: runs[i].advanced(it or options.max_iterations),
                               parallel.workers(options.workers))
        runs = [runs[i] for i in alive]
    return _polish(ctx, runs[0], callback, t0, build_time, None)


def _polish_budget(options: PtoOptions, found: search.SearchReport | search.Finalist | None) -> int:
    """The polish's iteration budget: what the search's stages (of the winner, or of one
    finalist) left of ``max_iterations``, at least one."""
    return options.max_iterations if found is None else max(options.max_iterations - found.iterations, 1)


def _polished_state(item: tuple[_Run, int]) -> dict[str, Any]:
    """A finalist polished by :meth:`_Run.polish`, as its :meth:`_Run.state` (for a worker)."""
    run, budget = item
    run.polish(budget)
    return run.state()


def _best_finalist(ctx: _Context, report: search.SearchReport,
                   on_event: search.SearchCallback | None = None) -> _Run:
    """The search's finalist whose polish ends lowest: one finalist is returned as it is (its
    polish reports each iteration live); several are polished here, on several cores when
    there are (each with what its stages left of the budget), and the winner is marked in the
    report. Why several: which finalist polishes best is a lottery that rounding decides
    (SearchOptions.stages)."""
    # Hook (coarse.py): the finalists' descent first on a coarser grid, at a quarter the cost.
    report.finalists, records, secs = coarse.coarse_polished(ctx, report.finalists, _Context, _Run, on_event)
    report.coarse_ranked(records)
    report.compile_time_s += secs
    runs = [_Run(ctx, f.z, f.w) for f in report.finalists]
    names = [f.name for f in report.finalists]
    if on_event is not None:
        on_event({"event": "polish", "finalists": names, "harmonics": ctx.problem.basis.K})
    if len(runs) == 1:
        return runs[0]
    t0 = time.perf_counter()
    budgets = [_polish_budget(ctx.options, f) for f in report.finalists]
    states = parallel.map_ordered(_polished_state, list(zip(runs, budgets, strict=True)),
                                  parallel.workers(ctx.options.workers))
    for r, st, f in zip(runs, states, report.finalists, strict=True):
        vars(r).update(st)
        if r.error is None and not ctx.saturates:
            _into_boxes(ctx, r)  # compared as they will be kept (riccati's plan may cross its box)
        report.polished(f.name, r.objective, len(r.history) - 1,
                        None if r.error is None else str(r.error))
    ok = [i for i, r in enumerate(runs) if r.error is None] or list(range(len(runs)))
    report.winner = min(ok, key=lambda i: (runs[i].objective, i))
    if on_event is not None:
        on_event({"event": "polish_done", "finalists": names, "objectives": [r.objective for r in runs],
                  "winner": names[report.winner], "time_s": time.perf_counter() - t0})
    return runs[report.winner]


def _into_boxes(ctx: _Context, run: _Run) -> None:
    """A descent whose projection does not saturate (riccati) ends with one saturated projection
    of its plan (LQR feedback along it): the barrier alone let inputs cross their box
    (physical.yaml, T = 60 s: alpha_a 1.069 deg against the 1.2 deg bound, 2.3e-3 rad). The last
    history entry then holds the projected plan's values (not an iteration of its own: the
    count stays within ``max_iterations``). Kept only when finite and no further outside the
    domain; a plan already inside its boxes stays as it is."""
    problem = ctx.problem
    box = problem.box
    if box.box_violation(run.z[:, 6:8]) == 0.0 and box.rate_violation(run.w) == 0.0:
        return
    A, B = ctx.hz.linearize(run.z, run.w)
    K = lqr_gains(A, B, ctx.Qp, ctx.Rp, ctx.options.jit)
    z, w = ctx.hz.project(problem.z0, run.z, run.w, K, ctx.limits)
    parts = objective_parts(problem, z, w)
    if not (np.isfinite(parts.objective) and domain_excess(problem, z) <= domain_excess(problem, run.z)):
        return
    run.z, run.w, run.parts = z, w, parts
    last = run.history[-1]
    run.history[-1] = _record(int(last["iteration"]), parts, last["step"], last["dir_derivative"])


def _polish(
    ctx: _Context, run: _Run, callback: Callback | None, t0: float, build_time: float,
    found: search.SearchReport | None,
) -> PlanSolution:
    """Run ``run`` to convergence or to what is left of the budget (the search's stages count
    against it) and package the solution."""
    problem, options = ctx.problem, ctx.options
    budget = _polish_budget(options, found)
    info: dict[str, Any] = {} if found is None else found.metrics()
    reported = 0

    def report() -> None:
        nonlocal reported
        if callback is not None:
            for h in run.history[reported:]:
                callback(h)
        reported = len(run.history)

    report()
    run.polish(budget, report)
    message = run.done or f"maximum iterations ({options.max_iterations}) reached"
    if run.error is None and not ctx.saturates:
        _into_boxes(ctx, run)
    solution = PlanSolution(
        t=problem.t, z=run.z, w=run.w, history=run.history, converged=run.converged,
        message=message, solve_time_s=time.perf_counter() - t0, build_time_s=build_time,
        compile_time_s=ctx.compile_time_s + (found.compile_time_s if found else 0.0),
        objective=run.objective,
        ergodic_metric=run.parts.ergodic_metric, control_effort=run.parts.control_effort,
        barrier=run.parts.barrier, method=f"pto-{options.descent}", info=info,
    )
    if run.error is not None:
        run.error.result = solution
        raise run.error
    return solution
