"""The offset-free NMPC's prediction model (SPEC §5 ``track.estimator``): the controller's
simplified model with parameters ``theta`` that an estimator (:mod:`fishexp.tracking.estimation`)
updates every control step.

The controller's simplified model has a constant ``K_moment``; the plant's is affine in
``|alpha0|`` (eq. 17) and differs from the constant by up to +-100 % over the bias range. No
fixed model absorbs that, so the NMPC predicts with a *parametric* model. ``theta`` always has
the same five entries (:data:`THETA_NAMES`), so the NLP has a fixed parameter vector and is never
rebuilt; an estimator estimates a chosen subset and keeps the others at their nominal values:

========================  =================================================================
``k_moment``              ``K_m`` at ``|alpha0| = 25 deg`` (the simplified model's reference
                          point; nominal: the simplified constant, 0.2034)
``k_moment_slope``        ``dK_m / d|alpha0|`` per degree (nominal 0): with it the model is
                          ``K_m = k_moment + k_moment_slope (|alpha0|_deg - 25)``, the plant's
                          affine law in a centred form (less correlated parameters)
``yaw_bias``              additive yaw acceleration on ``domega/dt`` (rad/s^2, nominal 0)
``current_x/current_y``   a uniform inertial velocity on ``dX/dt, dY/dt`` (m/s, nominal 0)
========================  =================================================================

With ``theta`` at its nominal values the parametric model *is* the simplified model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fishexp.constraints import InputBox, UBox
from fishexp.input_limits import alpha_of_u
from fishexp.model import FishModel, Inputs, alpha_to_u, rk4_step

THETA_NAMES: tuple[str, ...] = ("k_moment", "k_moment_slope", "yaw_bias", "current_x", "current_y")
N_THETA = len(THETA_NAMES)
#: ``|alpha0|`` (deg) at which ``theta[0]`` is ``K_m``: the simplified constant is eq. 17 there.
K_MOMENT_CENTRE_DEG = 25.0
#: The estimator states of the spec (``track.ekf.states``) and the ``theta`` entries they are.
STATE_GROUPS: dict[str, tuple[str, ...]] = {
    "k_moment": ("k_moment",), "k_moment_slope": ("k_moment_slope",), "yaw_bias": ("yaw_bias",),
    "current": ("current_x", "current_y"),
}


@dataclass(frozen=True)
class ParametricModel:
    """The NMPC predicts with :func:`parametric_rhs` and takes ``theta`` as an NLP parameter.

    Parameters
    ----------
    smoothing_deg
        ``|alpha0|`` in the predicted ``K_m`` law is ``sqrt(alpha0^2 + eps^2)`` with ``eps`` in
        degrees (at least the model's ``eps_alpha0``). Eq. 17's ``K_m`` is negative below
        ``|alpha0| = -k0/k1 = 0.88 deg``, so the yaw moment ``K_m(|alpha0|) alpha_a^2 alpha0`` is
        not monotone in ``alpha0``: it has spurious stationary points at ``|alpha0| = 0.44 deg``
        where a gradient-based NMPC parks (measured: fatrop and ipopt in u mode stuck at
        alpha0 = 0.4-0.5 deg, 5-130 cm errors). ``eps > -k0/k1`` makes the moment monotone; 2 deg
        changes it by at most ``k1 eps^2 / 2`` per unit of ``alpha_a^2`` (negligible: the moment
        itself vanishes there) and the estimator absorbs the rest.
    """

    smoothing_deg: float


def theta_nominal(model: FishModel) -> np.ndarray:
    """``theta`` for which the parametric model equals the simplified model."""
    return np.array([model.k_moment_simplified, 0.0, 0.0, 0.0, 0.0])


def theta_truth(plant: FishModel, current: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """The ``theta`` that makes the parametric model the plant (for tests and figures)."""
    k0, k1 = plant.k_moment_offset, plant.k_moment_slope_per_deg
    return np.array([k0 + k1 * K_MOMENT_CENTRE_DEG, k1, 0.0, current[0], current[1]])


def theta_names(states: Any) -> tuple[str, ...]:
    """The ``theta`` entries of estimator states (names of :data:`STATE_GROUPS`), in
    :data:`THETA_NAMES` order."""
    chosen: set[str] = set()
    for s in states:
        if s not in STATE_GROUPS:
            raise ValueError(f"unknown estimator state {s!r} (one of {', '.join(STATE_GROUPS)})")
        chosen.update(STATE_GROUPS[s])
    return tuple(n for n in THETA_NAMES if n in chosen)


def state_of(name: str) -> str:
    """The estimator state (spec name) a ``theta`` entry belongs to."""
    return next(s for s, names in STATE_GROUPS.items() if name in names)


def parametric_rhs(model: FishModel, x: Any, p: Any, theta: Any, inputs: Inputs,
                   smoothing_deg: float) -> Any:
    """``dx/dt`` of the simplified model with the parameters ``theta`` (:data:`THETA_NAMES`), for
    CasADi symbols; ``p`` are the inputs in the ``inputs`` parametrisation."""
    import casadi as ca

    k = model.constants
    if inputs == "alpha":
        a0 = p[0]
        u1, u2 = alpha_to_u(p[0], p[1])
    else:
        u1, u2 = p[0], p[1]
        a0 = alpha_of_u(u1, u2)[0]
    eps = max(model.eps_alpha0, math.radians(smoothing_deg))
    abs_deg = ca.sqrt(a0 * a0 + eps**2) * (180.0 / math.pi)
    km = theta[0] + theta[1] * (abs_deg - K_MOMENT_CENTRE_DEG)
    f1, f2, f3 = model.body(x)
    w2 = model.tail_frequency**2
    psi = x[5]
    return ca.vertcat(
        f1 + model.k_force * k.b1 * w2 * u1,
        f2 + model.k_force * k.b2 * w2 * u2,
        f3 - km * k.b3 * w2 * u2 + theta[2],
        x[0] * ca.cos(psi) - x[1] * ca.sin(psi) + theta[3],
        x[0] * ca.sin(psi) + x[1] * ca.cos(psi) + theta[4],
        x[2],
    )


def shooting_map(model: FishModel, inputs: Inputs, sample_time: float, substeps: int,
                 smoothing_deg: float) -> Any:
    """CasADi ``F(x, p, theta) -> x(delta)``: RK4 of :func:`parametric_rhs`, ``p`` held."""
    import casadi as ca

    x, p, th = ca.SX.sym("x", 6), ca.SX.sym("p", 2), ca.SX.sym("theta", N_THETA)
    xn = rk4_step(lambda xx, uu: parametric_rhs(model, xx, uu, th, inputs, smoothing_deg), x, p,
                  sample_time, substeps)
    return ca.Function("F_theta", [x, p, th], [xn], ["x", "p", "theta"], ["xn"])


def effective_k_moment(theta: np.ndarray, alpha0: np.ndarray) -> np.ndarray:
    """``K_m`` of the parametric model at biases ``alpha0`` (rad), rows of ``theta``."""
    theta = np.atleast_2d(theta)
    return theta[:, 0] + theta[:, 1] * (np.degrees(np.abs(alpha0)) - K_MOMENT_CENTRE_DEG)


def yaw_acceleration_scale(model: FishModel, box: InputBox, u_box: UBox | None) -> float:
    """The largest tail yaw acceleration ``K_m b3 w_a^2 |u2|`` the input box allows (rad/s^2),
    with the simplified ``K_m``: the unit of the yaw bias's uncertainties (``track.ekf``)."""
    if box.inputs == "alpha":
        u2 = float(box.hi[1] ** 2 * max(abs(box.lo[0]), abs(box.hi[0])))
        if u_box is not None:
            u2 = min(u2, max(abs(u_box.lower[1]), abs(u_box.upper[1])))
    else:
        u2 = float(max(abs(box.lo[1]), abs(box.hi[1])))
    k = model.constants
    return abs(model.k_moment_simplified) * k.b3 * model.tail_frequency**2 * u2
