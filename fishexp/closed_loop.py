"""Closed-loop simulation of the NMPC tracker against the plant, and its metrics (SPEC §5, §7).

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

from fishexp.model import both_parametrisations, u_to_alpha
from fishexp.nmpc import NMPC, Reference, TrackProblem


class TrackingError(RuntimeError):
    """The closed loop cannot continue (too many consecutive solver failures)."""


TRACK_COLUMNS: tuple[str, ...] = (
    "t", "X", "Y", "psi", "vx", "vy", "omega", "alpha0", "alpha_a", "u1", "u2",
    "X_ref", "Y_ref", "psi_ref", "e_X", "e_Y", "e_psi",
)
SOLVER_COLUMNS: tuple[str, ...] = ("step", "t", "solve_time_s", "iterations", "status", "cost")

#: Position error threshold of ``settle_time`` (m): 2 cm, a third of a body length of the
#: physical fish (L = 8 cm tail, ~0.2 m body) and well above the noise-free steady error.
SETTLE_THRESHOLD_M = 0.02


@dataclass
class TrackResult:
    """A closed-loop run: one row per plant step (``M + 1`` rows, ``t = 0 .. duration``).

    Input row ``i`` is the input applied on ``[t_i, t_{i+1})``; the last row repeats the one
    before it. ``p`` holds the inputs in the problem's parametrisation, and all four of
    ``alpha0, alpha_a, u1, u2`` are given.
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
    solver_log: list[dict[str, Any]] = field(default_factory=list)
    inputs: str = "alpha"
    sample_time: float = 1.0
    build_time_s: float = 0.0
    compile_time_s: float = 0.0

    def to_columns(self) -> dict[str, np.ndarray]:
        """The SPEC §7 ``track.csv`` columns."""
        x = self.x
        cols = {
            "t": self.t, "X": x[:, 3], "Y": x[:, 4], "psi": x[:, 5],
            "vx": x[:, 0], "vy": x[:, 1], "omega": x[:, 2],
            "alpha0": self.alpha0, "alpha_a": self.alpha_a, "u1": self.u1, "u2": self.u2,
            "X_ref": self.ref[:, 0], "Y_ref": self.ref[:, 1], "psi_ref": self.ref[:, 2],
            "e_X": self.err[:, 0], "e_Y": self.err[:, 1], "e_psi": self.err[:, 2],
        }
        return {k: np.asarray(cols[k]) for k in TRACK_COLUMNS}

    def solver_columns(self) -> dict[str, list[Any]]:
        """The SPEC §7 ``track_solver.csv`` columns (one row per control step)."""
        return {k: [row[k] for row in self.solver_log] for k in SOLVER_COLUMNS}

    @property
    def n_failures(self) -> int:
        return sum(1 for row in self.solver_log if not row["success"])


