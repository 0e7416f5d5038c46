"""A direct method that scales: the Fourier coefficients lifted as NLP variables (``direct``,
``DirectOptions.formulation == "lifted"``; IPOPT + MUMPS).

Decision variables ``Z`` (``8 x (N+1)``), ``W`` (``2 x N``) and ``c`` (``(K+1)^2``); constraints

    Z_{i+1} - F(Z_i, W_i) = 0                       (multiple shooting, 8 N rows)
    c - sum_i w_i F_k(X_i, Y_i) = 0                 ((K+1)^2 rows: c is a sum of per-sample terms)
    u_lo <= u(alpha_i) <= u_hi, i = 1..N            (with ``PlanProblem.u_box``: 2 N rows)

and the objective ``q sum_k Lambda_k (c_k - phi_k)^2 + sum_i dt/2 W_i^T R W_i``, hard bounds on
inputs, rates and the domain at the barrier edges (so the plan has zero barrier and its ``J`` is
PTO's), as :mod:`fishexp.planning.direct`.

Why it scales: in the plain transcription ``E`` couples every pair of samples, its Hessian is
dense ``2(N+1)``-square and CasADi's colouring of it makes the NLP build grow like ``N^3.6``.
Lifted, the Lagrangian Hessian is block diagonal (a ``10 x 10`` block per shooting interval from
the dynamics, a ``2 x 2`` block per sample from ``lam_c . F(X_i, Y_i)``, a diagonal on ``c``); the
only dense part is the ``(K+1)^2 x 2(N+1)`` Jacobian of the ``c`` rows. The derivative functions
(``jac_g``, ``hess_lag`` of ``nlpsol``) are assembled here from mapped per-sample and
per-interval CasADi functions: CasADi's sparsity colouring cannot compress the dense ``c`` rows
(every column meets every row; measured 1 s per Jacobian evaluation at N = 200). Built this way
every piece is ``O(N (K+1)^2)`` to build and evaluate.

Entry points: :func:`solve_lifted` (IPOPT from a given initial guess; by default on long horizons
from PTO's plan, its global search and polish; on short ones from each of PTO's multi-start
candidates, the best kept) and :func:`multi_start` (several initial guesses, the best feasible
kept).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from fishexp import interrupts, parallel
from fishexp.planning.dynamics import horizon, step_functions
from fishexp.planning.guesses import initial_guess
from fishexp.planning.ipopt import ipopt_history, iterate_recorder
from fishexp.planning.options import DirectOptions, PtoOptions
from fishexp.planning.problem import PlanningError, PlanProblem, objective_parts
from fishexp.planning.solution import PlanSolution

_CACHE: dict[tuple[Any, ...], tuple[tuple[Any, Any], float]] = {}
_HESS_CACHE: dict[tuple[Any, ...], Any] = {}


def _max_iter(options: DirectOptions) -> int:
    return int(options.lifted.max_iter or max(500, 10 * options.max_iterations))


def _key(problem: PlanProblem, options: DirectOptions) -> tuple[Any, ...]:
    return (problem.model, problem.inputs, float(problem.dt), int(problem.substeps),
            problem.n_intervals, problem.basis.K, problem.domain, options.lifted,
            _max_iter(options), options.jit, problem.u_box is not None)


def _per_sample(problem: PlanProblem) -> tuple[Any, Any, Any]:
    """SX functions of one sample: the basis ``F (r)``, its weighted Jacobian ``w [dF/dX, dF/dY]``
    (``r x 2``) and the upper triangle ``(h_xx, h_xy, h_yy)`` of ``w * Hess(lam . F)``."""
    import casadi as ca

    K = problem.basis.K
    L1, L2 = problem.domain
    k = np.arange(K + 1, dtype=float)
    ox, oy = ca.DM(np.pi * k / L1), ca.DM(np.pi * k / L2)
    X, Y, wi = ca.SX.sym("X"), ca.SX.sym("Y"), ca.SX.sym("w")
    lam = ca.SX.sym("lam", (K + 1) ** 2)
    hinv = ca.DM(1.0 / np.asarray(problem.basis.h))
    cx, cy = ca.cos(ox * X), ca.cos(oy * Y)
    dcx, dcy = -ox * ca.sin(ox * X), -oy * ca.sin(oy * Y)
    ddcx, ddcy = -(ox**2) * cx, -(oy**2) * cy
    F = ca.vec(ca.mtimes(cx, cy.T) * hinv)
    J = ca.horzcat(ca.vec(ca.mtimes(dcx, cy.T) * hinv), ca.vec(ca.mtimes(cx, dcy.T) * hinv)) * wi
    Lh = ca.reshape(lam, K + 1, K + 1) * hinv  # lam_k / h_k as the (k1, k2) matrix
    hxx = ca.mtimes(ddcx.T, ca.mtimes(Lh, cy))
    hxy = ca.mtimes(dcx.T, ca.mtimes(Lh, dcy))
    hyy = ca.mtimes(cx.T, ca.mtimes(Lh, ddcy))
    fb = ca.Function("lift_basis", [X, Y], [F])
    fj = ca.Function("lift_basis_jac", [X, Y, wi], [J])
    fh = ca.Function("lift_basis_hess", [X, Y, wi, lam], [wi * ca.vertcat(hxx, hxy, hyy)])
    return fb, fj, fh


def _u_rows() -> tuple[Any, Any]:
    """SX functions of one sample's inputs ``(alpha0, alpha_a)``: the u box rows ``u(alpha)``
    (eq. 23) and their Jacobian (column-major ``du_j/dalpha_k``); and, with the rows'
    multipliers ``lam`` (2), the upper triangle of ``Hess(lam . u)``."""
    import casadi as ca

    from fishexp.model import alpha_to_u

    a = ca.SX.sym("a", 2)
    lam = ca.SX.sym("lam", 2)
    u = ca.vertcat(*alpha_to_u(a[0], a[1]))
    H = ca.hessian(ca.dot(lam, u), a)[0]
    return (ca.Function("lift_u_rows", [a], [u, ca.vec(ca.jacobian(u, a))]),
            ca.Function("lift_u_hess", [a, lam], [ca.vertcat(H[0, 0], H[0, 1], H[1, 1])]))


def _dynamics_hessian(problem: PlanProblem, F_sym: Any) -> Any:
    """``(z, w, lam) -> Hessian of lam . F(z, w)`` w.r.t. ``(z, w)`` (10 x 10), cached per shape."""
    key = (problem.model, problem.inputs, float(problem.dt), int(problem.substeps))
    if key not in _HESS_CACHE:
        import casadi as ca

        z, w, lam = ca.SX.sym("z", 8), ca.SX.sym("w", 2), ca.SX.sym("lam", 8)
        H = ca.hessian(ca.dot(lam, F_sym(z, w)), ca.vertcat(z, w))[0]
        _HESS_CACHE[key] = ca.Function("H", [z, w, lam], [H], ["z", "w", "lam"], ["H"])
    return _HESS_CACHE[key]


def _assemble(nrow: int, ncol: int, rows: np.ndarray, cols: np.ndarray, vals: Any) -> Any:
    """Sparse MX ``(nrow, ncol)`` with entry ``(rows[j], cols[j])`` += ``vals[j]`` (duplicates
    summed): one constant sparse product maps the value vector onto the nonzeros."""
    import casadi as ca

    key = cols.astype(np.int64) * nrow + rows.astype(np.int64)
    uniq, inv = np.unique(key, return_inverse=True)  # column-major order = CasADi's nonzeros
    sp = ca.Sparsity.triplet(nrow, ncol, (uniq % nrow).tolist(), (uniq // nrow).tolist())
    S = ca.DM(ca.Sparsity.triplet(len(uniq), len(key), inv.tolist(), list(range(len(key)))), 1.0)
    return ca.MX(sp, ca.mtimes(S, vals))


def build(problem: PlanProblem, options: DirectOptions) -> tuple[tuple[Any, Any], float]:
    """``(IPOPT solver, iterate recorder)`` of the lifted NLP (cached per problem shape) and its
    build time (0 when cached). Parameters ``p = [phi (column-major), q, R (column-major)]``."""
    key = _key(problem, options)
    if key in _CACHE:
        return _CACHE[key][0], 0.0
    t0 = time.perf_counter()
    solver = _build(problem, options)
    _CACHE[key] = (solver, time.perf_counter() - t0)
    return solver, _CACHE[key][1]


def nlp_expressions(problem: PlanProblem, options: DirectOptions) -> dict[str, Any]:
    """The lifted NLP as MX expressions: symbols ``x``, ``p``, ``lam_f``, ``lam_g``; objective
    ``f``, constraints ``g``, and the hand-assembled ``jac_g`` (``dg/dx``) and ``hess_lag``
    (upper triangle of the Hessian of ``lam_f f + lam_g . g``)."""
    import casadi as ca

    from fishexp.ergodic import trapezoid_weights

    n, basis, lo = problem.n_intervals, problem.basis, options.lifted
    r = (basis.K + 1) ** 2
    step, _ = step_functions(problem.model, problem.inputs, problem.dt, problem.substeps, options.jit)
    nz, nw = 8 * (n + 1), 2 * n
    nu = 2 * n if problem.u_box is not None else 0  # u(alpha) rows of samples 1..N
    nx, ng = nz + nw + r, 8 * n + r + nu
    x = ca.MX.sym("x", nx)
    p = ca.MX.sym("p", r + 5)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
    Z = ca.reshape(x[:nz], 8, n + 1)
    W = ca.reshape(x[nz:nz + nw], 2, n)
    c = x[nz + nw:]
    phi, q, R = p[:r], p[r], ca.reshape(p[r + 1:], 2, 2)
    wts = ca.DM(np.asarray(trapezoid_weights(n + 1, 1.0), dtype=float))
    fb, fj, fh = _per_sample(problem)
    Xr, Yr = Z[3, :], Z[4, :]
    lam_diag = ca.DM(np.asarray(basis.lam).ravel(order="F"))

    # ---- objective, constraints
    gaps = step.F_sym.map(n)(Z[:, :-1], W) - Z[:, 1:]
    g = ca.vertcat(ca.vec(gaps), c - ca.mtimes(fb.map(n + 1)(Xr, Yr), wts))
    if nu:
        fu, fuh = _u_rows()
        U, Ju = fu.map(n)(Z[6:8, 1:])
        Hu = fuh.map(n)(Z[6:8, 1:], ca.reshape(lam_g[8 * n + r:], 2, n))
        g = ca.vertcat(g, ca.vec(U))
    dc = c - phi
    f = q * ca.sum1(lam_diag * dc * dc) + 0.5 * problem.dt * ca.sum1(ca.sum2(W * ca.mtimes(R, W)))

    # ---- Jacobian of g: dynamics blocks A, B, -I; the c rows; the identity on c
    _, A, B = step.FJ.map(n)(Z[:, :-1], W)  # (8, 8N), (8, 2N); compiled with jit
    ii = np.arange(n)
    a_, b_ = np.meshgrid(np.arange(8), np.arange(8), indexing="ij")  # A[a, 8i + b]
    rows_A = 8 * ii[None, None, :] + a_[:, :, None]
    cols_A = 8 * ii[None, None, :] + b_[:, :, None]
    # CasADi's (8, 8N) matrix: vec is column-major, column 8i+b, row a -> entry a + 8 (8i+b).
    order_A = a_[:, :, None] + 8 * (8 * ii[None, None, :] + b_[:, :, None])
    aB, jB = np.meshgrid(np.arange(8), np.arange(2), indexing="ij")
    rows_B = 8 * ii[None, None, :] + aB[:, :, None]
    cols_B = nz + 2 * ii[None, None, :] + jB[:, :, None]
    order_B = aB[:, :, None] + 8 * (2 * ii[None, None, :] + jB[:, :, None])
    rows_I = (8 * ii[:, None] + np.arange(8)[None, :]).ravel()
    cols_I = (8 * (ii[:, None] + 1) + np.arange(8)[None, :]).ravel()
    Jc = fj.map(n + 1)(Xr, Yr, wts.T)  # (r, 2(N+1)): columns X0, Y0, X1, ...
    kk, ss = np.meshgrid(np.arange(r), np.arange(2 * (n + 1)), indexing="ij")
    rows_c, cols_c, order_c = 8 * n + kk, 8 * (ss // 2) + 3 + (ss % 2), kk + r * ss
    rows_cc, cols_cc = 8 * n + np.arange(r), nz + nw + np.arange(r)
    vA, vB, vJ = ca.vec(A), ca.vec(B), ca.vec(Jc)
    vals = ca.vertcat(vA[order_A.ravel().tolist()], vB[order_B.ravel().tolist()],
                      -ca.DM.ones(rows_I.size), -vJ[order_c.ravel().tolist()], ca.DM.ones(r))
    rows = np.concatenate([rows_A.ravel(), rows_B.ravel(), rows_I, rows_c.ravel(), rows_cc])
    cols = np.concatenate([cols_A.ravel(), cols_B.ravel(), cols_I, cols_c.ravel(), cols_cc])
    if nu:  # Ju (4, N): column-major 2x2 per sample, entry (j, k) at 2 k + j
        jj_, kk_ = np.meshgrid(np.arange(2), np.arange(2), indexing="ij")
        rows_u = 8 * n + r + 2 * ii[None, None, :] + jj_[:, :, None]
        cols_u = 8 * (ii[None, None, :] + 1) + 6 + kk_[:, :, None]
        order_u = (2 * kk_ + jj_)[:, :, None] + 4 * ii[None, None, :]
        vals = ca.vertcat(vals, ca.vec(Ju)[order_u.ravel().tolist()])
        rows = np.concatenate([rows, rows_u.ravel()])
        cols = np.concatenate([cols, cols_u.ravel()])
    jac = _assemble(ng, nx, rows, cols, vals)

    # ---- Hessian of the Lagrangian (upper triangle)
    lam_c = lam_g[8 * n:8 * n + r]
    Hd = _dynamics_hessian(problem, step.F_sym).map(n)(Z[:, :-1], W, ca.reshape(lam_g[:8 * n], 8, n))
    idx = np.empty((n, 10), dtype=np.int64)  # (10, 10N) blocks in the order (z_i, w_i)
    idx[:, :8] = 8 * ii[:, None] + np.arange(8)[None, :]
    idx[:, 8:] = nz + 2 * ii[:, None] + np.arange(2)[None, :]
    u, v = np.triu_indices(10)
    rows_H, cols_H = idx[:, u], idx[:, v]  # (n, 55)
    sw = rows_H > cols_H  # w_i indices exceed z_i's: keep row <= col
    rows_H, cols_H = np.where(sw, cols_H, rows_H), np.where(sw, rows_H, cols_H)
    order_H = u[None, :] + 10 * (10 * ii[:, None] + v[None, :])
    Hc = fh.map(n + 1)(Xr, Yr, wts.T, lam_c)  # (3, N+1); the c rows enter with a minus sign
    jj = np.arange(n + 1)
    rows_h = np.stack([8 * jj + 3, 8 * jj + 3, 8 * jj + 4], 0)
    cols_h = np.stack([8 * jj + 3, 8 * jj + 4, 8 * jj + 4], 0)
    order_h = np.arange(3)[:, None] + 3 * jj[None, :]
    rows_W = np.stack([nz + 2 * ii, nz + 2 * ii, nz + 2 * ii + 1], 0)
    cols_W = np.stack([nz + 2 * ii, nz + 2 * ii + 1, nz + 2 * ii + 1], 0)
    Rs = 0.5 * (R + R.T) * problem.dt
    rvals = ca.vertcat(Rs[0, 0], Rs[0, 1], Rs[1, 1])
    vHd, vHc = ca.vec(Hd), ca.vec(Hc)
    gn = 0.0 if lo.gauss_newton else 1.0
    hvals = ca.vertcat(gn * vHd[order_H.ravel().tolist()], -gn * vHc[order_h.ravel().tolist()],
                       lam_f * ca.vec(ca.repmat(rvals, 1, n).T), lam_f * 2.0 * q * lam_diag)
    hrows = np.concatenate([rows_H.ravel(), rows_h.ravel(), rows_W.ravel(), cols_cc])
    hcols = np.concatenate([cols_H.ravel(), cols_h.ravel(), cols_W.ravel(), cols_cc])
    if nu:  # Hess(lam_u . u(alpha_i)) on (p1, p2) of samples 1..N
        rows_u = np.stack([8 * (ii + 1) + 6, 8 * (ii + 1) + 6, 8 * (ii + 1) + 7], 0)
        cols_u = np.stack([8 * (ii + 1) + 6, 8 * (ii + 1) + 7, 8 * (ii + 1) + 7], 0)
        order_u = np.arange(3)[:, None] + 3 * ii[None, :]
        hvals = ca.vertcat(hvals, gn * ca.vec(Hu)[order_u.ravel().tolist()])
        hrows = np.concatenate([hrows, rows_u.ravel()])
        hcols = np.concatenate([hcols, cols_u.ravel()])
    hess = _assemble(nx, nx, hrows, hcols, hvals)
    return {"x": x, "p": p, "lam_f": lam_f, "lam_g": lam_g, "f": f, "g": g, "jac_g": jac,
            "hess_lag": hess}


def _build(problem: PlanProblem, options: DirectOptions) -> tuple[Any, Any]:
    import casadi as ca

    e = nlp_expressions(problem, options)
    x, p, lam_f, lam_g, lo = e["x"], e["p"], e["lam_f"], e["lam_g"], options.lifted
    jac_g = ca.Function("nlp_jac_g", [x, p], [e["g"], e["jac_g"]], ["x", "p"], ["g", "jac_g_x"])
    hess_lag = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [e["hess_lag"]],
                           ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    recorder = iterate_recorder(x.numel(), e["g"].numel(), p.numel())
    opts = {
        "iteration_callback": recorder, "jac_g": jac_g, "hess_lag": hess_lag,
        "show_eval_warnings": False, "print_time": False,
        "ipopt.print_level": lo.print_level, "ipopt.linear_solver": "mumps",
        "ipopt.tol": lo.tol, "ipopt.acceptable_tol": lo.acceptable_tol,
        "ipopt.acceptable_iter": lo.acceptable_iter, "ipopt.mu_strategy": lo.mu_strategy,
        "ipopt.max_iter": _max_iter(options), "ipopt.max_wall_time": float(lo.max_wall_s),
        "ipopt.sb": "yes",
    }
    return ca.nlpsol("plan_lifted", "ipopt", {"x": x, "p": p, "f": e["f"], "g": e["g"]}, opts), recorder


def _default_start(
    problem: PlanProblem, options: DirectOptions, hz: Any,
    search_callback: Callable[[dict[str, Any]], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any], float]:
    """The user's rates, else on long horizons PTO's own plan (its global search, then its
    polish), else PTO's lowest-J candidate; with PTO's metrics (``start_objective``: PTO's J)
    and compile time.

    Why the polished plan and not the search's winner: IPOPT from it found better plans
    (``fishexp plan --set plan.method=direct``, PTO's time included: mixture.yaml J 0.000931 in
    180 s against 0.000962 in 289 s from the winner; physical.yaml 0.000653 in 85 s against
    0.000713 in 56 s; benchmarks/long-horizon.md)."""
    from fishexp.planning import pto, search

    pto_options = _pto_options(options)
    if options.initial_rates is None and search.use_search(problem, pto_options):
        r = pto.solve_pto(problem, pto_options, search_callback=search_callback)
        found = {**r.info, "start_method": r.method, "start_objective": r.objective,
                 "start_iterations": r.iterations, "start_time_s": r.solve_time_s}
        return r.z, r.w, found, r.compile_time_s
    z, w = initial_guess(problem, options.initial_rates, hz)
    return z, w, {}, 0.0


def solve_lifted(
    problem: PlanProblem,
    options: DirectOptions,
    callback: Callable[[dict[str, float]], None] | None = None,
    initial: tuple[np.ndarray, np.ndarray] | None = None,
    search_callback: Callable[[dict[str, Any]], None] | None = None,
) -> PlanSolution:
    """IPOPT on the lifted NLP from ``initial = (z, w)``; by default from :func:`_default_start`,
    or on short horizons (no global search) from each of PTO's multi-start candidates, the best
    dynamically feasible plan kept (``info['direct_starts']``: how many were tried).
    ``search_callback``: the progress of PTO's global search for the default start.
    The plan is scored with the shared objective; ``info`` holds the dynamics' largest gap (a
    plan counts as feasible below 1e-6) and IPOPT's status."""
    if initial is None and options.initial_rates is None:
        from fishexp.planning import guesses, search

        pto_options = _pto_options(options)
        if not search.use_search(problem, pto_options):
            hz, _ = horizon(problem.model, problem.inputs, problem.dt, problem.substeps,
                            problem.n_intervals, options.jit)
            k = options.starts or pto_options.n_starts(problem.n_intervals)
            found = guesses.starts(problem, None, hz, by_priority=k > 1, limit=k)[:k]
            if len(found) > 1:
                t0 = time.perf_counter()
                best, _ = multi_start(problem, options,
                                      [(str(i), z, w) for i, (z, w) in enumerate(found)],
                                      workers=parallel.workers(options.workers))
                best = replace(best, solve_time_s=time.perf_counter() - t0,
                               info={**best.info, "direct_starts": len(found)})
                if callback is not None:
                    for h in best.history:
                        callback(h)
                return best
    return _solve_one(problem, options, callback, initial, search_callback)


