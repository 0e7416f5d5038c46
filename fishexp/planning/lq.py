"""The linear-quadratic pieces of PTO: the projection's LQR weights and the paper's descent
direction (a discrete LQ problem solved by a backward Riccati recursion)."""

from __future__ import annotations

import numpy as np

from fishexp.planning.options import PtoOptions
from fishexp.planning.problem import Derivatives, PlanProblem


def projection_weights(problem: PlanProblem, options: PtoOptions) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal ``Q_proj`` (8) and ``R_proj`` (2) of the projection's LQR, per unit time.

    Default: positions to ~5 % of the short side of the domain, heading to 0.1 rad, inputs to
    10 % of their box, rates to their box width; velocities unweighted (they are observable
    through the positions, and their scale differs 15x between presets).
    """
    ls = 0.05 * min(problem.domain)
    pw = 0.1 * (problem.box.hi - problem.box.lo)
    rw = problem.box.rate_hi - problem.box.rate_lo
    q = np.array([0.0, 0.0, 0.0, ls**-2, ls**-2, 0.1**-2, pw[0] ** -2, pw[1] ** -2])
    r = rw**-2.0
    if options.projection_q is not None:
        q = np.asarray(options.projection_q, float)
    if options.projection_r is not None:
        r = np.asarray(options.projection_r, float)
    return q, r


def riccati_direction(
    A: np.ndarray, B: np.ndarray, d: Derivatives, Qd: np.ndarray, Rd: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Paper metric: minimise ``a.dz + b.dw + 1/2 sum(dz^T Qd dz + dw^T Rd dw)`` over the
    linearised dynamics by a backward Riccati recursion with linear terms (discrete LQ)."""
    n = A.shape[0]
    a, b = d.gz, d.gw
    P, p = Qd.copy(), a[n].copy()
    kff = np.empty((n, 2))
    kfb = np.empty((n, 2, 8))
    for i in range(n - 1, -1, -1):
        Ai, Bi = A[i], B[i]
        PB = P @ Bi
        Quu = Rd + Bi.T @ PB
        Qux = PB.T @ Ai
        qu = b[i] + Bi.T @ p
        sol = np.linalg.solve(Quu, np.column_stack([qu, Qux]))
        kff[i], kfb[i] = -sol[:, 0], -sol[:, 1:]
        p = a[i] + Ai.T @ p + Qux.T @ kff[i]
        P = Qd + Ai.T @ P @ Ai + Qux.T @ kfb[i]
        P = 0.5 * (P + P.T)
    dz = np.zeros((n + 1, 8))
    dw = np.empty((n, 2))
    for i in range(n):
        dw[i] = kff[i] + kfb[i] @ dz[i]
        dz[i + 1] = A[i] @ dz[i] + B[i] @ dw[i]
    return dz, dw
