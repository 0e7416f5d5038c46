"""Physically honest inputs (issue 10 item 3): the limits of *both* parametrisations at once.

The paper states the tail's limits in alpha (box, and the rate limit of eq. 44:
``|d alpha/dt| <= pi/2 rad/s``) and, for its planner and controller, boxes in ``u`` (eqs.
45-46). A plan or a tracker that works in one parametrisation only honours that one's limits:
the paper's u-mode plan moves the implied ``alpha0`` by 50 deg in 0.1 s (eq. 44 allows 9 deg),
and an alpha-mode plan leaves the u box (``|u2| <= 0.0006``) by 5x. This module holds the maps
that impose the other parametrisation's limits as extra (nonlinear) constraints, shared by the
planner (:mod:`fishexp.planning`) and the tracker (:mod:`fishexp.tracking`):

* in the ``alpha`` parametrisation, the u box of eq. 45 (:class:`fishexp.constraints.UBox`) on
  ``u(alpha)`` (eq. 23): :func:`u_and_jacobian` (planner barrier and linearised QP rows);
* in the ``u`` parametrisation, the implied alpha and its rates: the differentiable inverse
  :func:`alpha_of_u` (NMPC stage rows, the offset-free model's ``K_moment(|alpha0|)``).
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

#: Newton steps of :func:`alpha_of_u` from the root of the cubic's quadratic part: rounding level
#: over the whole image of the alpha box (measured: 1e-12 after three, 6e-16 after four).
NEWTON_STEPS = 4


def u_and_jacobian(alpha0: np.ndarray, alpha_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``u = (u1, u2)`` of eq. 23 at each sample (shape ``(n, 2)``) and its Jacobian with respect
    to ``(alpha0, alpha_a)`` (shape ``(n, 2, 2)``: ``J[i, j, k] = du_j / dalpha_k``)."""
    a0 = np.asarray(alpha0, dtype=float)
    aa = np.asarray(alpha_a, dtype=float)
    s = aa * aa
    u1 = s * (3.0 - 1.5 * a0 * a0 - 0.375 * s)
    u2 = s * a0
    J = np.empty((*a0.shape, 2, 2))
    J[..., 0, 0] = -3.0 * s * a0
    J[..., 0, 1] = 2.0 * aa * (3.0 - 1.5 * a0 * a0 - 0.75 * s)
    J[..., 1, 0] = s
    J[..., 1, 1] = 2.0 * aa * a0
    return np.stack([u1, u2], axis=-1), J


def _sqrt(*args: Any) -> Any:
    ca = sys.modules.get("casadi")
    if ca is not None and any(isinstance(a, ca.SX | ca.MX | ca.DM) for a in args):
        return ca.sqrt
    return np.sqrt


def _amplitude_squared(u1: Any, u2: Any) -> Any:
    """``s = alpha_a^2``, the physical root of ``3/8 s^3 - 3 s^2 + u1 s + 3/2 u2^2 = 0`` (SPEC §2),
    by Newton steps from the root of its quadratic part (differentiable: no branch)."""
    sq = _sqrt(u1, u2)
    s = (u1 + sq(u1 * u1 + 18.0 * u2 * u2)) / 6.0
    for _ in range(NEWTON_STEPS):
        f = 0.375 * s * s * s - 3.0 * s * s + u1 * s + 1.5 * u2 * u2
        df = 1.125 * s * s - 6.0 * s + u1
        s = s - f / df
    return s


def alpha_of_u(u1: Any, u2: Any) -> tuple[Any, Any]:
    """``(alpha0, alpha_a)`` from ``(u1, u2)``, differentiable, for CasADi symbols and numpy alike
    (the exact inverse of eq. 23 inside the image of the alpha box; :func:`fishexp.model.u_to_alpha`
    is the robust numpy version for written trajectories)."""
    s = _amplitude_squared(u1, u2)
    return u2 / s, _sqrt(u1, u2)(s)


def into_u_box(target: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """An alpha ``target = (alpha0, alpha_a)`` moved into ``lo <= u(alpha) <= hi`` (eq. 45): the
    bias shrunk until ``u2`` fits, then the amplitude raised until ``u1`` does (the planner's
    initial guesses)."""
    a0, aa = float(target[0]), float(target[1])
    for _ in range(60):
        (u1, u2), _ = u_and_jacobian(np.array(a0), np.array(aa))
        if u2 > hi[1]:
            a0 = hi[1] / (aa * aa)
        elif u2 < lo[1]:
            a0 = lo[1] / (aa * aa)
        elif u1 < lo[0]:
            aa *= 1.02
        elif u1 > hi[0]:
            aa /= 1.02
        else:
            break
    return np.array([a0, aa])
