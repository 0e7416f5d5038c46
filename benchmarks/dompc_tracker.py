"""The fishexp tracking problem written in do-mpc, closed on fishexp's plant.

Same problem as :mod:`fishexp.tracking` (SPEC §5), as close as do-mpc allows:

* model: a do-mpc **discrete** model (CasADi SX) whose update is ``substeps`` RK4 steps over
  ``delta`` of the controller's ``FishModel.rhs(x, alpha0, alpha_a)`` (the simplified model),
  i.e. exactly fishexp's shooting function; do-mpc then transcribes it by multiple shooting
  (no collocation for discrete models), like fishexp;
* hard rate limit: do-mpc's ``rterm`` is only a penalty, so the state is augmented with the
  previously applied input ``pp`` (``pp+ = a``) and ``|a_k - pp_k| <= rate * delta`` is imposed
  by two hard ``set_nl_cons`` rows per stage (``soft_constraint=False``). ``pp_0`` is the input
  applied before the horizon, so the first input is rate-limited too, as in fishexp;
* cost: ``lterm = e_k^T Q e_k + u_k^T R u_k`` (``u = (u1, u2)`` of eq. 43 from alpha) and
  ``mterm = e_N^T Q e_N``, with the reference as a time-varying parameter. That is fishexp's
  ``sum_{k=0}^{N-1} e_{k+1}^T Q e_{k+1} + u_k^T R u_k`` plus the constant ``e_0^T Q e_0``;
* box bounds on ``a``; IPOPT with MUMPS and ``tol = 1e-6`` as fishexp; do-mpc's own warm start
  (the previous solution, unshifted, and its multipliers).

The closed loop mirrors :func:`fishexp.tracking.simulate_closed_loop` (no noise): the plant is
``fishexp.tracking.closed_loop.plant_rhs(scenario)`` (the non-simplified model) integrated by RK4 at
``problem.sim_dt`` under a zero-order hold, and the metrics come from
``fishexp.tracking.track_metrics``.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np


def _quiet_import() -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import do_mpc
    return do_mpc


def version() -> str | None:
    try:
        return str(_quiet_import().__version__)
    except Exception:
        return None


class DoMpcTracker:
    """A do-mpc MPC for a benchmark setup (control problem, options, scenario; alpha inputs)."""

    def __init__(self, setup: Any) -> None:
        import casadi as ca

        from fishexp.model import alpha_to_u, rk4_step

        problem, options = setup.problem, setup.options
        if problem.inputs != "alpha":
            raise ValueError("the do-mpc comparison is written for alpha inputs")
        if problem.control_horizon_steps != problem.horizon_steps:
            raise ValueError("the do-mpc comparison has no control-horizon hold (needs Nc = Np)")
        do_mpc = _quiet_import()
        t0 = time.perf_counter()
        self.setup = setup
        n, delta = problem.horizon_steps, problem.sample_time
        ctrl = problem.controller
        model = do_mpc.model.Model("discrete", "SX")
        x = model.set_variable("_x", "x", shape=(6, 1))
        pp = model.set_variable("_x", "pp", shape=(2, 1))
        a = model.set_variable("_u", "a", shape=(2, 1))
        ref = model.set_variable("_tvp", "ref", shape=(3, 1))

        def f(xx: Any, uu: Any) -> Any:
            return ctrl.rhs(xx, uu[0], uu[1])

        model.set_rhs("x", rk4_step(f, x, a, delta, problem.substeps))
        model.set_rhs("pp", a)
        model.setup()

        Q, R = ca.DM(np.asarray(problem.Q)), ca.DM(np.asarray(problem.R))
        e = x[3:6] - ref
        u1, u2 = alpha_to_u(a[0], a[1])
        uu = ca.vertcat(u1, u2)
        lterm = ca.mtimes([e.T, Q, e]) + ca.mtimes([uu.T, R, uu])
        mterm = ca.mtimes([e.T, Q, e])

        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = n
        mpc.settings.n_robust = 0
        mpc.settings.t_step = delta
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {
            "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
            "ipopt.tol": float(options.tol), "ipopt.linear_solver": "mumps",
            "ipopt.max_iter": int(options.max_iterations),
            "record_time": True,  # so that stats() has t_wall_total (the solver's own time)
        }
        mpc.set_objective(mterm=mterm, lterm=lterm)
        mpc.set_rterm(a=np.zeros((2, 1)))  # no input-change penalty (fishexp has none)
        box = problem.box
        mpc.bounds["lower", "_u", "a"] = np.asarray(box.lo)
        mpc.bounds["upper", "_u", "a"] = np.asarray(box.hi)
        mpc.set_nl_cons("rate_up", a - pp, ub=np.asarray(box.rate_hi) * delta, soft_constraint=False)
        mpc.set_nl_cons("rate_dn", pp - a, ub=-np.asarray(box.rate_lo) * delta, soft_constraint=False)

        self._ref_now = np.zeros((n + 1, 3))
        tvp = mpc.get_tvp_template()

        def tvp_fun(_t: float) -> Any:
            for k in range(n + 1):
                tvp["_tvp", k, "ref"] = self._ref_now[k]
            return tvp

        mpc.set_tvp_fun(tvp_fun)
        mpc.setup()
        self.mpc = mpc
        self.build_time_s = time.perf_counter() - t0

    def reset(self, z0: np.ndarray) -> None:
        mpc = self.mpc
        mpc.reset_history()
        mpc.x0 = np.asarray(z0, dtype=float).reshape(-1, 1)
        mpc.u0 = np.asarray(z0[6:8], dtype=float).reshape(-1, 1)
        mpc.set_initial_guess()

    def step(self, z0: np.ndarray, ref_nodes0: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """One MPC step from ``z0 = [x, p_prev]`` with the reference at nodes ``0..N``."""
        self._ref_now[:] = ref_nodes0
        t0 = time.perf_counter()
        u = self.mpc.make_step(np.asarray(z0, dtype=float).reshape(-1, 1))
        wall = time.perf_counter() - t0
        st = self.mpc.solver_stats
        info = {
            "solve_time_s": wall,
            "solver_wall_s": float(st.get("t_wall_total", math.nan)),
            "iterations": int(st.get("iter_count", -1)),
            "status": str(st.get("return_status", "")),
            "success": bool(st.get("success", False)),
        }
        return np.asarray(u, dtype=float).ravel(), info


def simulate(tracker: DoMpcTracker, reference: Any, duration: float | None = None) -> Any:
    """Closed loop of the do-mpc controller on fishexp's plant; returns a
    :class:`fishexp.tracking.ClosedLoopSolution` (``solver_log`` rows carry both times)."""
    from fishexp.model import alpha_to_u, rk4_step
    from fishexp.tracking import ClosedLoopSolution
    from fishexp.tracking.closed_loop import plant_rhs

    pr, sc = tracker.setup.problem, tracker.setup.scenario
    duration = sc.duration if duration is None else duration
    ratio, h = sc.steps_per_sample(pr.sample_time), sc.sim_dt
    m = round(duration / h)
    n_ctrl = math.ceil(m / ratio)
    f = plant_rhs(sc)
    n_h, delta, box = pr.horizon_steps, pr.sample_time, pr.box

    def rk4(x: np.ndarray, a: np.ndarray) -> np.ndarray:
        return rk4_step(f, x, a, h)

    x = reference.initial_state()
    x[3:6] += np.asarray(sc.initial_offset)
    xs, ps = np.empty((m + 1, 6)), np.empty((m + 1, 2))
    xs[0] = x
    p_prev = np.asarray(reference.p0, dtype=float)
    tracker.reset(np.concatenate([x, p_prev]))
    log: list[dict[str, Any]] = []
    row = 0
    for j in range(n_ctrl):
        tj = j * delta
        ref_nodes = reference.pose(tj + delta * np.arange(0, n_h + 1))
        p, info = tracker.step(np.concatenate([x, p_prev]), ref_nodes)
        # As fishexp's NMPC._project: remove tolerance-level violations only.
        lo = np.maximum(box.lo, p_prev + box.rate_lo * delta)
        hi = np.minimum(box.hi, p_prev + box.rate_hi * delta)
        if not np.all(np.isfinite(p)):
            p, info["success"] = p_prev.copy(), False
        p = np.clip(p, lo, np.maximum(lo, hi))
        log.append({"step": j, "t": tj, "cost": math.nan, **info})
        for _ in range(min(ratio, m - row)):
            x = rk4(x, p)
            ps[row] = p
            row += 1
            xs[row] = x
        p_prev = p
    ps[m] = ps[m - 1] if m > 0 else p_prev
    t = h * np.arange(m + 1)
    ref = reference.pose(t)
    u1, u2 = alpha_to_u(ps[:, 0], ps[:, 1])
    return ClosedLoopSolution(
        t=t, x=xs, p=ps, alpha0=ps[:, 0].copy(), alpha_a=ps[:, 1].copy(), u1=np.asarray(u1),
        u2=np.asarray(u2), ref=ref, err=xs[:, 3:6] - ref, solver_log=log, inputs="alpha",
        sample_time=delta, build_time_s=tracker.build_time_s,
    )
