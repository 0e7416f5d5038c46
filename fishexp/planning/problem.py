"""The discrete ergodic planning problem shared by every planner (SPEC §4, paper eq. 20).

All methods optimise and score the *same* discrete objective

    J = q E(X_0..X_N, Y_0..Y_N) + sum_i dt 1/2 w_i^T R w_i + barrier,

over ``z_{i+1} = F(z_i, w_i)`` with ``F`` = RK4 (``substeps`` per ``dt``) of the augmented model
and ``w`` piecewise constant. This module holds the problem and the objective pieces in numpy
(value, exact gradient, Gauss-Newton-exact Hessian of the barrier).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from fishexp.constraints import InputBox, UBox
from fishexp.input_limits import u_and_jacobian
from fishexp.model import FishModel, Inputs

if TYPE_CHECKING:  # ergodic.py is imported lazily: only its API is needed here
    from fishexp.ergodic import ErgodicBasis
    from fishexp.planning.solution import PlanSolution

#: Index of the heading ("turn") input and of the thrust input in each parametrisation.
TURN_INDEX: dict[str, int] = {"alpha": 0, "u": 1}
THRUST_INDEX: dict[str, int] = {"alpha": 1, "u": 0}


class PlanningError(RuntimeError):
    """Numerical failure of a planner (NaN, a line search that cannot decrease J, ...).

    ``result`` holds the last good iterate when there is one (``None`` otherwise), so a caller
    may still write what was reached.
    """

    def __init__(self, message: str, result: PlanSolution | None = None) -> None:
        super().__init__(message)
        self.result = result


@dataclass(frozen=True, eq=False)
class PlanProblem:
    """The discrete ergodic planning problem, independent of any config file and of the method
    that solves it (:mod:`fishexp.planning.options`).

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
    z0
        Initial augmented state ``[vx, vy, omega, X, Y, psi, p1, p2]``; the inputs must lie in
        the box.
    horizon, dt, substeps
        ``T``, the sample time (``N = T / dt`` intervals) and RK4 sub-steps per interval.
    ergodic_weight, control_weight, barrier_weight
        ``q``, ``R`` (2x2) and the weight of the normalised quadratic barrier.
    domain_barrier
        Penalise leaving the domain (the cosine basis is blind to it).
    u_box
        With ``alpha`` inputs: the u box of eq. 45 kept on ``u(alpha)`` as an extra constraint
        (barrier, and linearised rows of the Newton QP; :mod:`fishexp.input_limits`); ``None``:
        none.
    barrier_margin
        The barrier starts this fraction of each box width *inside* the bounds, so that the
        (finite-stiffness) quadratic penalty keeps written plans within the real bounds.
    """

    model: FishModel
    inputs: Inputs
    box: InputBox
    basis: ErgodicBasis
    phi: np.ndarray
    z0: np.ndarray
    horizon: float
    dt: float
    substeps: int
    ergodic_weight: float
    control_weight: np.ndarray
    barrier_weight: float
    domain_barrier: bool
    u_box: UBox | None
    barrier_margin: float = 1.0e-3

    def __post_init__(self) -> None:
        # Normalise array fields once (frozen: go through object.__setattr__).
        object.__setattr__(self, "z0", np.asarray(self.z0, dtype=float).reshape(8))
        object.__setattr__(self, "phi", np.asarray(self.phi, dtype=float))
        object.__setattr__(
            self, "control_weight", np.asarray(self.control_weight, dtype=float).reshape(2, 2)
        )
        # Invariants between the pieces (value ranges are the spec's business).
        if self.inputs != self.box.inputs:
            raise ValueError(f"box is for inputs {self.box.inputs!r}, problem uses {self.inputs!r}")
        n = self.horizon / self.dt
        if abs(n - round(n)) > 1e-6 or round(n) < 2:
            raise ValueError(f"horizon {self.horizon} must be a multiple (>= 2) of dt {self.dt}")
        if self.u_box is not None and self.inputs != "alpha":
            raise ValueError("u_box is an extra constraint of the alpha parametrisation")
        p = self.z0[6:8]
        if np.any(p < self.box.lo) or np.any(p > self.box.hi):
            raise ValueError(f"initial inputs {p} outside the box [{self.box.lo}, {self.box.hi}]")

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

    @cached_property
    def bounds(self) -> Bounds:
        """The barrier edges (computed once: the problem is immutable)."""
        box, m = self.box, self.barrier_margin
        idx, lo, hi = [6, 7], list(box.lo), list(box.hi)
        if self.domain_barrier:
            L1, L2 = self.domain
            idx, lo, hi = [3, 4, *idx], [0.0, 0.0, *lo], [L1, L2, *hi]
        lo_a, hi_a = np.asarray(lo), np.asarray(hi)
        width = hi_a - lo_a
        rw = box.rate_hi - box.rate_lo
        ub: tuple[np.ndarray | None, ...] = (None, None, None)
        if self.u_box is not None:
            uw = self.u_box.hi - self.u_box.lo
            ub = (self.u_box.lo + m * uw, self.u_box.hi - m * uw, uw)
        return Bounds(
            np.asarray(idx), lo_a + m * width, hi_a - m * width, width,
            box.rate_lo + m * rw, box.rate_hi - m * rw, rw, *ub,
        )


# --------------------------------------------------------------------------- barrier
@dataclass(frozen=True)
class Bounds:
    """Barrier edges and normalising widths of the penalised quantities."""

    z_index: np.ndarray  # which entries of z are penalised at every sample
    z_lo: np.ndarray
    z_hi: np.ndarray
    z_width: np.ndarray
    w_lo: np.ndarray
    w_hi: np.ndarray
    w_width: np.ndarray
    u_lo: np.ndarray | None = None  # barrier edges of u(alpha) (PlanProblem.u_box)
    u_hi: np.ndarray | None = None
    u_width: np.ndarray | None = None


def _relu_sq(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, width: np.ndarray):
    """Sum of ``((excess)/width)^2`` and its gradient and (diagonal) Hessian."""
    below = np.minimum(x - lo, 0.0)
    above = np.maximum(x - hi, 0.0)
    v = (below + above) / width
    active = (below < 0.0) | (above > 0.0)
    return float(np.sum(v * v)), 2.0 * v / width, 2.0 * active / width**2


def _relu_sq_value(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, width: np.ndarray) -> float:
    """The value of :func:`_relu_sq` alone (the same operations: the same number), for the line
    search's many objective evaluations."""
    v = (np.minimum(x - lo, 0.0) + np.maximum(x - hi, 0.0)) / width
    return float(np.sum(v * v))


