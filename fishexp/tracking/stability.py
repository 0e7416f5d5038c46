"""RK4 stability of the NMPC's prediction and the bounds that keep its iterates finite."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from fishexp.constraints import InputBox
from fishexp.model import FishModel, alpha_to_u

#: RK4's stability limit on the negative real axis, with some margin (exact: 2.785).
RK4_STABLE_STEP = 2.5


def _u_extremes(box: InputBox) -> tuple[float, float]:
    """Largest ``u1`` and ``|u2|`` reachable inside the box."""
    if box.inputs == "alpha":
        a0 = np.linspace(box.lo[0], box.hi[0], 101)
        u1, _ = alpha_to_u(a0, box.hi[1])
        u2_abs = box.hi[1] ** 2 * max(abs(box.lo[0]), abs(box.hi[0]))
        return float(np.max(u1)), float(u2_abs)
    return float(box.hi[0]), float(max(abs(box.lo[1]), abs(box.hi[1])))


def top_speed(model: FishModel, box: InputBox) -> float:
    """Steady straight-swimming speed at the largest ``u1`` of the box: ``(c1/m1) V^2 =
    K_f b1 w_a^2 u1``."""
    k = model.constants
    u1_max, _ = _u_extremes(box)
    return math.sqrt(max(model.k_force * k.b1 * model.tail_frequency**2 * u1_max * k.m1 / k.c1, 0.0))


@lru_cache(maxsize=64)
def _stiffness(model: FishModel, box: InputBox) -> float:
    """Spectral radius of the model Jacobian per unit speed (1/m), at the top speed of the box,
    straight and with a unit turn rate (CasADi derivatives). The fastest mode of the body terms
    grows linearly with the speed (sway/yaw damping through ``c2 V beta``): ~49 1/m under the
    ``paper_literal`` preset."""
    import casadi as ca

    v_top = max(top_speed(model, box), 1e-6)
    p_top = np.array([0.0, box.hi[1]]) if box.inputs == "alpha" else np.array([box.hi[0], 0.0])
    x, p = ca.SX.sym("x", 6), ca.SX.sym("p", 2)
    f = model.rhs_inputs(x, (p[0], p[1]), box.inputs)
    jac = ca.Function("fish_jacobian", [x, p], [ca.jacobian(f, x)])
    radius = 0.0
    for omega in (0.0, 1.0):
        for v in (0.5 * v_top, v_top):
            eig = np.linalg.eigvals(np.asarray(jac([v, 0.0, omega, 0.0, 0.0, 0.0], p_top)))
            radius = max(radius, float(np.abs(eig).max()))
    return radius / v_top


def stable_substeps(
    model: FishModel, box: InputBox, sample_time: float, speed: float | None = None
) -> int:
    """The fewest RK4 substeps per ``sample_time`` that keep the prediction stable up to
    ``speed`` (default: the top speed the box allows).

    Under ``paper_literal`` at ``delta = 0.1 s`` four substeps diverge above ~2 m/s, while the
    paper's u box allows ~9 m/s (19 substeps).
    """
    v = top_speed(model, box) if speed is None else speed
    return max(1, math.ceil(_stiffness(model, box) * v * sample_time / RK4_STABLE_STEP))


def state_bounds(model: FishModel, box: InputBox, sample_time: float, substeps: int) -> np.ndarray:
    """Bounds on ``|vx|, |vy|, |omega|`` of the predicted states (paper eq. 38, ``x in X``).

    Speed: twice the top speed of the box, but no more than the speed up to which the RK4
    prediction with ``substeps`` is stable. Yaw rate: twice the rate at which the Munk moment at
    that speed plus the largest tail moment balance the yaw damping. Interior-point iterates stay
    strictly inside bounds, so the solvers never evaluate the prediction where it overflows
    (fatrop 1.1.8 hangs on a NaN, ipopt stops with ``Invalid_Number_Detected``); with too few
    substeps for the reference's speed, tracking degrades instead of crashing.
    """
    k = model.constants
    v_stable = RK4_STABLE_STEP * substeps / (_stiffness(model, box) * sample_time)
    v = min(2.0 * top_speed(model, box) + 1e-3, v_stable)
    _, u2_abs = _u_extremes(box)
    km = max(abs(model.k_moment_offset), abs(model.k_moment_simplified),
             abs(model.k_moment_offset + model.k_moment_slope_per_deg * 90.0))
    moment = abs(k.G * (k.m1 - k.m2)) * v * v + km * k.b3 * model.tail_frequency**2 * u2_abs
    omega = 2.0 * math.sqrt(moment / k.c4) + 1.0
    return np.array([v, v, omega])