def plant_rhs(problem: TrackProblem) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``f(x, alpha) -> dx/dt`` of the plant with the water current (numpy).

    The plant is always driven through ``(alpha0, alpha_a)``: in the ``u`` parametrisation the
    applied ``u`` is mapped to alpha once per control period by the exact inverse (SPEC §2),
    which is what the plant's ``K_moment(|alpha0|)`` needs anyway.
    """
    model = problem.plant
    cur = np.array([0.0, 0.0, 0.0, problem.current[0], problem.current[1], 0.0])

    def f(x: np.ndarray, a: np.ndarray) -> np.ndarray:
        return np.asarray(model.rhs(x, a[0], a[1]), dtype=float) + cur

    return f


def _rk4(f: Callable[[np.ndarray, np.ndarray], np.ndarray], x: np.ndarray, a: np.ndarray,
         h: float) -> np.ndarray:
    k1 = f(x, a)
    k2 = f(x + h / 2 * k1, a)
    k3 = f(x + h / 2 * k2, a)
    k4 = f(x + h * k3, a)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def simulate_closed_loop(
    problem: TrackProblem,
    reference: Reference,
    rng: np.random.Generator,
    progress: Callable[[int, int], None] | None = None,
    controller: NMPC | None = None,
) -> TrackResult:
    """Track ``reference`` with the NMPC against the plant.

    Parameters
    ----------
    problem
        Controller, plant and simulation settings.
    reference
        The trajectory to track; the plant starts at its first pose plus
        ``problem.initial_offset``, with its initial velocities and inputs.
    rng
        Source of the measurement noise (the only randomness).
    progress
        Called as ``progress(step, n_steps)`` after each control step.
    controller
        An existing :class:`NMPC` to use (e.g. with a patched solver); by default a new one.

    Returns
    -------
    TrackResult

    Raises
    ------
    TrackingError
        After more than ``problem.max_consecutive_failures`` failed solves in a row.
    """
    nmpc = controller if controller is not None else NMPC(problem)
    nmpc.reset()
    ratio = problem.steps_per_sample
    h = problem.sim_dt
    m = round(problem.duration / h)
    n_ctrl = math.ceil(m / ratio)
    f = plant_rhs(problem)
    n_h = problem.horizon_steps
    delta = problem.sample_time
    noise = np.asarray(problem.noise_std)

    x = reference.initial_state()
    x[3:6] += np.asarray(problem.initial_offset)
    xs = np.empty((m + 1, 6))
    ps = np.empty((m + 1, 2))
    xs[0] = x
    p_prev = np.asarray(reference.p0, dtype=float)
    log: list[dict[str, Any]] = []
    consecutive = 0
    psi_meas_prev: float | None = None
    row = 0
    for j in range(n_ctrl):
        tj = j * delta
        x_meas = x + noise * rng.standard_normal(6) if noise.any() else x.copy()
        # The controller's heading must be continuous: unwrap against the previous measurement.
        if psi_meas_prev is not None:
            x_meas[5] = psi_meas_prev + _wrap(x_meas[5] - psi_meas_prev)
        psi_meas_prev = float(x_meas[5])
        ref_nodes = reference.pose(tj + delta * np.arange(1, n_h + 1))
        res = nmpc.step(x_meas, p_prev, ref_nodes)
        consecutive = 0 if res.success else consecutive + 1
        log.append({
            "step": j, "t": tj, "solve_time_s": res.solve_time_s, "iterations": res.iterations,
            "status": res.status, "cost": res.cost, "success": res.success,
        })
        if consecutive > problem.max_consecutive_failures:
            raise TrackingError(
                f"NMPC solver ({problem.solver}) failed {consecutive} times in a row at "
                f"t = {tj:.3f} s (limit {problem.max_consecutive_failures}); last status: "
                f"{res.status}"
            )
        p = res.p
        a = p if problem.inputs == "alpha" else np.concatenate(u_to_alpha(p[0], p[1]), axis=None)
        for _ in range(min(ratio, m - row)):
            x = _rk4(f, x, a, h)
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
    a0, aa, u1, u2 = (cols[k] for k in ("alpha0", "alpha_a", "u1", "u2"))
    return TrackResult(
        t=t, x=xs, p=ps, alpha0=a0, alpha_a=aa, u1=u1, u2=u2, ref=ref, err=err,
        solver_log=log, inputs=problem.inputs, sample_time=delta,
        build_time_s=nmpc.backend.build_time_s, compile_time_s=nmpc.backend.compile_time_s,
    )


def _rates(result: TrackResult) -> np.ndarray:
    """Input changes between consecutive control periods divided by ``delta``."""
    step = max(1, round(result.sample_time / (result.t[1] - result.t[0]))) if result.t.size > 1 else 1
    held = result.p[:-1:step]
    return np.diff(held, axis=0) / result.sample_time


def track_metrics(
    problem: TrackProblem, result: TrackResult, basis: Any = None, phi: Any = None
) -> dict[str, Any]:
    """SPEC §7 ``track.*`` metrics of a closed-loop run.

    ``settle_time``: the first time after which the position error stays below
    :data:`SETTLE_THRESHOLD_M` until the end (``0.0`` if always below, ``None`` if never).
    ``ergodic_metric`` is computed only when ``basis`` (an ``ErgodicBasis``) is given, with ``phi``
    the PDF coefficients ``phi_k`` it expects; otherwise it is ``None``.
    Violations and effort are measured on the applied (written) inputs.
    """
    t = result.t
    e = result.err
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
    dt = np.diff(t)
    effort = float(np.sum(stage[:-1] * dt))  # rows are held over [t_i, t_{i+1})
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
    }
    if basis is not None:
        if phi is None:
            raise ValueError("track_metrics: the ergodic metric needs phi (the PDF coefficients)")
        metrics["ergodic_metric"] = float(basis.metric(result.x[:, 3], result.x[:, 4], phi, dt[0]))
    return metrics