def _u_barrier_value(z: np.ndarray, b: Bounds) -> float:
    """The value of :func:`_u_barrier` alone (``u(alpha)`` as :func:`u_and_jacobian` computes it)."""
    if b.u_lo is None or b.u_hi is None or b.u_width is None:
        raise ValueError("the problem has no u box")
    a0, aa = z[:, 6], z[:, 7]
    s = aa * aa
    u = np.stack([s * (3.0 - 1.5 * a0 * a0 - 0.375 * s), s * a0], axis=-1)
    return _relu_sq_value(u, b.u_lo, b.u_hi, b.u_width)


def _u_barrier(z: np.ndarray, b: Bounds) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Barrier of the u box on ``u(alpha)`` (``PlanProblem.u_box``): value, its gradient, the
    diagonal of its Gauss-Newton Hessian ``J^T diag(h) J`` on ``z[:, 6:8]`` and that block's
    off-diagonal entry (``(N+1,)``)."""
    if b.u_lo is None or b.u_hi is None or b.u_width is None:
        raise ValueError("the problem has no u box")
    u, J = u_and_jacobian(z[:, 6], z[:, 7])
    val, gu, hu = _relu_sq(u, b.u_lo, b.u_hi, b.u_width)
    g = np.einsum("ijk,ij->ik", J, gu)
    h = np.einsum("ijk,ij->ik", J * J, hu)  # diagonal of J^T diag(hu) J
    cross = np.einsum("ij,ij->i", J[:, :, 0] * J[:, :, 1], hu)
    return val, g, h, cross


@dataclass
class ObjectiveParts:
    """Value of each objective term, and (optionally) derivatives."""

    objective: float
    ergodic_metric: float
    control_effort: float
    barrier: float


def domain_excess(problem: PlanProblem, z: np.ndarray) -> float:
    """How far (m) the plan's positions leave the domain at worst; 0 when inside."""
    L1, L2 = problem.domain
    X, Y = z[:, 3], z[:, 4]
    return float(np.maximum.reduce([-X, X - L1, -Y, Y - L2, np.zeros_like(X)]).max(initial=0.0))


def objective_parts(problem: PlanProblem, z: np.ndarray, w: np.ndarray) -> ObjectiveParts:
    """The discrete objective of SPEC §4 and its terms (no derivatives); ``inf`` for a
    non-finite trajectory (a diverged trial step), so a line search simply rejects it."""
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(w))):
        inf = float("inf")
        return ObjectiveParts(inf, inf, inf, inf)
    E = float(problem.basis.metric(z[:, 3], z[:, 4], problem.phi, problem.dt))
    effort = 0.5 * problem.dt * float(np.einsum("ij,jk,ik->", w, problem.control_weight, w))
    b = problem.bounds
    bz = _relu_sq_value(z[:, b.z_index], b.z_lo, b.z_hi, b.z_width)
    bw = _relu_sq_value(w, b.w_lo, b.w_hi, b.w_width)
    if b.u_lo is not None:
        bw += _u_barrier_value(z, b)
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
    hz_cross: np.ndarray | None = None  # (N+1,): the u barrier's (p1, p2) entry, off the diagonal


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
    b = problem.bounds
    bz, gbz, hbz = _relu_sq(z[:, b.z_index], b.z_lo, b.z_hi, b.z_width)
    bw, gbw, hbw = _relu_sq(w, b.w_lo, b.w_hi, b.w_width)
    mu, R = problem.barrier_weight, problem.control_weight
    gz = np.zeros_like(z)
    gz[:, 3:5] = q * np.asarray(gE)
    gz[:, b.z_index] += mu * gbz
    gw = dt * w @ R.T + mu * gbw
    hz = np.zeros_like(z)
    hz[:, b.z_index] = mu * hbz
    cross = None
    if b.u_lo is not None:
        bu, gbu, hbu, cbu = _u_barrier(z, b)
        bw += bu
        gz[:, 6:8] += mu * gbu
        hz[:, 6:8] += mu * hbu
        cross = mu * cbu
    effort = 0.5 * dt * float(np.einsum("ij,jk,ik->", w, R, w))
    barrier = mu * (bz + bw)
    parts = ObjectiveParts(q * float(E) + effort + barrier, float(E), effort, barrier)
    return Derivatives(parts, gz, gw, gn, blocks, hz, mu * hbw, cross)


def check_finite(name: str, *arrays: np.ndarray) -> None:
    """Raise :class:`PlanningError` when an array holds NaN or inf."""
    for a in arrays:
        if not np.all(np.isfinite(a)):
            raise PlanningError(f"{name}: non-finite values (NaN/inf) in the computation")
