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
from fishexp.tracking.controller import NMPC, one_line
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


class ClosedLoop:
    """The plant under the NMPC, advanced one control period at a time against whatever reference
    the caller gives (:func:`simulate_closed_loop` runs one fixed reference; the exploration of
    SPEC §10 swaps references as it re-plans).

    Each control period: the state is measured (Gaussian noise where configured, the heading
    unwrapped against the previous measurement), the EKF (with an estimator) fuses it, the NMPC
    solves from what it sees and the plant is integrated by RK4 at ``sim_dt`` with the input held.
    ``rows`` grows by one per plant step: ``(t, x (6), p (2))`` where ``p`` is the input applied
    from that row on (the last row's is filled in by :meth:`inputs`).

    Parameters
    ----------
    problem, options, scenario, estimator, controller
        As :func:`simulate_closed_loop`.
    x0, p0
        Initial plant state ``[vx, vy, omega, X, Y, psi]`` and inputs (the problem's
        parametrisation); the first NMPC input is rate-limited against ``p0``.
    rng
        Source of the measurement noise (the only randomness).
    """

    def __init__(self, problem: ControlProblem, options: NmpcOptions, scenario: Scenario, x0: np.ndarray,
                 p0: np.ndarray, rng: np.random.Generator, estimator: EkfOptions | None = None,
                 controller: NMPC | None = None) -> None:
        self.problem, self.options, self.scenario, self.rng = problem, options, scenario, rng
        self.nmpc = controller if controller is not None else NMPC(problem, options)
        self.nmpc.reset()
        self.delta = problem.sample_time
        self.ratio = scenario.steps_per_sample(self.delta)
        self.h = scenario.sim_dt
        self.f = plant_rhs(scenario)
        self.noise = np.asarray(scenario.noise_std)
        self.x = np.array(x0, dtype=float)
        self.p_prev = np.asarray(p0, dtype=float)
        self.xs: list[np.ndarray] = [self.x.copy()]
        self.ps: list[np.ndarray] = []
        self.log: list[dict[str, Any]] = []
        self.thetas: list[np.ndarray] = []
        self.ekf = EKF(problem, estimator, self.noise) if estimator is not None else None
        self.estimator = estimator
        self._consecutive = 0
        self._psi_meas_prev: float | None = None
        self._seen: tuple[np.ndarray, Any] | None = None
        self.step_index = 0

    @property
    def t(self) -> float:
        """Time of the current plant state."""
        return self.h * (len(self.xs) - 1)

    def observe(self) -> np.ndarray:
        """The state the controller sees now (the filtered one with an estimator): measured once
        per control period, so a caller (a re-planner) and the next NMPC solve see the same."""
        if self._seen is None:
            x_meas = self.x + self.noise * self.rng.standard_normal(6) if self.noise.any() else self.x.copy()
            # The controller's heading must be continuous: unwrap against the previous measurement.
            if self._psi_meas_prev is not None:
                x_meas[5] = self._psi_meas_prev + _wrap(x_meas[5] - self._psi_meas_prev)
            self._psi_meas_prev = float(x_meas[5])
            est = None
            if self.ekf is not None:
                est = self.ekf.update(x_meas, None if self.step_index == 0 else self.p_prev)
                self.thetas.append(est.theta)
            self._seen = (est.x if est is not None else x_meas, est)
        return self._seen[0].copy()

    def step(self, ref_nodes: np.ndarray, plant_steps: int | None = None) -> None:
        """One control period toward ``ref_nodes`` (the reference poses at the ``N`` shooting
        nodes ahead): solve, then ``plant_steps`` (default: a whole period) plant steps.

        Raises
        ------
        TrackingError
            After more than ``scenario.max_consecutive_failures`` failed solves in a row.
        """
        self.observe()
        assert self._seen is not None
        x_seen, est = self._seen
        self._seen = None
        if est is not None:
            res = self.nmpc.step(x_seen, self.p_prev, ref_nodes, theta=est.theta)
        else:
            res = self.nmpc.step(x_seen, self.p_prev, ref_nodes)
        interrupts.check()  # Ctrl-C inside the solver makes it return as a failed solve
        self._consecutive = 0 if res.success else self._consecutive + 1
        tj = self.t
        self.log.append({
            "step": self.step_index, "t": tj, "solve_time_s": res.solve_time_s,
            "iterations": res.iterations, "status": res.status, "cost": res.cost, "success": res.success,
        })
        if est is not None:
            self.log[-1]["estimator_time_s"] = est.time_s
        if self._consecutive > self.scenario.max_consecutive_failures:
            raise TrackingError(
                f"NMPC solver ({self.options.solver}) failed {self._consecutive} times in a row at "
                f"t = {tj:.3f} s (at most {self.scenario.max_consecutive_failures} tolerated); last "
                f"status: {one_line(res.status)}"
            )
        p = res.p
        a = p if self.problem.inputs == "alpha" else np.concatenate(u_to_alpha(p[0], p[1]), axis=None)
        for _ in range(self.ratio if plant_steps is None else plant_steps):
            with np.errstate(over="ignore", invalid="ignore"):  # (a diverging plant: said below)
                self.x = rk4_step(self.f, self.x, a, self.h)
            if not np.all(np.isfinite(self.x)):
                raise TrackingError(
                    f"the plant's state became non-finite at t = {self.t + self.h:.3f} s: the plant "
                    "diverged under these inputs (a plant unlike the model? see track.mismatch)")
            self.ps.append(p)
            self.xs.append(self.x.copy())
        self.p_prev = p
        self.step_index += 1

    def states(self) -> np.ndarray:
        """``(M + 1, 6)``: the plant state of every row."""
        return np.array(self.xs)

    def inputs(self) -> np.ndarray:
        """``(M + 1, 2)``: the input applied from each row on; the last row repeats the one before."""
        last = self.ps[-1] if self.ps else self.p_prev
        return np.array([*self.ps, last])

    def estimates(self, alpha0: np.ndarray) -> dict[str, np.ndarray]:
        """Per row, the estimated ``theta`` entries its input was computed with (by name), and
        ``k_moment_eff`` when ``K_m`` is estimated; empty without an estimator."""
        if self.estimator is None or not self.thetas:
            return {}
        thetas = np.array(self.thetas)
        m = len(self.xs) - 1
        per_row = thetas[np.minimum(np.arange(m + 1) // self.ratio, len(thetas) - 1)]
        out = {name: per_row[:, THETA_NAMES.index(name)] for name in self.estimator.states}
        if {"k_moment", "k_moment_slope"} & set(self.estimator.states):
            out["k_moment_eff"] = effective_k_moment(per_row, alpha0)
        return out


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
    x0 = reference.initial_state()
    x0[3:6] += np.asarray(scenario.initial_offset)
    loop = ClosedLoop(problem, options, scenario, x0, np.asarray(reference.p0, dtype=float), rng,
                      estimator, controller)
    delta, ratio = loop.delta, loop.ratio
    m = round(scenario.duration / loop.h)
    n_ctrl = math.ceil(m / ratio)
    n_h = problem.horizon_steps
    for j in range(n_ctrl):
        tj = j * delta
        loop.step(reference.pose(tj + delta * np.arange(1, n_h + 1)), min(ratio, m - j * ratio))
        if progress is not None:
            progress(j + 1, n_ctrl)
    xs, ps = loop.states(), loop.inputs()
    t = loop.h * np.arange(m + 1)
    ref = reference.pose(t)
    err = xs[:, 3:6] - ref
    cols = both_parametrisations(ps, problem.inputs)
    return ClosedLoopSolution(
        t=t, x=xs, p=ps, alpha0=cols["alpha0"], alpha_a=cols["alpha_a"], u1=cols["u1"],
        u2=cols["u2"], ref=ref, err=err, inputs=problem.inputs, sample_time=delta,
        solver_log=loop.log, build_time_s=loop.nmpc.backend.build_time_s,
        compile_time_s=loop.nmpc.backend.compile_time_s, estimates=loop.estimates(cols["alpha0"]),
    )
