"""The discrete ergodic planning problem shared by every planner (SPEC §4, paper eq. 20).

All methods optimise and score the *same* discrete objective

    J = q E(X_0..X_N, Y_0..Y_N) + sum_i dt 1/2 w_i^T R w_i + barrier,

over ``z_{i+1} = F(z_i, w_i)`` with ``F`` = RK4 (``substeps`` per ``dt``) of the augmented model
and ``w`` piecewise constant. This module holds the problem/result containers, the objective
pieces in numpy (value, exact gradient, Gauss-Newton-exact Hessian of the barrier) and the
metrics of SPEC §7.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from fishexp.constraints import InputBox
from fishexp.model import FishModel, Inputs

if TYPE_CHECKING:  # ergodic.py is imported lazily: only its API is needed here
    from fishexp.ergodic import ErgodicBasis

Descent = Literal["newton", "riccati"]

#: Index of the heading ("turn") input and of the thrust input in each parametrisation.
TURN_INDEX: dict[str, int] = {"alpha": 0, "u": 1}
THRUST_INDEX: dict[str, int] = {"alpha": 1, "u": 0}


class PlanningError(RuntimeError):
    """Numerical failure of a planner (NaN, a line search that cannot decrease J, ...).

    ``result`` holds the last good iterate when there is one (``None`` otherwise), so a caller
    may still write what was reached.
    """

    def __init__(self, message: str, result: PlanResult | None = None) -> None:
        super().__init__(message)
        self.result = result


@dataclass(frozen=True, eq=False)
class PlanProblem:
    """Everything a planning method needs, independent of any config file.

    Parameters
    ----------
    model
        The (simplified) fish model used for planning.
    inputs
        ``"alpha"`` or ``"u"``: the parametrisation whose rates ``w`` are the controls.
    box
        Input box and rate box of that parametrisation.
    basis, phi
        Cosine basis on the domain ``[0, L1] x [0, L2]`` (``basis.size``) and the target's
        coefficients ``phi`` (``(K+1, K+1)``).
    horizon, dt, substeps
        ``T``, the sample time (``N = T / dt`` intervals) and RK4 sub-steps per interval.
    ergodic_weight, control_weight, barrier_weight
        ``q``, ``R`` (2x2) and the weight of the normalised quadratic barrier.
    domain_barrier
        Penalise leaving the domain (the cosine basis is blind to it).
    z0
        Initial augmented state ``[vx, vy, omega, X, Y, psi, p1, p2]``; the inputs must lie in
        the box.
    max_iterations, tolerance
        Iteration budget and the stopping tolerance on ``|DJ . zeta|`` (PTO) / IPOPT ``tol``.
    descent
        PTO descent metric, ``"newton"`` (condensed exact Hessian) or ``"riccati"`` (paper).
    initial_rates
        Optional ``(N, 2)`` initial guess of the rates; default: best of a few constant-turn
        candidates (see :func:`fishexp.planner.pto.initial_guess`).
    barrier_margin
        The barrier starts this fraction of each box width *inside* the bounds, so that the
        (finite-stiffness) quadratic penalty keeps written plans within the real bounds.
    projection_q, projection_r
        Optional diagonal weights (8 and 2 entries) of the LQR that defines the projection
        operator; default: scaled by the box widths and the domain.
    starts
        PTO ``newton`` multi-start: how many candidate guesses to start from (1 = only the
        lowest-J guess, like ``riccati`` and ``direct``); default (``None``): up to 8, fewer
        on long horizons (see :mod:`fishexp.planner.pto`).
    """

    model: FishModel
    inputs: Inputs
    box: InputBox
    basis: ErgodicBasis
    phi: np.ndarray
    z0: np.ndarray
    horizon: float = 5.0
    dt: float = 0.1
    substeps: int = 8
    ergodic_weight: float = 20.0
    control_weight: np.ndarray = field(default_factory=lambda: 0.01 * np.eye(2))
    barrier_weight: float = 1.0e3  # = the config default (plan.barrier_weight)
    domain_barrier: bool = True
    max_iterations: int = 100
    tolerance: float = 1.0e-7
    descent: Descent = "newton"
    initial_rates: np.ndarray | None = None
    barrier_margin: float = 1.0e-3
    projection_q: np.ndarray | None = None
    projection_r: np.ndarray | None = None
    starts: int | None = None

    def __post_init__(self) -> None:
        # Normalise array fields once (frozen: go through object.__setattr__).
        object.__setattr__(self, "z0", np.asarray(self.z0, dtype=float).reshape(8))
        object.__setattr__(self, "phi", np.asarray(self.phi, dtype=float))
        object.__setattr__(
            self, "control_weight", np.asarray(self.control_weight, dtype=float).reshape(2, 2)
        )
        if self.inputs != self.box.inputs:
            raise ValueError(f"box is for inputs {self.box.inputs!r}, problem uses {self.inputs!r}")
        if self.descent not in ("newton", "riccati"):
            raise ValueError(f"unknown descent metric {self.descent!r}")
        n = self.horizon / self.dt
        if self.dt <= 0 or abs(n - round(n)) > 1e-6 or round(n) < 2:
            raise ValueError(f"horizon {self.horizon} must be a multiple (>= 2) of dt {self.dt}")
        if self.substeps < 1:
            raise ValueError("substeps must be >= 1")
        if self.starts is not None and self.starts < 1:
            raise ValueError("starts must be >= 1")
        p = self.z0[6:8]
        if np.any(p < self.box.lo) or np.any(p > self.box.hi):
            raise ValueError(f"initial inputs {p} outside the box [{self.box.lo}, {self.box.hi}]")
        if self.initial_rates is not None:
            r = np.asarray(self.initial_rates, dtype=float).reshape(self.n_intervals, 2)
            object.__setattr__(self, "initial_rates", r)

    @property
    def n_intervals(self) -> int:
        """``N``: number of sample intervals."""
        return round(self.horizon / self.dt)

    @property
    def t(self) -> np.ndarray:
        """Sample times ``0, dt, ..., T`` (``N + 1``)."""
        return self.dt * np.arange(self.n_intervals + 1)

    @property
    def domain(self) -> tuple[float, float]:
        """``(L1, L2)``."""
        L1, L2 = self.basis.size
        return float(L1), float(L2)


@dataclass
class PlanResult:
    """A discrete plan and how it was obtained.

    ``z`` is ``(N+1, 8)`` = ``[vx, vy, omega, X, Y, psi, p1, p2]`` at the samples ``t``; ``w``
    (``(N, 2)``) are the rates held on each interval. ``history`` has one dict per iteration
    (iteration 0 = the initial guess) with keys ``iteration, objective, ergodic_metric,
    control_effort, step, dir_derivative``.
    """

    t: np.ndarray
    z: np.ndarray
    w: np.ndarray
    history: list[dict[str, float]]
    converged: bool
    message: str
    solve_time_s: float
    build_time_s: float
    objective: float
    ergodic_metric: float
    control_effort: float
    barrier: float
    method: str

    @property
    def iterations(self) -> int:
        """Number of iterations performed (history entries after the initial guess)."""
        return max(len(self.history) - 1, 0)


# --------------------------------------------------------------------------- barrier
@dataclass(frozen=True)
class _Bounds:
    """Barrier edges and normalising widths of the penalised quantities."""

    z_index: np.ndarray  # which entries of z are penalised at every sample
    z_lo: np.ndarray
    z_hi: np.ndarray
    z_width: np.ndarray
    w_lo: np.ndarray
    w_hi: np.ndarray
    w_width: np.ndarray


_BOUNDS_CACHE: weakref.WeakKeyDictionary[PlanProblem, _Bounds] = weakref.WeakKeyDictionary()


def _bounds(problem: PlanProblem) -> _Bounds:
    """The barrier edges of ``problem`` (cached per problem: it is immutable)."""
    b = _BOUNDS_CACHE.get(problem)
    if b is None:
        b = _BOUNDS_CACHE[problem] = _make_bounds(problem)
    return b


def _make_bounds(problem: PlanProblem) -> _Bounds:
    box, m = problem.box, problem.barrier_margin
    idx, lo, hi = [6, 7], list(box.lo), list(box.hi)
    if problem.domain_barrier:
        L1, L2 = problem.domain
        idx, lo, hi = [3, 4, *idx], [0.0, 0.0, *lo], [L1, L2, *hi]
    lo_a, hi_a = np.asarray(lo), np.asarray(hi)
    width = hi_a - lo_a
    rw = box.rate_hi - box.rate_lo
    return _Bounds(
        np.asarray(idx), lo_a + m * width, hi_a - m * width, width,
        box.rate_lo + m * rw, box.rate_hi - m * rw, rw,
    )


def _relu_sq(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, width: np.ndarray):
    """Sum of ``((excess)/width)^2`` and its gradient and (diagonal) Hessian."""
    below = np.minimum(x - lo, 0.0)
    above = np.maximum(x - hi, 0.0)
    v = (below + above) / width
    active = (below < 0.0) | (above > 0.0)
    return float(np.sum(v * v)), 2.0 * v / width, 2.0 * active / width**2


@dataclass
class ObjectiveParts:
    """Value of each objective term, and (optionally) derivatives."""

    objective: float
    ergodic_metric: float
    control_effort: float
    barrier: float


def objective_parts(problem: PlanProblem, z: np.ndarray, w: np.ndarray) -> ObjectiveParts:
    """The discrete objective of SPEC §4 and its terms (no derivatives); ``inf`` for a
    non-finite trajectory (a diverged trial step), so a line search simply rejects it."""
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(w))):
        inf = float("inf")
        return ObjectiveParts(inf, inf, inf, inf)
    E = float(problem.basis.metric(z[:, 3], z[:, 4], problem.phi, problem.dt))
    effort = 0.5 * problem.dt * float(np.einsum("ij,jk,ik->", w, problem.control_weight, w))
    b = _bounds(problem)
    bz, _, _ = _relu_sq(z[:, b.z_index], b.z_lo, b.z_hi, b.z_width)
    bw, _, _ = _relu_sq(w, b.w_lo, b.w_hi, b.w_width)
    barrier = problem.barrier_weight * (bz + bw)
    J = problem.ergodic_weight * E + effort + barrier
    return ObjectiveParts(J, E, effort, barrier)


@dataclass
class Derivatives:
    """Gradient of J w.r.t. ``z`` (``(N+1, 8)``) and ``w`` (``(N, 2)``); the ergodic Hessian of
    ``q E`` in factored form ``gn^T gn + blockdiag(blocks)`` (``gn``: ``((K+1)^2, 2(N+1))``,
    columns ``X0, Y0, X1, Y1, ...``; ``blocks``: ``(N+1, 2, 2)``); diagonal barrier Hessians."""

    parts: ObjectiveParts
    gz: np.ndarray
    gw: np.ndarray
    hess_gn: np.ndarray | None
    hess_blocks: np.ndarray | None
    hz_diag: np.ndarray
    hw_diag: np.ndarray


def derivatives(
    problem: PlanProblem, z: np.ndarray, w: np.ndarray, hessian: bool = True
) -> Derivatives:
    """Exact gradient (ergodic part from ``ErgodicBasis.metric_grad``) and Hessian pieces."""
    q, dt = problem.ergodic_weight, problem.dt
    X, Y = z[:, 3], z[:, 4]
    gn = blocks = None
    if hessian:
        E, gE, gn, blocks = problem.basis.hessian_factors(X, Y, problem.phi, dt)
        gn, blocks = np.sqrt(q) * gn, q * blocks
    else:
        E, gE = problem.basis.metric_grad(X, Y, problem.phi, dt)
    b = _bounds(problem)
    bz, gbz, hbz = _relu_sq(z[:, b.z_index], b.z_lo, b.z_hi, b.z_width)
    bw, gbw, hbw = _relu_sq(w, b.w_lo, b.w_hi, b.w_width)
    mu, R = problem.barrier_weight, problem.control_weight
    gz = np.zeros_like(z)
    gz[:, 3:5] = q * np.asarray(gE)
    gz[:, b.z_index] += mu * gbz
    gw = dt * w @ R.T + mu * gbw
    hz = np.zeros_like(z)
    hz[:, b.z_index] = mu * hbz
    effort = 0.5 * dt * float(np.einsum("ij,jk,ik->", w, R, w))
    barrier = mu * (bz + bw)
    parts = ObjectiveParts(q * float(E) + effort + barrier, float(E), effort, barrier)
    return Derivatives(parts, gz, gw, gn, blocks, hz, mu * hbw)


# --------------------------------------------------------------------------- metrics
def plan_metrics(problem: PlanProblem, result: PlanResult) -> dict[str, Any]:
    """SPEC §7 ``plan.*`` metrics of a result; violations against the configured bounds (the
    real box, not the barrier edge), 0 when inside."""
    z, w = result.z, result.w
    L1, L2 = problem.domain
    X, Y = z[:, 3], z[:, 4]
    dom = np.maximum.reduce([-X, X - L1, -Y, Y - L2, np.zeros_like(X)])
    return {
        "ergodic_metric": float(result.ergodic_metric),
        "objective": float(result.objective),
        "control_effort": float(result.control_effort),
        "barrier": float(result.barrier),
        "iterations": int(result.iterations),
        "converged": bool(result.converged),
        "solve_time_s": float(result.solve_time_s),
        "build_time_s": float(result.build_time_s),
        "max_input_violation": problem.box.box_violation(z[:, 6:8]),
        "max_rate_violation": problem.box.rate_violation(w),
        "max_domain_violation": float(dom.max(initial=0.0)),
    }


def check_finite(name: str, *arrays: np.ndarray) -> None:
    """Raise :class:`PlanningError` when an array holds NaN or inf."""
    for a in arrays:
        if not np.all(np.isfinite(a)):
            raise PlanningError(f"{name}: non-finite values (NaN/inf) in the computation")