def _pto_options(options: DirectOptions) -> PtoOptions:
    """PTO's options for the starts that direct borrows (its search, its candidate count)."""
    return PtoOptions(descent="newton", max_iterations=options.max_iterations,
                      tolerance=options.tolerance, starts=options.starts, jit=options.jit,
                      workers=options.workers)


def _solve_one(
    problem: PlanProblem,
    options: DirectOptions,
    callback: Callable[[dict[str, float]], None] | None,
    initial: tuple[np.ndarray, np.ndarray] | None,
    search_callback: Callable[[dict[str, Any]], None] | None = None,
) -> PlanSolution:
    """One IPOPT solve from ``initial`` (default: :func:`_default_start`)."""
    n = problem.n_intervals
    (solver, recorder), build_s = build(problem, options)
    hz, compile_s = horizon(problem.model, problem.inputs, problem.dt, problem.substeps, n, options.jit)
    t0 = time.perf_counter()
    info: dict[str, Any] = {"direct_formulation": "lifted"}
    if initial is None:
        z_init, w_init, found, start_compile_s = _default_start(problem, options, hz, search_callback)
        info.update(found)
        compile_s += start_compile_s
    else:
        z_init, w_init = (np.asarray(a, float) for a in initial)
    b = problem.bounds
    zlo = np.full((n + 1, 8), -np.inf)
    zhi = np.full((n + 1, 8), np.inf)
    zlo[:, b.z_index], zhi[:, b.z_index] = b.z_lo, b.z_hi
    zlo[0], zhi[0] = problem.z0, problem.z0
    z_init = np.clip(z_init, zlo, zhi)  # the warm start inside the bounds IPOPT enforces
    w_init = np.clip(w_init, b.w_lo, b.w_hi)
    r = (problem.basis.K + 1) ** 2
    lbx = np.concatenate([zlo.ravel(), np.broadcast_to(b.w_lo, (n, 2)).ravel(), np.full(r, -np.inf)])
    ubx = np.concatenate([zhi.ravel(), np.broadcast_to(b.w_hi, (n, 2)).ravel(), np.full(r, np.inf)])
    c_init = problem.basis.coefficients(z_init[:, 3], z_init[:, 4], problem.dt).ravel(order="F")
    x0 = np.concatenate([z_init.ravel(), w_init.ravel(), c_init])
    p = np.concatenate([problem.phi.ravel(order="F"), [problem.ergodic_weight],
                        problem.control_weight.ravel(order="F")])
    lbg, ubg = np.zeros(8 * n + r), np.zeros(8 * n + r)
    if b.u_lo is not None and b.u_hi is not None:  # the u box rows at the barrier edges
        lbg = np.concatenate([lbg, np.tile(b.u_lo, n)])
        ubg = np.concatenate([ubg, np.tile(b.u_hi, n)])
    recorder.iterates = []
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, p=p)
    interrupts.check()  # Ctrl-C inside IPOPT makes it return as a failed solve
    iterates, recorder.iterates = recorder.iterates, []
    stats = solver.stats()
    xs = np.asarray(sol["x"]).ravel()
    if not np.all(np.isfinite(xs)):
        raise PlanningError(f"lifted: IPOPT returned non-finite values ({stats['return_status']})")
    z = xs[: 8 * (n + 1)].reshape(n + 1, 8)
    w = xs[8 * (n + 1): 8 * (n + 1) + 2 * n].reshape(n, 2)
    parts = objective_parts(problem, z, w)
    history = ipopt_history(problem, stats, iterates, z_init, w_init, parts)
    if callback is not None:
        for h in history:
            callback(h)
    status = str(stats["return_status"])
    gap = float(np.max(np.abs(np.asarray(sol["g"]).ravel()[: 8 * n]), initial=0.0))
    info.update(max_gap=gap, ipopt_status=status)
    return PlanSolution(
        t=problem.t, z=z, w=w, history=history,
        converged=bool(stats.get("success", False)) and gap < 1e-6,
        message=f"IPOPT (lifted): {status}, max gap {gap:.2g}",
        solve_time_s=time.perf_counter() - t0, build_time_s=build_s, compile_time_s=compile_s,
        objective=parts.objective, ergodic_metric=parts.ergodic_metric,
        control_effort=parts.control_effort, barrier=parts.barrier, method="direct", info=info,
    )


