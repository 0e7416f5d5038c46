"""The paper's first-order PTO (``descent: riccati``) with a descent metric scaled to the problem.

Miller & Murphey's descent direction minimises ``DJ . zeta + 1/2 <zeta, zeta>`` over the tangent
space of the dynamics, ``<zeta, zeta> = sum_i dz_i^T Q dz_i + dw_i^T R dw_i``, solved by a
backward Riccati recursion. The paper leaves ``Q, R`` free; with ``Q = I`` the metric treats a
metre of position, a rad/s of yaw rate and a unit of ``u2`` (whose whole box is 1.2e-3 wide)
alike, so the direction is dominated by the inputs with the narrowest boxes, crosses their
bounds by orders of magnitude, and Armijo settles on steps of ~1e-3 (J 0.27 -> 0.20 over 2000
iterations on the paper problem: ``RiccatiOptions(metric="paper")``, :mod:`fishexp.planning.lq`).

The metric here is still a per-sample ``Q_i``, ``R_i`` (first-order: no coupling between
samples), but scaled to the problem:

``Q_i``
    on ``(X, Y)``: the sample's own diagonal block of the ergodic Gauss-Newton Hessian
    (``sum_k 2 q Lambda_k grad c_k,i grad c_k,i^T``: what a unit move of that one sample costs)
    plus the clipped 2x2 second-derivative block; on the inputs: the barrier's diagonal Hessian
    plus ``input_weight / width^2`` (box-normalised); heading and velocities: a small
    box-normalised floor (``state_floor``) so the metric is definite;
``R_i``
    ``dt R`` plus the rate barrier's Hessian plus ``rate_weight / rate_width^2``.

The whole metric is multiplied by a scalar ``sigma`` adapted from iteration to iteration (the
ratio of the actual decrease to the one the metric predicts, and the accepted step length), so
that the unit step is accepted most of the time; Armijo keeps the method a descent method.
Hook: ``pto._Run._iterate`` for ``riccati`` unless ``RiccatiOptions.metric == "paper"``.
"""

from __future__ import annotations

import numpy as np

from fishexp.input_limits import u_and_jacobian
from fishexp.planning.options import RiccatiOptions
from fishexp.planning.problem import Derivatives, PlanProblem
from fishexp.planning.structured import lq_factor


def metric(
    problem: PlanProblem, z: np.ndarray, d: Derivatives, options: RiccatiOptions
) -> tuple[np.ndarray, np.ndarray]:
    """``Q_i`` (``(N+1, 8, 8)``) and ``R_i`` (``(N, 2, 2)``) of the scaled metric (``sigma = 1``)
    at the trajectory ``z``."""
    if d.hess_gn is None or d.hess_blocks is None:
        raise ValueError("the scaled riccati metric needs the ergodic Hessian factors")
    n = problem.n_intervals
    Q = np.zeros((n + 1, 8, 8))
    # The ergodic Hessian's own per-sample blocks: G_i^T G_i (diagonal blocks of G^T G) +
    # clipped second-derivative blocks.
    G = d.hess_gn.reshape(d.hess_gn.shape[0], n + 1, 2)
    Q[:, 3:5, 3:5] = np.einsum("kia,kib->iab", G, G)
    blk = 0.5 * (d.hess_blocks + np.swapaxes(d.hess_blocks, 1, 2))
    lam, V = np.linalg.eigh(blk)
    Q[:, 3:5, 3:5] += np.einsum("iak,ik,ibk->iab", V, np.maximum(lam, 0.0), V)
    # A unit-width move of an input or a rate, relative to the ergodic scale of a sample.
    scale = float(np.mean(np.trace(Q[:, 3:5, 3:5], axis1=1, axis2=2))) / 2.0
    if not np.isfinite(scale) or scale <= 0:
        scale = 1.0
    lmin2 = min(problem.domain) ** 2
    iw = (problem.box.hi - problem.box.lo) ** -2.0
    wi = options.input_weight
    if wi is None:
        wi = 1.0 if problem.inputs == "u" else 0.3
    Q[:, 6, 6] += wi * scale * iw[0] * lmin2
    Q[:, 7, 7] += wi * scale * iw[1] * lmin2
    for j in (0, 1, 2, 5):
        Q[:, j, j] += options.state_floor * scale
    Q[:, np.arange(8), np.arange(8)] += d.hz_diag
    if problem.u_box is not None:
        # With the u box on u(alpha): measure an input move also in u-box widths through the
        # Jacobian of u(alpha) (the box |u2| <= 6e-4 is a thin curved set in alpha: a move that
        # is small in alpha widths crosses it many times over), and use the barrier's full
        # Gauss-Newton block J^T diag(h) J instead of its diagonal.
        _, J = u_and_jacobian(z[:, 6], z[:, 7])
        b = problem.bounds
        if b.u_width is None:
            raise ValueError("a problem with a u box has its barrier edges")
        if d.hz_cross is not None:
            Q[:, 6, 7] += d.hz_cross
            Q[:, 7, 6] += d.hz_cross
        uw = options.u_weight if options.u_weight is not None else wi
        Q[:, 6:8, 6:8] += uw * scale * lmin2 * np.einsum("iak,a,ial->ikl", J, b.u_width**-2.0, J)
    R = np.empty((n, 2, 2))
    R[:] = problem.dt * problem.control_weight
    rw = problem.bounds.w_width ** -2.0
    R[:, 0, 0] += d.hw_diag[:, 0] + options.rate_weight * scale * rw[0] * lmin2
    R[:, 1, 1] += d.hw_diag[:, 1] + options.rate_weight * scale * rw[1] * lmin2
    return Q, R


