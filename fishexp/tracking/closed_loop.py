"""Closed-loop simulation of the NMPC tracker against the plant (SPEC §5).

The plant is integrated by classical RK4 at ``sim_dt`` with the inputs held (zero-order hold)
over each control period; the written trajectory is exactly the integrated one, so re-integrating
any row interval under the written inputs lands on the next row (up to RK4 error).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fishexp import interrupts
from fishexp.model import both_parametrisations, rk4_step, u_to_alpha
from fishexp.tracking.controller import NMPC
from fishexp.tracking.estimation import EKF, EkfOptions
from fishexp.tracking.options import NmpcOptions
from fishexp.tracking.parametric import THETA_NAMES, effective_k_moment
from fishexp.tracking.problem import ControlProblem
from fishexp.tracking.reference import Reference
from fishexp.tracking.scenario import Scenario


class TrackingError(RuntimeError):
    """The closed loop cannot continue (too many consecutive solver failures)."""


@dataclass(frozen=True)
class ClosedLoopSolution:
    """A closed-loop run: one row per plant step (``M + 1`` rows, ``t = 0 .. duration``).

    Input row ``i`` is the input applied on ``[t_i, t_{i+1})``; the last row repeats the one
    before it. ``p`` holds the inputs in the problem's parametrisation, and all four of
    ``alpha0, alpha_a, u1, u2`` are given. ``solver_log`` has one dict per control step (keys
    ``step, t, solve_time_s, iterations, status, cost, success``, and ``estimator_time_s`` with
    an estimator). ``estimates`` (with an estimator): per row, the estimated ``theta`` entries
    (:mod:`fishexp.tracking.parametric`) the row's input was computed with, by name, and
    ``k_moment_eff`` (the estimated ``K_m`` at the applied bias) when ``K_m`` is estimated.
    """

    t: np.ndarray
    x: np.ndarray  # (M+1, 6): vx, vy, omega, X, Y, psi
    p: np.ndarray  # (M+1, 2)
    alpha0: np.ndarray
    alpha_a: np.ndarray
    u1: np.ndarray
    u2: np.ndarray
    ref: np.ndarray  # (M+1, 3)
    err: np.ndarray  # (M+1, 3)
    inputs: str
    sample_time: float
    solver_log: list[dict[str, Any]] = field(default_factory=list)
    build_time_s: float = 0.0
    compile_time_s: float = 0.0
    estimates: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_failures(self) -> int:
        return sum(1 for row in self.solver_log if not row["success"])


def plant_rhs(scenario: Scenario) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``f(x, alpha) -> dx/dt`` of the plant with the water current (numpy).

    The plant is always driven through ``(alpha0, alpha_a)``: in the ``u`` parametrisation the
    applied ``u`` is mapped to alpha once per control period by the exact inverse (SPEC §2),
    which is what the plant's ``K_moment(|alpha0|)`` needs anyway.
    """
    model = scenario.plant
    cur = np.array([0.0, 0.0, 0.0, scenario.current[0], scenario.current[1], 0.0])

    def f(x: np.ndarray, a: np.ndarray) -> np.ndarray:
        return np.asarray(model.rhs(x, a[0], a[1]), dtype=float) + cur

    return f


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def simulate_closed_loop(
    problem: ControlProblem,
    options: NmpcOptions,
    scenario: Scenario,
    reference: Reference,
    rng: np.random.Generator,
    progress: Callable[[int, int], None] | None = None,
    controller: NMPC | None = None,
    estimator: EkfOptions | None = None,
) -> ClosedLoopSolution:
    """Track ``reference`` with the NMPC against the plant.

    Parameters
    ----------
    problem, options
        The controller's problem and its solver.
    scenario
        Plant, simulation settings and disturbances.
    reference
        The trajectory to track; the plant starts at its first pose plus
        ``scenario.initial_offset``, with its initial velocities and inputs.
    rng
        Source of the measurement noise (the only randomness).
    progress
        Called as ``progress(step, n_steps)`` after each control step.
    controller
        An existing :class:`NMPC` to use (e.g. with a patched solver); by default a new one.
    estimator
        Offset-free NMPC (needs ``problem.parametric``): an EKF of the plant's mismatch, updated
        from each measurement; the NMPC starts from its state and predicts with its ``theta``.

    Raises
    ------
    TrackingError
        After more than ``scenario.max_consecutive_failures`` failed solves in a row.
    """
    nmpc = controller if controller is not None else NMPC(problem, options)
    nmpc.reset()
    delta = problem.sample_time
    ratio = scenario.steps_per_sample(delta)
    h = scenario.sim_dt
    m = round(scenario.duration / h)
    n_ctrl = math.ceil(m / ratio)
    f = plant_rhs(scenario)
    n_h = problem.horizon_steps
    noise = np.asarray(scenario.noise_std)

    x = reference.initial_state()
    x[3:6] += np.asarray(scenario.initial_offset)
    xs = np.empty((m + 1, 6))
    ps = np.empty((m + 1, 2))
    xs[0] = x
    p_prev = np.asarray(reference.p0, dtype=float)
    log: list[dict[str, Any]] = []
    consecutive = 0
    psi_meas_prev: float | None = None
    row = 0
    ekf = None
    if estimator is not None:
        ekf = EKF(problem, estimator, noise)
        thetas = np.empty((n_ctrl, len(ekf.theta0)))
    for j in range(n_ctrl):
        tj = j * delta
        x_meas = x + noise * rng.standard_normal(6) if noise.any() else x.copy()
        # The controller's heading must be continuous: unwrap against the previous measurement.
        if psi_meas_prev is not None:
            x_meas[5] = psi_meas_prev + _wrap(x_meas[5] - psi_meas_prev)
        psi_meas_prev = float(x_meas[5])
        ref_nodes = reference.pose(tj + delta * np.arange(1, n_h + 1))
        est = None
        if ekf is not None:
            est = ekf.update(x_meas, None if j == 0 else p_prev)
            thetas[j] = est.theta
            res = nmpc.step(est.x, p_prev, ref_nodes, theta=est.theta)
        else:
            res = nmpc.step(x_meas, p_prev, ref_nodes)
        interrupts.check()  # Ctrl-C inside the solver makes it return as a failed solve
        consecutive = 0 if res.success else consecutive + 1
        log.append({
            "step": j, "t": tj, "solve_time_s": res.solve_time_s, "iterations": res.iterations,
            "status": res.status, "cost": res.cost, "success": res.success,
        })
        if est is not None:
            log[-1]["estimator_time_s"] = est.time_s
        if consecutive > scenario.max_consecutive_failures:
            raise TrackingError(
                f"NMPC solver ({options.solver}) failed {consecutive} times in a row at "
                f"t = {tj:.3f} s (limit {scenario.max_consecutive_failures}); last status: "
                f"{res.status}"
            )
        p = res.p
        a = p if problem.inputs == "alpha" else np.concatenate(u_to_alpha(p[0], p[1]), axis=None)
        for _ in range(min(ratio, m - row)):
            x = rk4_step(f, x, a, h)
            ps[row] = p
            row += 1
            xs[row] = x
        p_prev = p
        if progress is not None:
            progress(j + 1, n_ctrl)
    ps[m] = ps[m - 1] if m > 0 else p_prev
    t = h * np.arange(m + 1)
    ref = reference.pose(t)
    err = xs[:, 3:6] - ref
    cols = both_parametrisations(ps, problem.inputs)
    estimates: dict[str, np.ndarray] = {}
    if ekf is not None and estimator is not None:
        per_row = thetas[np.minimum(np.arange(m + 1) // ratio, n_ctrl - 1)]  # control step of each row
        for name in estimator.states:
            estimates[name] = per_row[:, THETA_NAMES.index(name)]
        if {"k_moment", "k_moment_slope"} & set(estimator.states):
            estimates["k_moment_eff"] = effective_k_moment(per_row, cols["alpha0"])
    return ClosedLoopSolution(
        t=t, x=xs, p=ps, alpha0=cols["alpha0"], alpha_a=cols["alpha_a"], u1=cols["u1"],
        u2=cols["u2"], ref=ref, err=err, inputs=problem.inputs, sample_time=delta,
        solver_log=log, build_time_s=nmpc.backend.build_time_s,
        compile_time_s=nmpc.backend.compile_time_s, estimates=estimates,
    )