def multi_start(
    problem: PlanProblem,
    options: DirectOptions,
    guesses: Sequence[tuple[str, np.ndarray, np.ndarray]],
    log: Callable[[str], None] | None = None,
    workers: int = 1,
) -> tuple[PlanSolution, list[dict[str, Any]]]:
    """IPOPT from each named guess ``(name, z, w)``, on ``workers`` processes
    (:mod:`fishexp.planning.parallel`); the best dynamically feasible result (max gap below
    1e-6, whatever IPOPT's status) and one record per start (``log``: a line per start, as it
    ends on one process, after all on several)."""

    def say(name: str, r: PlanSolution) -> None:
        if log is not None:
            log(f"  lifted start {name}: J {r.objective:.6g} ({r.iterations} it, "
                f"{r.solve_time_s:.1f} s, {r.message})")

    def one(guess: tuple[str, np.ndarray, np.ndarray]) -> PlanSolution | str:
        try:
            r = _solve_one(problem, options, None, guess[1:])
        except PlanningError as exc:
            return str(exc)
        if workers <= 1:
            say(guess[0], r)
        return r

    best: PlanSolution | None = None
    records: list[dict[str, Any]] = []
    for (name, _, _), r in zip(guesses, parallel.map_ordered(one, guesses, workers), strict=True):
        if isinstance(r, str):
            records.append({"guess": name, "error": r})
            continue
        gap = float(r.info.get("max_gap", np.inf))
        records.append({"guess": name, "objective": r.objective, "E": r.ergodic_metric,
                        "converged": r.converged, "solve_s": r.solve_time_s,
                        "iterations": r.iterations, "message": r.message, "max_gap": gap})
        if workers > 1:
            say(name, r)
        if gap < 1e-6 and (best is None or r.objective < best.objective):
            best = r
    if best is None:
        raise PlanningError("lifted multi-start: no start returned a dynamically feasible plan")
    return best, records
