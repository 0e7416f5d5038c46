"""SPEC §7 ``track.*`` metrics of a closed-loop run."""

from __future__ import annotations

from typing import Any

import numpy as np

from fishexp.tracking.closed_loop import ClosedLoopSolution
from fishexp.tracking.problem import ControlProblem

#: Position error threshold of ``settle_time`` (m): 2 cm, a third of a body length of the
#: physical fish (L = 8 cm tail, ~0.2 m body) and well above the noise-free steady error.
SETTLE_THRESHOLD_M = 0.02


def _rates(result: ClosedLoopSolution) -> np.ndarray:
    """Input changes between consecutive control periods divided by ``delta``."""
    step = max(1, round(result.sample_time / (result.t[1] - result.t[0]))) if result.t.size > 1 else 1
    held = result.p[:-1:step]
    return np.diff(held, axis=0) / result.sample_time


def _max_alpha_rate(result: ClosedLoopSolution) -> float:
    """Largest implied alpha rate (rad/s) between consecutive control periods, whatever the
    parametrisation (eq. 44 allows pi/2)."""
    if result.t.size < 2:
        return 0.0
    step = max(1, round(result.sample_time / (result.t[1] - result.t[0])))
    a = np.stack([result.alpha0[:-1:step], result.alpha_a[:-1:step]], axis=1)
    return float(np.abs(np.diff(a, axis=0)).max(initial=0.0) / result.sample_time)


def track_metrics(
    problem: ControlProblem, result: ClosedLoopSolution, basis: Any = None, phi: Any = None,
    score_until: float | None = None,
) -> dict[str, Any]:
    """SPEC §7 ``track.*`` metrics of a closed-loop run.

    ``settle_time``: the first time after which the position error stays below
    :data:`SETTLE_THRESHOLD_M` until the end (``0.0`` if always below, ``None`` if never).
    ``ergodic_metric`` is computed only when ``basis`` (an ``ErgodicBasis``) is given, with ``phi``
    the PDF coefficients ``phi_k`` it expects; otherwise it is ``None``.
    Violations are measured on the applied (written) inputs over every row (a bound broken after
    ``T`` is broken); the effort, as the error metrics and ``ergodic_metric``, over ``[0, T]``.

    ``score_until`` (the plan's ``T``, SPEC §5): the error metrics (RMSE, late RMSE over the
    second half of ``[0, T]``, final and max error, settle time), the control effort and the
    closed-loop ergodic metric use the rows with ``t <= score_until`` only; ``None``: every row.
    ``max_alpha_rate`` (rad/s) is the largest implied ``|d alpha0/dt|, |d alpha_a/dt|`` between
    consecutive control periods;
    ``max_u_box_violation`` (with ``problem.u_box``) the largest excess of ``u(alpha)`` over it.
    With an estimator, ``estimator_time_median_s`` / ``_max_s`` time its update and
    ``step_time_median_s`` the solver call plus the update.
    """
    t = result.t
    e = result.err
    keep = np.ones(t.size, dtype=bool)
    if score_until is not None:
        keep = t <= score_until + 1e-9 * max(1.0, abs(score_until))
        t, e = t[keep], e[keep]
    pos = np.hypot(e[:, 0], e[:, 1])
    late = t >= t[-1] / 2
    above = np.nonzero(pos >= SETTLE_THRESHOLD_M)[0]
    if above.size == 0:
        settle: float | None = 0.0
    elif above[-1] == t.size - 1:
        settle = None
    else:
        settle = float(t[above[-1] + 1])
    times = np.array([r["solve_time_s"] for r in result.solver_log], dtype=float)
    rates = _rates(result)
    u = np.stack([result.u1, result.u2], axis=1)
    Rm = np.asarray(problem.R)
    stage = np.einsum("ij,jk,ik->i", u, Rm, u)
    dt = np.diff(result.t)
    n_kept = int(np.count_nonzero(keep))  # the rows of [0, T] (a prefix: t is increasing)
    effort = float(np.sum(stage[: n_kept - 1] * dt[: n_kept - 1]))  # rows held over [t_i, t_{i+1})
    metrics: dict[str, Any] = {
        "rmse_position": float(np.sqrt(np.mean(pos**2))),
        "rmse_position_late": float(np.sqrt(np.mean(pos[late] ** 2))),
        "rmse_heading": float(np.sqrt(np.mean(e[:, 2] ** 2))),
        "final_position_error": float(pos[-1]),
        "max_position_error": float(pos.max()),
        "settle_time": settle,
        "solve_time_median_s": float(np.median(times)) if times.size else None,
        "solve_time_p95_s": float(np.percentile(times, 95)) if times.size else None,
        "solve_time_max_s": float(times.max()) if times.size else None,
        "solver_failures": int(result.n_failures),
        "max_input_violation": problem.box.box_violation(result.p),
        "max_rate_violation": problem.box.rate_violation(rates) if rates.size else 0.0,
        "control_effort": effort,
        "ergodic_metric": None,
        "max_alpha_rate": _max_alpha_rate(result),
    }
    if problem.u_box is not None:
        metrics["max_u_box_violation"] = problem.u_box.violation(u)
    est_times = np.array([r["estimator_time_s"] for r in result.solver_log
                          if "estimator_time_s" in r], dtype=float)
    if est_times.size:
        metrics["estimator_time_median_s"] = float(np.median(est_times))
        metrics["estimator_time_max_s"] = float(est_times.max())
        metrics["step_time_median_s"] = float(np.median(times[: est_times.size] + est_times))
    if basis is not None:
        if phi is None:
            raise ValueError("track_metrics: the ergodic metric needs phi (the PDF coefficients)")
        x = result.x[:n_kept]
        metrics["ergodic_metric"] = float(basis.metric(x[:, 3], x[:, 4], phi, dt[0]))
    return metrics