def direction(
    problem: PlanProblem, z: np.ndarray, A: np.ndarray, B: np.ndarray, d: Derivatives,
    sigma: float, options: RiccatiOptions, jit: bool,
) -> tuple[np.ndarray, np.ndarray, float]:
    """The descent direction of the metric ``sigma * (Q, R)`` and its predicted decrease
    ``-(DJ.zeta + 1/2 <zeta, zeta>)``."""
    Q, R = metric(problem, z, d, options)
    Q *= sigma
    R *= sigma
    fac = lq_factor(A, B, Q, R, jit)
    n = A.shape[0]
    # One right-hand side: backward p, feed-forward, forward roll-out.
    kff = np.empty((n, 2))
    p = d.gz[n].copy()
    BT = np.swapaxes(B, 1, 2)
    AclT = np.swapaxes(fac.Acl, 1, 2)
    KfT = np.swapaxes(fac.Kf, 1, 2)
    for i in range(n - 1, -1, -1):
        qu = d.gw[i] + BT[i] @ p
        kff[i] = -(fac.Sinv[i] @ qu)
        p = d.gz[i] + AclT[i] @ p + KfT[i] @ d.gw[i]
    dz = np.zeros((n + 1, 8))
    dw = np.empty((n, 2))
    for i in range(n):
        dw[i] = kff[i] + fac.Kf[i] @ dz[i]
        dz[i + 1] = A[i] @ dz[i] + B[i] @ dw[i]
    quad = np.einsum("ia,iab,ib->", dz, Q, dz) + np.einsum("ia,iab,ib->", dw, R, dw)
    lin = float(np.sum(d.gz * dz) + np.sum(d.gw * dw))
    return dz, dw, -(lin + 0.5 * quad)


def update_sigma(sigma: float, gamma: float, actual: float, predicted: float,
                 options: RiccatiOptions) -> float:
    """Adapt the metric scale after a step of length ``gamma``: the unit step of the metric
    ``sigma`` moved ``gamma`` times too far (or short); the metric predicts a decrease
    ``predicted`` for the unit step. A shrunk step means the metric was too weak: scale it by
    ``1 / gamma``; an expanded step (or one that decreased J well beyond the prediction) means
    too strong."""
    if gamma < 0.999:
        sigma /= max(gamma, 1e-3)
    elif predicted > 0 and actual > 1.5 * predicted:
        sigma /= min(gamma * actual / predicted, 4.0)
    elif gamma > 1.001:
        sigma /= min(gamma, 4.0)
    return float(np.clip(sigma, options.sigma_min, options.sigma_max))
